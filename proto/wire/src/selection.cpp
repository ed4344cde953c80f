#include "chihat/wire/selection.hpp"

#include <cmath>
#include <string>
#include <vector>

#include "vec3_message.hpp"

namespace chihat::wire {

namespace {

Error invalid(std::string message) { return make_error(ErrorCode::kInvalidArgument, std::move(message)); }

using detail::put;

Result<Vec3> vec3_from_proto(const v1::Vec3& v, const char* field) {
  if (!detail::finite(v)) return invalid(std::string("selection: ") + field + " is not finite");
  return detail::get(v);
}

Result<Selection> triangles_from_proto(const v1::TriangleList& list) {
  std::vector<std::uint32_t> indices(list.indices().begin(), list.indices().end());
  std::vector<IndexRange> ranges;
  ranges.reserve(static_cast<std::size_t>(list.ranges_size()));
  for (const auto& r : list.ranges()) {
    if (r.begin() > r.end()) {
      return invalid("selection: triangle range " + std::to_string(r.begin()) + ".." + std::to_string(r.end()) +
                     " has begin > end");
    }
    if (r.begin() < r.end()) ranges.push_back({r.begin(), r.end()});
  }
  return Selection::indices(std::move(indices), std::move(ranges));
}

Result<Selection> frustum_from_proto(const v1::Frustum& f) {
  FrustumSelection out;
  auto eye = vec3_from_proto(f.eye(), "frustum.eye");
  if (!eye) return eye.error();
  auto dir = vec3_from_proto(f.direction(), "frustum.direction");
  if (!dir) return dir.error();
  auto up = vec3_from_proto(f.up(), "frustum.up");
  if (!up) return up.error();
  out.eye = *eye;
  out.direction = *dir;
  out.up = *up;
  out.fov_y_degrees = f.vertical_fov_degrees();
  out.aspect = f.aspect();
  out.near = f.near_plane();
  out.far = f.far_plane();
  out.front_facing_only = f.front_facing_only();
  return Selection::frustum(out);
}

}  // namespace

Result<Selection> selection_from_proto(const v1::Selection& selection) {
  switch (selection.kind_case()) {
    case v1::Selection::KIND_NOT_SET:
      return Selection::all();
    case v1::Selection::kTriangles:
      return triangles_from_proto(selection.triangles());
    case v1::Selection::kBox: {
      auto lo = vec3_from_proto(selection.box().min(), "box.min");
      if (!lo) return lo.error();
      auto hi = vec3_from_proto(selection.box().max(), "box.max");
      if (!hi) return hi.error();
      return Selection::box(*lo, *hi);
    }
    case v1::Selection::kSphere: {
      auto c = vec3_from_proto(selection.sphere().centre(), "sphere.centre");
      if (!c) return c.error();
      if (!std::isfinite(selection.sphere().radius())) return invalid("selection: sphere.radius is not finite");
      return Selection::sphere(*c, selection.sphere().radius());
    }
    case v1::Selection::kFrustum:
      return frustum_from_proto(selection.frustum());
  }
  return invalid("selection: unknown kind");
}

void to_proto(const Selection& selection, v1::Selection& out) {
  out.Clear();
  switch (selection.kind()) {
    case Selection::Kind::kAll:
      return;
    case Selection::Kind::kIndices: {
      auto* list = out.mutable_triangles();
      const auto& s = selection.index_selection();
      for (std::uint32_t i : s.indices) list->add_indices(i);
      for (const auto& r : s.ranges) {
        auto* range = list->add_ranges();
        range->set_begin(r.begin);
        range->set_end(r.end);
      }
      return;
    }
    case Selection::Kind::kBox: {
      const auto& b = selection.box_selection();
      put(b.min, *out.mutable_box()->mutable_min());
      put(b.max, *out.mutable_box()->mutable_max());
      return;
    }
    case Selection::Kind::kSphere: {
      const auto& s = selection.sphere_selection();
      put(s.centre, *out.mutable_sphere()->mutable_centre());
      out.mutable_sphere()->set_radius(s.radius);
      return;
    }
    case Selection::Kind::kFrustum: {
      const auto& f = selection.frustum_selection();
      auto* p = out.mutable_frustum();
      put(f.eye, *p->mutable_eye());
      put(f.direction, *p->mutable_direction());
      put(f.up, *p->mutable_up());
      p->set_vertical_fov_degrees(f.fov_y_degrees);
      p->set_aspect(f.aspect);
      p->set_near_plane(f.near);
      p->set_far_plane(f.far);
      p->set_front_facing_only(f.front_facing_only);
      return;
    }
  }
}

}  // namespace chihat::wire
