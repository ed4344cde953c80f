#pragma once
// Phases exp(-2πi t) for t in cycles, accurate to rounding even for t of thousands of cycles:
// t is carried in long double and reduced to [-1/2, 1/2] before the angle is formed.
// Pure inline functions; thread-safe.

#include <cmath>
#include <complex>

#include "chihat/base/vec3.hpp"

namespace chihat {

inline constexpr long double kTwoPiLong = 6.283185307179586476925286766559005768L;

// w·v in long double (64-bit mantissa on x86-64; plain double elsewhere).
inline long double dot_long(Vec3 w, Vec3 v) {
  return static_cast<long double>(w.x) * v.x + static_cast<long double>(w.y) * v.y +
         static_cast<long double>(w.z) * v.z;
}

// exp(-2πi t).
inline std::complex<double> cycles_phase(long double t) {
  const long double r = t - std::nearbyint(t);
  const double angle = static_cast<double>(kTwoPiLong * r);
  return {std::cos(angle), -std::sin(angle)};
}

}  // namespace chihat
