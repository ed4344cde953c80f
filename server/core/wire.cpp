#include "core/wire.hpp"

#include <charconv>
#include <cmath>
#include <cstdlib>
#include <vector>

#include "chihat/mesh/content_hash.hpp"
#include "chihat/base/text_parse.hpp"

namespace chihat::server {

namespace {

Error invalid(std::string message) { return make_error(ErrorCode::kInvalidArgument, std::move(message)); }

bool finite(double v) { return std::isfinite(v); }

Result<Vec3> vec3_from_proto(const v1::Vec3& v, const char* field) {
  if (!finite(v.x()) || !finite(v.y()) || !finite(v.z())) {
    return invalid(std::string("selection: ") + field + " is not finite");
  }
  return Vec3{v.x(), v.y(), v.z()};
}

}  // namespace

Result<BandEncoding> encoding_from_proto(int encoding) {
  switch (encoding) {
    case v1::ENCODING_UNSPECIFIED:
    case v1::ENCODING_FLOAT32:
      return BandEncoding::kFloat32;
    case v1::ENCODING_FLOAT64:
      return BandEncoding::kFloat64;
    case v1::ENCODING_QUANTIZED16:
      return BandEncoding::kQuantized16;
    default:
      return invalid("unsupported encoding " + std::to_string(encoding));
  }
}

v1::Encoding to_proto(BandEncoding encoding) {
  switch (encoding) {
    case BandEncoding::kFloat64:
      return v1::ENCODING_FLOAT64;
    case BandEncoding::kFloat32:
      return v1::ENCODING_FLOAT32;
    case BandEncoding::kQuantized16:
      return v1::ENCODING_QUANTIZED16;
  }
  return v1::ENCODING_FLOAT32;
}

v1::ErrorCode to_proto(ErrorCode code) {
  switch (code) {
    case ErrorCode::kInvalidArgument:
      return v1::ERROR_CODE_INVALID_ARGUMENT;
    case ErrorCode::kIo:
      return v1::ERROR_CODE_IO;
    case ErrorCode::kParse:
      return v1::ERROR_CODE_PARSE;
    case ErrorCode::kLimit:
      return v1::ERROR_CODE_LIMIT;
    case ErrorCode::kInvalidMesh:
      return v1::ERROR_CODE_INVALID_MESH;
    case ErrorCode::kNotFound:
      return v1::ERROR_CODE_NOT_FOUND;
    case ErrorCode::kInternal:
      return v1::ERROR_CODE_INTERNAL;
  }
  return v1::ERROR_CODE_INTERNAL;
}

Result<Selection> selection_from_proto(const v1::Selection& selection) {
  switch (selection.kind_case()) {
    case v1::Selection::KIND_NOT_SET:
      return Selection::all();
    case v1::Selection::kTriangles: {
      const auto& list = selection.triangles();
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
      if (!finite(selection.sphere().radius())) return invalid("selection: sphere.radius is not finite");
      return Selection::sphere(*c, selection.sphere().radius());
    }
    case v1::Selection::kFrustum: {
      const auto& f = selection.frustum();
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
  }
  return invalid("selection: unknown kind");
}

Result<Wavenumber> parse_wavenumber(std::string_view text) {
  constexpr int kMaxComponent = 1'000'000;
  const auto parts = chihat::text::split(text, ',');
  if (parts.size() != 3) return invalid("k: expected three integers l,m,n");
  Wavenumber k{};
  for (int i = 0; i < 3; ++i) {
    if (!chihat::text::parse_integer(parts[static_cast<std::size_t>(i)], k[static_cast<std::size_t>(i)]) ||
        std::abs(k[static_cast<std::size_t>(i)]) > kMaxComponent) {
      return invalid("k: '" + std::string(parts[static_cast<std::size_t>(i)].substr(0, 32)) +
                     "' is not an integer within +-" + std::to_string(kMaxComponent));
    }
  }
  return k;
}

Result<ResolvedSource> resolve_selection(const Model& model, const Selection& selection, std::size_t max_items) {
  ResolvedSource out{model.source, std::string(), model.stats.triangles};
  if (selection.is_all()) return out;
  SelectionOptions options;
  options.max_indices = max_items;
  auto picked = select_triangles(*model.mesh, selection, options);
  if (!picked) return picked.error();
  // Sorted and unique: as many as the mesh has is all of them.
  if (picked->size() == model.mesh->triangles.size()) return out;
  out.triangles = picked->size();
  // The key names the resolved set, not the description: equal triangle sets mean equal
  // coefficients whatever region picked them (the promise of Band.selection_hash).
  out.wire_selection_hash = selection_hash(Selection::indices(*picked));
  out.source.selection_hash = out.wire_selection_hash;
  out.source.triangles = std::make_shared<const std::vector<std::uint32_t>>(std::move(*picked));
  return out;
}

void fill_model_info(const Model& model, int max_band, v1::ModelInfo& info) {
  auto vec = [](v1::Vec3* out, Vec3 v) {
    out->set_x(v.x);
    out->set_y(v.y);
    out->set_z(v.z);
  };
  info.set_id(model.id);
  info.set_content_hash(model.source.content_hash);
  info.set_triangles(model.stats.triangles);
  info.set_vertices(model.stats.vertices);
  info.set_volume(model.stats.volume);
  vec(info.mutable_bbox_min(), model.stats.bbox.min);
  vec(info.mutable_bbox_max(), model.stats.bbox.max);
  vec(info.mutable_frame_centre(), model.source.frame.centre());
  info.set_frame_period(model.source.frame.period());
  info.set_bands_available(static_cast<std::uint32_t>(model.availability->available()));
  info.set_max_band(static_cast<std::uint32_t>(max_band));
  info.set_name(model.name);
}

Result<bool> fill_band(const BandValues& band, BandEncoding encoding, std::string_view model_id,
                       std::string_view selection_hash, std::uint32_t stream_id, v1::Band& out) {
  auto payload = encode_band(band.values, encoding);
  if (!payload) return payload.error();
  out.set_stream_id(stream_id);
  out.set_model_id(std::string(model_id));
  out.set_selection_hash(std::string(selection_hash));
  out.set_band(static_cast<std::uint32_t>(band.band));
  out.set_encoding(to_proto(encoding));
  out.set_count(static_cast<std::uint32_t>(band.values.size()));
  out.set_scale(encoding == BandEncoding::kQuantized16 ? quantized16_scale(band.values) : 0.0);
  out.set_payload(std::move(*payload));
  return true;
}

std::string serialized_error(v1::ErrorCode code, std::string_view message, const std::uint32_t* stream_id) {
  v1::ServerMessage m;
  auto* e = m.mutable_error();
  e->set_code(code);
  e->set_message(std::string(message));
  if (stream_id) e->set_stream_id(*stream_id);
  return m.SerializeAsString();
}

}  // namespace chihat::server
