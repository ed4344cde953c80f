#!/usr/bin/env python3
"""Chebyshev fits of the exact engine's sin/cos kernels (common/src/exact_frame_kernel.inc).

sin r = r + r^3 S(r^2) and cos r = 1 - r^2/2 + r^4 C(r^2) on |r| <= pi/4, S and C of degree 5,
fitted on [0, (pi/4)^2] with mpmath.chebyfit at 40 digits. Prints the coefficients as C hex
literals (lowest degree first) and the fit errors. Needs python3-mpmath (a development tool, not
a build or test dependency).
"""
import mpmath as mp

mp.mp.dps = 40
END = (mp.pi / 4) ** 2 * mp.mpf("1.0001")


def s_of(z):
    if z == 0:
        return mp.mpf(-1) / 6
    r = mp.sqrt(z)
    return (mp.sin(r) - r) / (r * z)


def c_of(z):
    if z == 0:
        return mp.mpf(1) / 24
    r = mp.sqrt(z)
    return (mp.cos(r) - 1 + z / 2) / (z * z)


for name, f, scale in (("S (sin)", s_of, (mp.pi / 4) ** 3), ("C (cos)", c_of, (mp.pi / 4) ** 4)):
    poly, err = mp.chebyfit(f, [0, END], 6, error=True)
    coefficients = [float(c).hex() for c in reversed(poly)]
    print(f"{name}: fit error {mp.nstr(err, 3)}, in the result {mp.nstr(err * scale, 3)}")
    print("  " + ", ".join(coefficients))
