#pragma once
// Radial windows W(|k|/(b+1)) that tame Gibbs ringing in the reconstruction of band b
// (reconstruct.hpp): none, Lanczos sinc^p, Gaussian. docs/reconstruction.md has the measured
// comparison that picked kDefaultWindow.
//
// Thread safety: pure functions. Complexity: O(1).

#include <cstdint>
#include <string_view>

#include "chihat/base/result.hpp"

namespace chihat {

enum class Window : std::uint8_t { kNone, kLanczos, kGaussian };

// Chosen by the measurements of docs/reconstruction.md. Without a window the isosurface is the
// most accurate on average (at a jump the ringing is odd about the level 1/2), but spherical
// partial sums of a ball's indicator do not converge at its centre (Pinsky's phenomenon: the
// value there oscillates with amplitude 2/π times the window's jump at the cutoff, for every
// band), so round solids get spurious cavities — the icosphere at 6 of the bands 4..32. A
// window that reaches 0 at the cutoff removes that; Lanczos sinc^0.25 does at the lowest cost in
// Hausdorff and Chamfer distance among those measured (the level 1/2 of a blurred solid shrinks
// convex parts and erodes thin ones, so stronger windows cost more).
inline constexpr Window kDefaultWindow = Window::kLanczos;

// "none", "lanczos", "gaussian".
const char* to_string(Window window) noexcept;
Result<Window> parse_window(std::string_view name);

// The window's parameter when none is given: Lanczos, the exponent p of sinc^p (0.25; p = 1 is
// the classic σ-factor); Gaussian, the weight at the cutoff |k| = b + 1 (0.5); none, unused (0).
double default_window_parameter(Window window) noexcept;

// W(r), r = |k|/(b+1) in [0, 1): none 1; Lanczos sinc(r)^p = (sin(πr)/(πr))^p; Gaussian
// exp(ln(w_c)·r²) with w_c = the weight at r = 1. `parameter` <= 0 means the default. O(1).
double window_weight(Window window, double r, double parameter = 0) noexcept;

}  // namespace chihat
