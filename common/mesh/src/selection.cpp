#include "chihat/mesh/selection.hpp"

#include <algorithm>
#include <cmath>
#include <cstdio>
#include <numbers>
#include <optional>

#include "chihat/mesh/content_hash.hpp"

namespace chihat {

Selection Selection::indices(std::vector<std::uint32_t> indices, std::vector<IndexRange> ranges) {
  return Selection(IndexSelection{std::move(indices), std::move(ranges)});
}

namespace {

bool finite(Vec3 v) { return std::isfinite(v.x) && std::isfinite(v.y) && std::isfinite(v.z); }

Error invalid(std::string message) { return make_error(ErrorCode::kInvalidArgument, "selection: " + std::move(message)); }

// An orthonormal camera basis; validate() guarantees it exists.
struct Camera {
  Vec3 forward, right, up;
  double tan_half_y, tan_half_x;
};

std::optional<Camera> camera_of(const FrustumSelection& f) {
  const double dn = norm(f.direction);
  if (!(dn > 0) || !std::isfinite(dn)) return std::nullopt;
  const Vec3 forward = (1 / dn) * f.direction;
  const Vec3 side = cross(forward, f.up);
  const double sn = norm(side);
  // A relative threshold: an up vector within ~1e-6 rad of the view direction leaves the image
  // rotation undetermined, which would make the selection hinge on rounding.
  if (!(sn > 1e-6 * norm(f.up)) || !std::isfinite(sn)) return std::nullopt;
  const Vec3 right = (1 / sn) * side;
  const Vec3 up = cross(right, forward);
  const double t = std::tan(f.fov_y_degrees * std::numbers::pi / 360.0);
  return Camera{forward, right, up, t, t * f.aspect};
}

// Sorted, disjoint, non-adjacent half-open runs covering every index and range.
std::vector<IndexRange> merged_runs(const IndexSelection& s) {
  std::vector<IndexRange> runs;
  runs.reserve(s.indices.size() + s.ranges.size());
  for (std::uint32_t i : s.indices) {
    // An index of UINT32_MAX has no representable end; validation rejects it against any mesh
    // (a mesh cannot have 2^32 triangles addressable by u32), so clamp it here for printing.
    runs.push_back({i, i == UINT32_MAX ? i : i + 1});
  }
  for (const IndexRange& r : s.ranges) runs.push_back(r);
  std::sort(runs.begin(), runs.end(),
            [](const IndexRange& a, const IndexRange& b) { return a.begin < b.begin || (a.begin == b.begin && a.end < b.end); });
  std::vector<IndexRange> out;
  for (const IndexRange& r : runs) {
    if (!out.empty() && r.begin <= out.back().end) {
      out.back().end = std::max(out.back().end, r.end);
    } else {
      out.push_back(r);
    }
  }
  return out;
}

void append_number(std::string& s, double v) {
  char buffer[40];
  std::snprintf(buffer, sizeof buffer, "%.17g", v + 0.0);  // + 0.0 turns -0 into +0
  s += buffer;
}

void append_numbers(std::string& s, std::initializer_list<double> values) {
  bool first = true;
  for (double v : values) {
    if (!first) s += ',';
    first = false;
    append_number(s, v);
  }
}

Vec3 centroid(const TriangleMesh& mesh, const Triangle& t) {
  return (1.0 / 3.0) * (mesh.vertices[t[0]] + mesh.vertices[t[1]] + mesh.vertices[t[2]]);
}

template <class Predicate>
std::vector<std::uint32_t> select_by(const TriangleMesh& mesh, Predicate inside) {
  std::vector<std::uint32_t> out;
  for (std::size_t i = 0; i < mesh.triangles.size(); ++i) {
    if (inside(mesh.triangles[i])) out.push_back(static_cast<std::uint32_t>(i));
  }
  return out;
}

}  // namespace

Result<bool> validate(const Selection& selection, const SelectionOptions& options) {
  switch (selection.kind()) {
    case Selection::Kind::kAll:
      return true;
    case Selection::Kind::kIndices: {
      const IndexSelection& s = selection.index_selection();
      const std::size_t items = s.indices.size() + s.ranges.size();
      if (items > options.max_indices) {
        return make_error(ErrorCode::kLimit, "selection: " + std::to_string(items) +
                                                 " explicit indices and ranges exceed the limit of " +
                                                 std::to_string(options.max_indices));
      }
      for (const IndexRange& r : s.ranges) {
        if (!(r.begin < r.end)) {
          return invalid("empty or inverted range [" + std::to_string(r.begin) + ", " + std::to_string(r.end) + ")");
        }
      }
      // UINT32_MAX has no half-open run (its end is 2^32): its canonical text would be an empty
      // run that does not parse back (found by fuzz_client_message). No mesh has that triangle.
      if (std::find(s.indices.begin(), s.indices.end(), UINT32_MAX) != s.indices.end()) {
        return invalid("index 4294967295 is beyond any mesh (at most 4294967294)");
      }
      return true;
    }
    case Selection::Kind::kBox: {
      const BoxSelection& b = selection.box_selection();
      if (!finite(b.min) || !finite(b.max)) return invalid("box corners must be finite");
      if (!(b.min.x <= b.max.x && b.min.y <= b.max.y && b.min.z <= b.max.z)) return invalid("box min > max");
      return true;
    }
    case Selection::Kind::kSphere: {
      const SphereSelection& s = selection.sphere_selection();
      if (!finite(s.centre) || !std::isfinite(s.radius)) return invalid("sphere centre and radius must be finite");
      if (!(s.radius >= 0)) return invalid("sphere radius must be >= 0");
      return true;
    }
    case Selection::Kind::kFrustum: {
      const FrustumSelection& f = selection.frustum_selection();
      if (!finite(f.eye) || !finite(f.direction) || !finite(f.up) || !std::isfinite(f.fov_y_degrees) ||
          !std::isfinite(f.aspect) || !std::isfinite(f.near) || !std::isfinite(f.far)) {
        return invalid("frustum parameters must be finite");
      }
      if (!(f.fov_y_degrees > 0 && f.fov_y_degrees < 180)) {
        return invalid("frustum field of view must be in (0, 180) degrees");
      }
      if (!(f.aspect > 0)) return invalid("frustum aspect must be > 0");
      if (!(f.near >= 0 && f.near < f.far)) return invalid("frustum needs 0 <= near < far");
      if (!camera_of(f)) return invalid("frustum direction must be non-zero and not parallel to up");
      return true;
    }
  }
  return invalid("unknown kind");
}

Result<std::vector<std::uint32_t>> select_triangles(const TriangleMesh& mesh, const Selection& selection,
                                                    const SelectionOptions& options) {
  if (auto ok = validate(selection, options); !ok) return ok.error();
  const std::size_t count = mesh.triangles.size();
  const std::size_t vertex_count = mesh.vertices.size();
  // Regions read vertices; a malformed mesh must not be read out of bounds.
  if (selection.kind() != Selection::Kind::kIndices && selection.kind() != Selection::Kind::kAll) {
    for (std::size_t i = 0; i < count; ++i) {
      const Triangle& t = mesh.triangles[i];
      if (t[0] >= vertex_count || t[1] >= vertex_count || t[2] >= vertex_count) {
        return make_error(ErrorCode::kInvalidMesh,
                          "selection: triangle " + std::to_string(i) + " has a vertex index out of range");
      }
    }
  }
  switch (selection.kind()) {
    case Selection::Kind::kAll: {
      std::vector<std::uint32_t> all(count);
      for (std::size_t i = 0; i < count; ++i) all[i] = static_cast<std::uint32_t>(i);
      return all;
    }
    case Selection::Kind::kIndices: {
      const IndexSelection& s = selection.index_selection();
      for (std::uint32_t i : s.indices) {
        if (i >= count) {
          return invalid("triangle index " + std::to_string(i) + " out of range (mesh has " + std::to_string(count) +
                         " triangles)");
        }
      }
      for (const IndexRange& r : s.ranges) {
        if (r.end > count) {
          return invalid("range [" + std::to_string(r.begin) + ", " + std::to_string(r.end) +
                         ") out of range (mesh has " + std::to_string(count) + " triangles)");
        }
      }
      std::vector<std::uint32_t> out;
      for (const IndexRange& r : merged_runs(s)) {
        for (std::uint32_t i = r.begin; i < r.end; ++i) out.push_back(i);
      }
      return out;
    }
    case Selection::Kind::kBox: {
      const BoxSelection& b = selection.box_selection();
      return select_by(mesh, [&](const Triangle& t) {
        const Vec3 c = centroid(mesh, t);
        return b.min.x <= c.x && c.x <= b.max.x && b.min.y <= c.y && c.y <= b.max.y && b.min.z <= c.z &&
               c.z <= b.max.z;
      });
    }
    case Selection::Kind::kSphere: {
      const SphereSelection& s = selection.sphere_selection();
      const double r2 = s.radius * s.radius;
      return select_by(mesh, [&](const Triangle& t) {
        const Vec3 d = centroid(mesh, t) - s.centre;
        return dot(d, d) <= r2;
      });
    }
    case Selection::Kind::kFrustum: {
      const FrustumSelection& f = selection.frustum_selection();
      const Camera cam = *camera_of(f);
      return select_by(mesh, [&](const Triangle& t) {
        const Vec3 c = centroid(mesh, t);
        const Vec3 d = c - f.eye;
        const double z = dot(d, cam.forward);
        if (!(z >= f.near && z <= f.far)) return false;
        if (std::abs(dot(d, cam.up)) > z * cam.tan_half_y) return false;
        if (std::abs(dot(d, cam.right)) > z * cam.tan_half_x) return false;
        if (f.front_facing_only) {
          const Vec3& a = mesh.vertices[t[0]];
          const Vec3 normal = cross(mesh.vertices[t[1]] - a, mesh.vertices[t[2]] - a);
          if (!(dot(normal, f.eye - c) > 0)) return false;
        }
        return true;
      });
    }
  }
  return invalid("unknown kind");
}

std::string canonical_text(const Selection& selection) {
  std::string s;
  switch (selection.kind()) {
    case Selection::Kind::kAll:
      return "all";
    case Selection::Kind::kIndices: {
      s = "indices:";
      bool first = true;
      for (const IndexRange& r : merged_runs(selection.index_selection())) {
        if (!first) s += ',';
        first = false;
        s += std::to_string(r.begin);
        s += "..";
        s += std::to_string(r.end);
      }
      return s;
    }
    case Selection::Kind::kBox: {
      const BoxSelection& b = selection.box_selection();
      s = "box:";
      append_numbers(s, {b.min.x, b.min.y, b.min.z, b.max.x, b.max.y, b.max.z});
      return s;
    }
    case Selection::Kind::kSphere: {
      const SphereSelection& p = selection.sphere_selection();
      s = "sphere:";
      append_numbers(s, {p.centre.x, p.centre.y, p.centre.z, p.radius});
      return s;
    }
    case Selection::Kind::kFrustum: {
      const FrustumSelection& f = selection.frustum_selection();
      s = "frustum:";
      append_numbers(s, {f.eye.x, f.eye.y, f.eye.z, f.direction.x, f.direction.y, f.direction.z, f.up.x, f.up.y,
                         f.up.z, f.fov_y_degrees, f.aspect, f.near, f.far});
      s += f.front_facing_only ? ",front=1" : ",front=0";
      return s;
    }
  }
  return s;
}

std::string selection_hash(const Selection& selection) {
  if (selection.is_all()) return "all";
  return sha1_hex(canonical_text(selection));
}

}  // namespace chihat
