// Reconstructions served over HTTP: GET /v1/models/{id}/filtered (the low-pass filtered solid)
// and POST /v1/transfer (one model's bands added to another's), both as PLY or OBJ meshes.

#include <algorithm>
#include <cmath>
#include <iterator>

#include "chihat/base/sha1.hpp"
#include "chihat/base/text_parse.hpp"
#include "chihat/bands/model_bands.hpp"
#include "chihat/mesh/mesh_io.hpp"
#include "chihat/recon/reconstruct.hpp"
#include "chihat/recon/transfer.hpp"
#include "core/http_endpoints.hpp"
#include "core/http_response.hpp"

namespace chihat::server::api {

namespace {

// Bands 0..to of a whole model, from the cache (computed on a miss), as reconstruction input;
// full-spectrum fills within fill_tolerance (0: the server's own).
Result<ModelBands> model_bands(Service& service, const Model& model, int to, double fill_tolerance) {
  ModelSource source = model.source;
  source.fill_tolerance = fill_tolerance;
  ModelBands out{source.frame, {}};
  out.bands.reserve(static_cast<std::size_t>(to + 1));
  auto plan = service.plan(model, source, 0, to);
  if (!plan) return plan.error();
  for (int b = 0; b <= to; ++b) {
    if (!service.ready()) return make_error(ErrorCode::kInternal, "server is shutting down");
    auto band = service.band(model, source, b, plan->step_for(b));
    if (!band) return band.error();
    out.bands.push_back((*band)->values);
  }
  return out;
}

// The reconstructed mesh as the response body: binary PLY (double) or OBJ.
Response mesh_response(Service& service, const Request& request, const TriangleMesh& mesh, MeshFormat format,
                       const std::string& filename) {
  auto bytes = encode_mesh(mesh, format);
  if (!bytes) return from_error(service, request, bytes.error());
  Response r = make_response(service, request, http::status::ok, std::move(*bytes),
                             format == MeshFormat::kObj ? "model/obj" : "application/octet-stream");
  r.set(http::field::content_disposition, "attachment; filename=\"" + filename + "\"");
  return r;
}

// format= of a reconstruction: ply (the default) or obj.
Result<MeshFormat> reconstruction_format(const std::string* text) {
  if (!text || *text == "ply") return MeshFormat::kPly;
  if (*text == "obj") return MeshFormat::kObj;
  return make_error(ErrorCode::kInvalidArgument, "format must be ply or obj");
}

}  // namespace

// GET /v1/models/{id}/filtered?cutoff=B[&window=lanczos|gaussian|none][&format=ply|obj]
// [&tolerance=T]: the low-pass filtered solid (bands 0..B, windowed, reconstructed). Its bytes
// depend only on the content and the parameters, so it carries a strong ETag like the bands.
Response get_filtered(Service& service, const Request& request, const Target& target, const ModelPtr& model) {
  if (auto refused = refuse_unknown_parameters(service, request, target, {"cutoff", "window", "format", "tolerance"})) {
    return std::move(*refused);
  }
  int cutoff = -1;
  const std::string* cutoff_text = query_value(target, "cutoff");
  if (!cutoff_text || !text::parse_integer(*cutoff_text, cutoff) || cutoff < 0) {
    return error_response(service, request, http::status::bad_request, error_code::kInvalidArgument,
                          "cutoff must be a band index >= 0");
  }
  if (cutoff > service.limits().max_band) {
    return error_response(service, request, http::status::bad_request, error_code::kLimit,
                          "cutoff " + std::to_string(cutoff) + " above this server's max_band " +
                              std::to_string(service.limits().max_band));
  }
  ReconstructOptions options;
  options.band = cutoff;
  if (const std::string* w = query_value(target, "window")) {
    auto window = parse_window(*w);
    if (!window) return from_error(service, request, window.error());
    options.window = *window;
  }
  auto format = reconstruction_format(query_value(target, "format"));
  if (!format) return from_error(service, request, format.error());
  auto tolerance = tolerance_parameter(service, target);
  if (!tolerance) return from_error(service, request, tolerance.error());
  // The key text names a looser tolerance (ModelKey::fill_tolerance), so the ETag tells the two apart.
  ModelSource keyed = model->source;
  keyed.fill_tolerance = *tolerance;
  const std::string etag = strong_etag("chihat-http-filtered v1 " + model_key(keyed).text() +
                                       " cutoff=" + std::to_string(cutoff) + " window=" + to_string(options.window) +
                                       " format=" + to_string(*format));
  if (etag_matches(header_field(request, http::field::if_none_match), etag)) {
    return not_modified(service, request, {{http::field::etag, etag}});
  }
  auto bands = model_bands(service, *model, cutoff, *tolerance);
  if (!bands) return from_error(service, request, bands.error());
  auto lod = reconstruct(*bands, options);
  if (!lod) return from_error(service, request, lod.error());
  Response r = mesh_response(service, request, lod->mesh, *format,
                             model->id + "-filtered-" + std::to_string(cutoff) + "." + to_string(*format));
  r.set(http::field::etag, etag);
  r.set(http::field::cache_control, kRevalidateCacheControl);
  return r;
}

// POST /v1/transfer with {"source": id, "target": id, "from_band": B0, "to_band": B1, "gain": G,
// "window": …, "format": "ply"|"obj", "tolerance": T}: the target's bands plus G times the source's bands
// B0..B1 (each in its own frame: the source scaled into the target's cube), reconstructed.
Response post_transfer(Service& service, const Request& request) {
  const json doc = json::parse(request.body(), nullptr, /*allow_exceptions=*/false);
  auto bad = [&](const std::string& message) {
    return error_response(service, request, http::status::bad_request, error_code::kInvalidArgument,
                          "transfer: " + message);
  };
  if (doc.is_discarded() || !doc.is_object()) return bad("body must be a JSON object");
  for (const auto& item : doc.items()) {
    // A named reference, not a structured binding: clang 14 (the fuzz build) cannot capture those.
    const std::string& key = item.key();
    static const char* const kKnown[] = {"source", "target", "from_band", "to_band", "gain", "window", "format", "tolerance"};
    if (std::find_if(std::begin(kKnown), std::end(kKnown), [&](const char* k) { return key == k; }) ==
        std::end(kKnown)) {
      return bad("unknown field '" + key.substr(0, 32) + "'");
    }
  }
  if (!doc.contains("source") || !doc["source"].is_string() || !doc.contains("target") || !doc["target"].is_string()) {
    return bad("source and target must be model ids");
  }
  auto band_field = [&](const char* name, int fallback, int& out) {
    if (!doc.contains(name)) return (out = fallback), true;
    if (!doc[name].is_number_integer()) return false;
    const auto v = doc[name].get<std::int64_t>();
    if (v < 0 || v > service.limits().max_band) return false;
    out = static_cast<int>(v);
    return true;
  };
  int from_band = 0, to_band = 0;
  if (!band_field("from_band", -1, from_band) || from_band < 0) {
    return bad("from_band must be a band index in 0.." + std::to_string(service.limits().max_band));
  }
  if (!band_field("to_band", from_band, to_band) || to_band < from_band) {
    return bad("to_band must be a band index in from_band.." + std::to_string(service.limits().max_band));
  }
  double gain = 1.0;
  if (doc.contains("gain")) {
    if (!doc["gain"].is_number() || !std::isfinite(doc["gain"].get<double>())) return bad("gain must be a number");
    gain = doc["gain"].get<double>();
  }
  double tolerance = 0;
  if (doc.contains("tolerance")) {
    if (!doc["tolerance"].is_number() || !std::isfinite(doc["tolerance"].get<double>())) {
      return bad("tolerance must be a number, e.g. 1e-8");
    }
    auto checked = service.fill_tolerance(doc["tolerance"].get<double>());
    if (!checked) return from_error(service, request, checked.error());
    tolerance = *checked;
  }
  ReconstructOptions options;
  options.band = to_band;
  if (doc.contains("window")) {
    if (!doc["window"].is_string()) return bad("window must be a string");
    auto window = parse_window(doc["window"].get<std::string>());
    if (!window) return from_error(service, request, window.error());
    options.window = *window;
  }
  const std::string format_text = doc.contains("format") && doc["format"].is_string() ? doc["format"].get<std::string>() : "ply";
  auto format = reconstruction_format(&format_text);
  if (!format) return from_error(service, request, format.error());
  ModelPtr source = service.catalog().find(doc["source"].get<std::string>());
  ModelPtr target_model = service.catalog().find(doc["target"].get<std::string>());
  if (!source || !target_model) {
    return error_response(service, request, http::status::not_found, error_code::kNotFound,
                          "transfer: no model '" + (source ? doc["target"] : doc["source"]).get<std::string>() + "'");
  }
  auto source_bands = model_bands(service, *source, to_band, tolerance);
  if (!source_bands) return from_error(service, request, source_bands.error());
  auto target_bands = model_bands(service, *target_model, to_band, tolerance);
  if (!target_bands) return from_error(service, request, target_bands.error());
  auto combined = transfer_bands(*target_bands, *source_bands, from_band, to_band, gain);
  if (!combined) return from_error(service, request, combined.error());
  auto lod = reconstruct(*combined, options);
  if (!lod) return from_error(service, request, lod.error());
  Response r = mesh_response(service, request, lod->mesh, *format,
                             target_model->id + "-from-" + source->id + "." + to_string(*format));
  r.set(http::field::cache_control, "no-store");
  return r;
}

}  // namespace chihat::server::api
