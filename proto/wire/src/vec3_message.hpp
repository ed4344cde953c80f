#pragma once
// Internal to chihat::wire: Vec3 <-> chihat.v1.Vec3, for the messages that carry points.

#include <cmath>

#include "chihat/base/vec3.hpp"
#include "chihat/v1/chihat.pb.h"

namespace chihat::wire::detail {

inline void put(const Vec3& v, v1::Vec3& out) {
  out.set_x(v.x);
  out.set_y(v.y);
  out.set_z(v.z);
}

inline Vec3 get(const v1::Vec3& v) { return {v.x(), v.y(), v.z()}; }

inline bool finite(const v1::Vec3& v) { return std::isfinite(v.x()) && std::isfinite(v.y()) && std::isfinite(v.z()); }

}  // namespace chihat::wire::detail
