#include "chihat/wire/model_info.hpp"

#include <algorithm>
#include <cmath>

#include "chihat/bands/bands.hpp"
#include "chihat/wire/model_id.hpp"
#include "vec3_message.hpp"

namespace chihat::wire {

using detail::finite;
using detail::get;
using detail::put;

bool is_valid_model_id(std::string_view id) noexcept {
  if (id.empty() || id.size() > kMaxModelIdLength) return false;
  return std::all_of(id.begin(), id.end(), [](char c) {
    return (c >= 'A' && c <= 'Z') || (c >= 'a' && c <= 'z') || (c >= '0' && c <= '9') || c == '_' || c == '-';
  });
}

std::string printable_excerpt(std::string_view text) {
  constexpr std::size_t kMax = 200;
  std::string out;
  for (char c : text.substr(0, kMax)) out += (c >= 0x20 && c < 0x7f) ? c : '?';
  if (text.size() > kMax) out += "...";
  return out;
}

void to_proto(const ModelSummary& summary, v1::ModelInfo& out) {
  out.set_id(summary.id);
  out.set_content_hash(summary.content_hash);
  out.set_triangles(summary.triangles);
  out.set_vertices(summary.vertices);
  out.set_volume(summary.volume);
  put(summary.bbox_min, *out.mutable_bbox_min());
  put(summary.bbox_max, *out.mutable_bbox_max());
  put(summary.frame_centre, *out.mutable_frame_centre());
  out.set_frame_period(summary.frame_period);
  out.set_bands_available(static_cast<std::uint32_t>(summary.bands_available));
  out.set_max_band(static_cast<std::uint32_t>(summary.max_band));
  out.set_name(summary.name);
}

Result<ModelSummary> summary_from_proto(const v1::ModelInfo& info) {
  const auto bad = [&](const std::string& why) {
    return make_error(ErrorCode::kParse, "model info of '" + printable_excerpt(info.id()) + "': " + why);
  };
  if (!is_valid_model_id(info.id())) return bad("id is not [A-Za-z0-9_-]{1,64}");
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
  s.name = printable_excerpt(info.name());
  s.content_hash = printable_excerpt(info.content_hash());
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

}  // namespace chihat::wire
