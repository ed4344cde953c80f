#include "camera.hpp"

#include <algorithm>
#include <cmath>

#include <glm/gtc/matrix_transform.hpp>

namespace chihat::viewer {

void OrbitCamera::frame(glm::vec3 target, float radius) {
  home_target_ = target_ = target;
  home_radius_ = radius_ = radius > 0 ? radius : 1.0f;
  // Distance at which the bounding sphere fills ~80 % of the view height.
  distance_ = radius_ / std::sin(0.5f * fov_y_) * 1.2f;
  yaw_ = 0.6f;
  pitch_ = 0.35f;
}

void OrbitCamera::orbit(float d_yaw, float d_pitch) {
  yaw_ = std::remainder(yaw_ + d_yaw, 2.0f * 3.14159265f);
  pitch_ = std::clamp(pitch_ + d_pitch, -1.55f, 1.55f);
}

void OrbitCamera::zoom(float factor) {
  distance_ = std::clamp(distance_ * factor, radius_ * 0.01f, radius_ * 100.0f);
}

void OrbitCamera::pan(float dx, float dy) {
  const float height = 2.0f * distance_ * std::tan(0.5f * fov_y_);
  const glm::vec3 right = glm::normalize(glm::cross(forward(), up()));
  target_ += (-dx * right + dy * up()) * height;
}

glm::vec3 OrbitCamera::forward() const {
  const glm::vec3 from_target{std::cos(pitch_) * std::sin(yaw_), std::sin(pitch_), std::cos(pitch_) * std::cos(yaw_)};
  return -from_target;
}

glm::vec3 OrbitCamera::up() const {
  const glm::vec3 right = glm::normalize(glm::cross(forward(), glm::vec3(0, 1, 0)));
  return glm::normalize(glm::cross(right, forward()));
}

glm::vec3 OrbitCamera::eye() const { return target_ - distance_ * forward(); }

// Near/far bracket the framed sphere as seen from the eye, with the near plane kept off zero so
// that depth precision survives close zooms.
float OrbitCamera::near_plane() const {
  const float d = glm::length(eye() - home_target_);
  return std::max(d - 2.0f * radius_, radius_ * 0.005f);
}
float OrbitCamera::far_plane() const { return glm::length(eye() - home_target_) + 2.0f * radius_; }

glm::mat4 OrbitCamera::view() const { return glm::lookAt(eye(), target_, up()); }

glm::mat4 OrbitCamera::projection(float aspect) const {
  return glm::perspective(fov_y_, aspect > 0 ? aspect : 1.0f, near_plane(), far_plane());
}

FrustumSelection OrbitCamera::frustum(Vec3 origin, float aspect) const {
  const glm::vec3 e = eye(), f = forward(), u = up();
  FrustumSelection s;
  s.eye = {origin.x + e.x, origin.y + e.y, origin.z + e.z};
  s.direction = {f.x, f.y, f.z};
  s.up = {u.x, u.y, u.z};
  s.fov_y_degrees = static_cast<double>(fov_y_) * 180.0 / 3.14159265358979;
  s.aspect = aspect > 0 ? aspect : 1.0;
  s.near = near_plane();
  s.far = far_plane();
  return s;
}

bool OrbitCamera::same_pose(const OrbitCamera& other) const {
  const float tol = 1e-4f * radius_;
  return glm::length(target_ - other.target_) <= tol && std::abs(distance_ - other.distance_) <= tol &&
         std::abs(yaw_ - other.yaw_) <= 1e-4f && std::abs(pitch_ - other.pitch_) <= 1e-4f;
}

}  // namespace chihat::viewer
