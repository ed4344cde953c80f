#pragma once
// Orbit camera of chihat-view: looks at a target point from a distance along yaw/pitch angles,
// y up. Positions in mesh units relative to the viewer's origin (the model frame's centre, so
// that float32 on the GPU keeps its precision far from the file's origin); angles in radians.
// Plain value type, not thread-safe (GUI thread only); every operation O(1).

#include <glm/glm.hpp>

#include "chihat/mesh/selection.hpp"
#include "chihat/base/vec3.hpp"

namespace chihat::viewer {

class OrbitCamera {
 public:
  // Frames a sphere of `radius` around `target` (both relative to the viewer origin).
  void frame(glm::vec3 target, float radius);
  void reset() { frame(home_target_, home_radius_); }

  void orbit(float d_yaw, float d_pitch);  // pitch clamped short of the poles
  void zoom(float factor);                 // distance *= factor, clamped to [radius/100, radius·100]
  void pan(float dx, float dy);            // in units of the view height at the target

  glm::vec3 eye() const;
  glm::vec3 target() const { return target_; }
  glm::vec3 forward() const;  // unit, eye → target
  glm::vec3 up() const;       // unit, orthogonal to forward
  float fov_y_radians() const { return fov_y_; }
  float near_plane() const;
  float far_plane() const;
  glm::mat4 view() const;
  glm::mat4 projection(float aspect) const;

  // The current view as a selection frustum in mesh units (origin added back), for the
  // server's view-dependent streams.
  FrustumSelection frustum(Vec3 origin, float aspect) const;

  // Identifies a pose, to tell when the view has settled (compared with a tolerance).
  bool same_pose(const OrbitCamera& other) const;

 private:
  glm::vec3 target_{0.0f};
  glm::vec3 home_target_{0.0f};
  float home_radius_ = 1.0f;
  float radius_ = 1.0f;  // of the framed model, sets near/far and zoom limits
  float distance_ = 3.0f;
  float yaw_ = 0.6f;
  float pitch_ = 0.35f;
  float fov_y_ = 0.7853982f;  // 45 degrees
};

}  // namespace chihat::viewer
