#include "wire.hpp"

#include <cmath>

#include "chihat/bands/bands.hpp"

namespace chihat::client::detail {

namespace {

void put(const Vec3& v, v1::Vec3& out) {
  out.set_x(v.x);
  out.set_y(v.y);
  out.set_z(v.z);
}

bool finite(const v1::Vec3& v) { return std::isfinite(v.x()) && std::isfinite(v.y()) && std::isfinite(v.z()); }

Vec3 get(const v1::Vec3& v) { return {v.x(), v.y(), v.z()}; }

}  // namespace

v1::Encoding to_proto(BandEncoding encoding) {
  switch (encoding) {
    case BandEncoding::kFloat64: return v1::ENCODING_FLOAT64;
    case BandEncoding::kFloat32: return v1::ENCODING_FLOAT32;
    case BandEncoding::kQuantized16: return v1::ENCODING_QUANTIZED16;
  }
  return v1::ENCODING_FLOAT32;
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

std::string excerpt(std::string_view text) {
  constexpr std::size_t kMax = 200;
  std::string out;
  for (char c : text.substr(0, kMax)) out += (c >= 0x20 && c < 0x7f) ? c : '?';
  if (text.size() > kMax) out += "...";
  return out;
}

bool valid_model_id(std::string_view id) {
  if (id.empty() || id.size() > 64) return false;
  for (char c : id) {
    const bool ok = (c >= 'a' && c <= 'z') || (c >= 'A' && c <= 'Z') || (c >= '0' && c <= '9') || c == '_' || c == '-';
    if (!ok) return false;
  }
  return true;
}

Result<ModelSummary> summary_from_proto(const v1::ModelInfo& info) {
  const auto bad = [&](const std::string& why) {
    return make_error(ErrorCode::kParse, "model info of '" + excerpt(info.id()) + "': " + why);
  };
  if (!valid_model_id(info.id())) return bad("id is not [A-Za-z0-9_-]{1,64}");
  if (!finite(info.frame_centre()) || !std::isfinite(info.frame_period()) || !(info.frame_period() > 0)) {
    return bad("frame centre/period not finite or period <= 0");
  }
  if (!finite(info.bbox_min()) || !finite(info.bbox_max()) || !std::isfinite(info.volume())) {
    return bad("bounding box or volume not finite");
  }
  if (info.max_band() > static_cast<std::uint32_t>(kMaxSupportedBand)) {
    return bad("max_band " + std::to_string(info.max_band()) + " above " + std::to_string(kMaxSupportedBand));
  }
  if (info.bands_available() > info.max_band() + 1) {
    return bad("bands_available " + std::to_string(info.bands_available()) + " above max_band + 1");
  }
  ModelSummary s;
  s.id = info.id();
  s.name = excerpt(info.name());
  s.content_hash = excerpt(info.content_hash());
  s.triangles = info.triangles();
  s.vertices = info.vertices();
  s.volume = info.volume();
  s.bbox_min = get(info.bbox_min());
  s.bbox_max = get(info.bbox_max());
  s.frame_centre = get(info.frame_centre());
  s.frame_period = info.frame_period();
  s.bands_available = static_cast<int>(info.bands_available());
  s.max_band = static_cast<int>(info.max_band());
  return s;
}

}  // namespace chihat::client::detail
