#!/usr/bin/env python3
"""Chebyshev fits of the exact engine's sin/cos kernels (common/src/exact_frame_kernel.inc).

sin r = r + r^3 S(r^2) and cos r = 1 - r^2/2 + r^4 C(r^2) on |r| <= h/2, fitted on [0, (h/2)^2]
(widened by 1e-4) with mpmath.chebyfit at 40 digits:
  h = pi/8 (AVX-512 kernel, table lookup of exp(-i n pi/8)): S and C of degree 3;
  h = pi/2 (AVX2 and baseline kernels, quadrant swaps):       S and C of degree 5.
Prints the coefficients as C hex literals (lowest degree first) and the fit errors, absolute and
in the result (times |r|^3 or |r|^4 at the interval's end). Also prints the 16-entry tables
cos(n pi/8), -sin(n pi/8), cos(n pi/8) - 1. Needs python3-mpmath (a development tool, not a build
or test dependency).
"""
import mpmath as mp

mp.mp.dps = 40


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


for label, half_step, degree in (("h = pi/8", mp.pi / 16, 3), ("h = pi/2", mp.pi / 4, 5)):
    end = half_step ** 2 * mp.mpf("1.0001")
    print(f"{label}: |r| <= {mp.nstr(half_step, 6)}, degree {degree}")
    for name, f, power in (("S (sin)", s_of, 3), ("C (cos)", c_of, 4)):
        poly, err = mp.chebyfit(f, [0, end], degree + 1, error=True)
        coefficients = [float(c).hex() for c in reversed(poly)]
        print(f"  {name}: fit error {mp.nstr(err, 3)}, in the result {mp.nstr(err * half_step ** power, 3)}")
        print("    " + ", ".join(coefficients))

turns = [mp.pi * n / 8 for n in range(16)]
for name, values in (("cos", [mp.cos(t) for t in turns]), ("minus_sin", [-mp.sin(t) for t in turns]),
                     ("cos_minus_1", [mp.cos(t) - 1 for t in turns])):
    print(f"{name}: " + ", ".join(float(v).hex() if abs(v) > mp.mpf(10) ** -30 else "0.0" for v in values))
