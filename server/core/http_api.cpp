#include "core/http_api.hpp"

#include <algorithm>
#include <charconv>
#include <cmath>
#include <map>
#include <numeric>
#include <vector>

#include <nlohmann/json.hpp>

#include "chihat/bands/bands.hpp"
#include "chihat/mesh/content_hash.hpp"
#include "chihat/exact/exact_transform.hpp"
#include "chihat/mesh/mesh_check.hpp"
#include "chihat/store/model_edit.hpp"
#include "chihat/mesh/mesh_io.hpp"
#include "chihat/recon/reconstruct.hpp"
#include "chihat/base/text_parse.hpp"
#include "chihat/recon/transfer.hpp"
#include "core/band_formats.hpp"
#include "core/wire.hpp"

namespace chihat::server {

namespace {

using json = nlohmann::json;

// Bands and coefficients of a given content never change: a year is the conventional
// "forever" of Cache-Control (RFC 9111 advises against more).
constexpr const char* kImmutableCacheControl = "public, max-age=31536000, immutable";
// Without the content hash in the URL the id may later name other content: caches may keep the
// response but must revalidate it (a cheap 304 by ETag).
constexpr const char* kRevalidateCacheControl = "public, no-cache";
// Query strings longer than this are refused before parsing: no legitimate request needs more
// (a selection's runs are bounded separately).
constexpr std::size_t kMaxQueryParameters = 16;
// Version of the HTTP band renderings, part of every ETag: bump when a rendering changes.
constexpr int kHttpBandFormatVersion = 1;

std::string_view field(const Request& request, http::field name) {
  auto it = request.find(name);
  if (it == request.end()) return {};
  return {it->value().data(), it->value().size()};
}

void set_common_headers(const Service& service, const Request& request, Response& response) {
  response.set(http::field::server, service.options().server_name);
  const std::string origin = service.allowed_origin(field(request, http::field::origin));
  if (!origin.empty()) {
    response.set(http::field::access_control_allow_origin, origin);
    response.set(http::field::access_control_expose_headers, "ETag, Content-Length, Location");
    if (origin != "*") response.insert(http::field::vary, "Origin");
  }
}

Response make_response(const Service& service, const Request& request, http::status status,
                       std::string body, std::string_view type) {
  Response response{status, request.version()};
  set_common_headers(service, request, response);
  if (!type.empty()) response.set(http::field::content_type, type);
  response.body() = std::move(body);
  response.keep_alive(request.keep_alive());
  response.prepare_payload();
  return response;
}

// Strings in bodies can come from clients (query parameters echoed in errors, upload names) and
// need not be UTF-8: dump() would throw on them; invalid bytes become U+FFFD instead.
std::string dump_json(const json& body) { return body.dump(-1, ' ', false, json::error_handler_t::replace); }

Response json_response(const Service& service, const Request& request, http::status status, const json& body) {
  return make_response(service, request, status, dump_json(body), "application/json");
}

// A chihat::Error as an HTTP status and code.
Response from_error(const Service& service, const Request& request, const Error& error) {
  switch (error.code) {
    case ErrorCode::kInvalidArgument:
      return error_response(service, request, http::status::bad_request, error_code::kInvalidArgument, error.message);
    case ErrorCode::kParse:
      return error_response(service, request, http::status::bad_request, error_code::kParse, error.message);
    case ErrorCode::kLimit:
      return error_response(service, request, http::status::payload_too_large, error_code::kLimit, error.message);
    case ErrorCode::kInvalidMesh:
      return error_response(service, request, http::status::unprocessable_entity, error_code::kInvalidMesh,
                            error.message);
    case ErrorCode::kNotFound:
      return error_response(service, request, http::status::not_found, error_code::kNotFound, error.message);
    case ErrorCode::kIo:
    case ErrorCode::kInternal:
      break;
  }
  return error_response(service, request, http::status::internal_server_error, error_code::kInternal, error.message);
}

struct Target {
  std::vector<std::string_view> segments;  // "/v1/models/x" -> {"v1", "models", "x"}
  std::map<std::string, std::string, std::less<>> query;
};

// nullopt with `problem` set when the target is malformed.
std::optional<Target> parse_target(std::string_view target, std::string& problem) {
  Target out;
  const std::size_t q = target.find('?');
  const std::string_view path = target.substr(0, q);
  if (path.empty() || path.front() != '/') {
    problem = "request target must be an absolute path";
    return std::nullopt;
  }
  std::size_t start = 1;
  while (start <= path.size()) {
    const std::size_t slash = path.find('/', start);
    const std::string_view seg = path.substr(start, slash == std::string_view::npos ? std::string_view::npos : slash - start);
    // A trailing slash is tolerated ("/v1/models/"); empty inner segments are not.
    if (!seg.empty()) {
      out.segments.push_back(seg);
    } else if (slash != std::string_view::npos) {
      problem = "empty path segment";
      return std::nullopt;
    }
    if (slash == std::string_view::npos) break;
    start = slash + 1;
  }
  if (q == std::string_view::npos) return out;
  std::string_view query = target.substr(q + 1);
  std::size_t count = 0;
  while (!query.empty()) {
    const std::size_t amp = query.find('&');
    const std::string_view pair = query.substr(0, amp);
    query = amp == std::string_view::npos ? std::string_view{} : query.substr(amp + 1);
    if (pair.empty()) continue;
    if (++count > kMaxQueryParameters) {
      problem = "too many query parameters";
      return std::nullopt;
    }
    const std::size_t eq = pair.find('=');
    bool ok_key = true, ok_value = true;
    std::string key = percent_decode(pair.substr(0, eq), ok_key);
    std::string value = eq == std::string_view::npos ? std::string() : percent_decode(pair.substr(eq + 1), ok_value);
    if (!ok_key || !ok_value) {
      problem = "malformed percent-encoding in the query";
      return std::nullopt;
    }
    if (!out.query.emplace(std::move(key), std::move(value)).second) {
      problem = "query parameter given twice";
      return std::nullopt;
    }
  }
  return out;
}

const std::string* query_value(const Target& target, std::string_view name) {
  auto it = target.query.find(name);
  return it == target.query.end() ? nullptr : &it->second;
}

// Names the parameters a route does not know, so that a typo ("form=1") is an error rather
// than a silently ignored default.
std::optional<std::string> unknown_parameter(const Target& target, std::initializer_list<std::string_view> known) {
  for (const auto& [key, value] : target.query) {
    if (std::find(known.begin(), known.end(), key) == known.end()) return key;
  }
  return std::nullopt;
}

bool parse_int(std::string_view s, int& out) { return text::parse_integer(s, out); }

// The response format: format= wins over Accept; no preference means JSON. nullopt: nothing
// acceptable among `allowed`.
std::optional<BandFormat> negotiate(const Target& target, std::string_view accept,
                                    std::initializer_list<BandFormat> allowed, std::string& problem) {
  auto permitted = [&](BandFormat f) { return std::find(allowed.begin(), allowed.end(), f) != allowed.end(); };
  if (const std::string* format = query_value(target, "format")) {
    for (BandFormat f : {BandFormat::kJson, BandFormat::kProtobuf, BandFormat::kNpy}) {
      if (*format == to_string(f) && permitted(f)) return f;
    }
    problem = "format '" + format->substr(0, 32) + "' not offered here";
    return std::nullopt;
  }
  if (accept.empty()) return BandFormat::kJson;
  // Media ranges in order of quality, ties in the client's order; q=0 excludes.
  struct Range {
    std::string type;
    double q;
    std::size_t order;
  };
  std::vector<Range> ranges;
  std::size_t order = 0;
  while (!accept.empty() && ranges.size() < 32) {
    const std::size_t comma = accept.find(',');
    std::string_view item = accept.substr(0, comma);
    accept = comma == std::string_view::npos ? std::string_view{} : accept.substr(comma + 1);
    double q = 1;
    const std::size_t semi = item.find(';');
    std::string_view params = semi == std::string_view::npos ? std::string_view{} : item.substr(semi + 1);
    item = item.substr(0, semi);
    while (!params.empty()) {
      const std::size_t next = params.find(';');
      std::string_view p = params.substr(0, next);
      params = next == std::string_view::npos ? std::string_view{} : params.substr(next + 1);
      while (!p.empty() && p.front() == ' ') p.remove_prefix(1);
      if (p.substr(0, 2) == "q=") {
        double v = 1;
        auto [ptr, ec] = std::from_chars(p.data() + 2, p.data() + p.size(), v);
        if (ec == std::errc() && ptr == p.data() + p.size() && v >= 0 && v <= 1) q = v;
      }
    }
    while (!item.empty() && item.front() == ' ') item.remove_prefix(1);
    while (!item.empty() && item.back() == ' ') item.remove_suffix(1);
    std::string type(item);
    std::transform(type.begin(), type.end(), type.begin(), [](unsigned char c) { return std::tolower(c); });
    ranges.push_back({std::move(type), q, order++});
  }
  std::stable_sort(ranges.begin(), ranges.end(), [](const Range& a, const Range& b) { return a.q > b.q; });
  for (const Range& r : ranges) {
    if (r.q <= 0) continue;
    if (r.type == "*/*" || r.type == "application/*") {
      for (BandFormat f : allowed) return f;
    }
    if (r.type == "application/json" && permitted(BandFormat::kJson)) return BandFormat::kJson;
    if ((r.type == "application/protobuf" || r.type == "application/x-protobuf") && permitted(BandFormat::kProtobuf)) {
      return BandFormat::kProtobuf;
    }
    if ((r.type == "application/x-npy" || r.type == "application/octet-stream") && permitted(BandFormat::kNpy)) {
      return BandFormat::kNpy;
    }
  }
  problem = "none of the Accept types is offered; use application/json";
  if (permitted(BandFormat::kProtobuf)) problem += ", application/protobuf";
  if (permitted(BandFormat::kNpy)) problem += ", application/x-npy";
  return std::nullopt;
}

json vec_json(Vec3 v) { return json::array({v.x, v.y, v.z}); }

json model_json(const Model& model, int max_band) {
  return json{{"id", model.id},
              {"name", model.name},
              {"content_hash", model.source.content_hash},
              {"triangles", model.stats.triangles},
              {"vertices", model.stats.vertices},
              {"volume", model.stats.volume},
              {"bbox_min", vec_json(model.stats.bbox.min)},
              {"bbox_max", vec_json(model.stats.bbox.max)},
              {"frame_centre", vec_json(model.source.frame.centre())},
              {"frame_period", model.source.frame.period()},
              {"bands_available", model.availability->available()},
              {"max_band", max_band}};
}

bool is_write(http::verb method) {
  return method == http::verb::put || method == http::verb::patch || method == http::verb::delete_;
}

std::optional<Response> check_write_auth(const Service& service, const Request& request) {
  if (!service.writing_enabled()) {
    return error_response(service, request, http::status::forbidden, error_code::kForbidden,
                          "writing is disabled on this server (no --token configured)");
  }
  if (!service.authorized(field(request, http::field::authorization))) {
    Response r = error_response(service, request, http::status::unauthorized, error_code::kUnauthorized,
                                "missing or wrong bearer token");
    r.set(http::field::www_authenticate, "Bearer realm=\"chihat\"");
    return r;
  }
  return std::nullopt;
}

// ---------------------------------------------------------------------------------------------
// Routes

Response get_models(Service& service, const Request& request, const Target& target) {
  std::string problem;
  if (auto unknown = unknown_parameter(target, {"format"})) {
    return error_response(service, request, http::status::bad_request, error_code::kInvalidArgument,
                          "unknown query parameter '" + unknown->substr(0, 32) + "'");
  }
  auto format = negotiate(target, field(request, http::field::accept), {BandFormat::kJson, BandFormat::kProtobuf}, problem);
  if (!format) return error_response(service, request, http::status::not_acceptable, error_code::kNotAcceptable, problem);
  const auto models = service.catalog().list();
  Response r = [&] {
    if (*format == BandFormat::kProtobuf) {
      v1::ModelList list;
      for (const auto& m : models) fill_model_info(*m, service.limits().max_band, *list.add_models());
      return make_response(service, request, http::status::ok, list.SerializeAsString(), "application/protobuf");
    }
    json list = json::array();
    for (const auto& m : models) list.push_back(model_json(*m, service.limits().max_band));
    return json_response(service, request, http::status::ok, json{{"models", std::move(list)}});
  }();
  r.set(http::field::cache_control, "no-cache");
  r.set(http::field::vary, "Accept");
  return r;
}

Response get_model(Service& service, const Request& request, const Target& target, const ModelPtr& model) {
  std::string problem;
  if (auto unknown = unknown_parameter(target, {"format"})) {
    return error_response(service, request, http::status::bad_request, error_code::kInvalidArgument,
                          "unknown query parameter '" + unknown->substr(0, 32) + "'");
  }
  auto format = negotiate(target, field(request, http::field::accept), {BandFormat::kJson, BandFormat::kProtobuf}, problem);
  if (!format) return error_response(service, request, http::status::not_acceptable, error_code::kNotAcceptable, problem);
  Response r = [&] {
    if (*format == BandFormat::kProtobuf) {
      v1::ModelInfo info;
      fill_model_info(*model, service.limits().max_band, info);
      return make_response(service, request, http::status::ok, info.SerializeAsString(), "application/protobuf");
    }
    return json_response(service, request, http::status::ok, model_json(*model, service.limits().max_band));
  }();
  // bands_available changes as bands are computed: always revalidate.
  r.set(http::field::cache_control, "no-cache");
  r.set(http::field::vary, "Accept");
  return r;
}

// Parses the selection= parameter (absent: the whole model).
Result<Selection> selection_parameter(const Service& service, const Target& target) {
  const std::string* text = query_value(target, "selection");
  if (!text) return Selection::all();
  auto selection = parse_selection_text(*text, service.limits().max_selection_items);
  if (!selection) return selection;
  SelectionOptions options;
  options.max_indices = service.limits().max_selection_items;
  auto valid = validate(*selection, options);
  if (!valid) return valid.error();
  return selection;
}

Response get_bands(Service& service, const Request& request, const Target& target, const ModelPtr& model) {
  const ServerLimits& limits = service.limits();
  if (auto unknown = unknown_parameter(target, {"from", "to", "selection", "encoding", "format", "content_hash"})) {
    return error_response(service, request, http::status::bad_request, error_code::kInvalidArgument,
                          "unknown query parameter '" + unknown->substr(0, 32) + "'");
  }
  int from = 0, to = 0;
  const std::string* from_text = query_value(target, "from");
  const std::string* to_text = query_value(target, "to");
  if (from_text && !parse_int(*from_text, from)) {
    return error_response(service, request, http::status::bad_request, error_code::kInvalidArgument,
                          "from must be an integer");
  }
  to = from;
  if (to_text && !parse_int(*to_text, to)) {
    return error_response(service, request, http::status::bad_request, error_code::kInvalidArgument,
                          "to must be an integer");
  }
  if (from < 0 || to < from) {
    return error_response(service, request, http::status::bad_request, error_code::kInvalidArgument,
                          "band range must satisfy 0 <= from <= to");
  }
  if (to > limits.max_band) {
    return error_response(service, request, http::status::bad_request, error_code::kLimit,
                          "band " + std::to_string(to) + " above this server's max_band " +
                              std::to_string(limits.max_band));
  }
  if (to - from + 1 > limits.max_bands_per_http_request) {
    return error_response(service, request, http::status::bad_request, error_code::kLimit,
                          std::to_string(to - from + 1) + " bands requested, at most " +
                              std::to_string(limits.max_bands_per_http_request) + " per request");
  }
  const std::size_t values = cumulative_size(to) - cumulative_size(from - 1);
  if (values > limits.max_values_per_http_request) {
    return error_response(service, request, http::status::bad_request, error_code::kLimit,
                          "bands " + std::to_string(from) + ".." + std::to_string(to) + " hold " +
                              std::to_string(values) + " coefficients, at most " +
                              std::to_string(limits.max_values_per_http_request) +
                              " per request: ask for fewer bands (or stream them over the WebSocket)");
  }
  BandEncoding encoding = kDefaultBandEncoding;
  if (const std::string* e = query_value(target, "encoding")) {
    auto parsed = parse_band_encoding(*e);
    if (!parsed) return from_error(service, request, parsed.error());
    encoding = *parsed;
  }
  auto selection = selection_parameter(service, target);
  if (!selection) {
    return error_response(service, request, http::status::bad_request,
                          selection.error().code == ErrorCode::kLimit ? error_code::kLimit : error_code::kInvalidArgument,
                          selection.error().message);
  }
  std::string problem;
  auto format = negotiate(target, field(request, http::field::accept),
                          {BandFormat::kJson, BandFormat::kProtobuf, BandFormat::kNpy}, problem);
  if (!format) return error_response(service, request, http::status::not_acceptable, error_code::kNotAcceptable, problem);
  bool pinned = false;
  if (const std::string* hash = query_value(target, "content_hash")) {
    if (*hash != model->source.content_hash) {
      return error_response(service, request, http::status::conflict, error_code::kConflict,
                            "model '" + model->id + "' now has content " + model->source.content_hash);
    }
    pinned = true;
  }
  // The ETag is a function of everything the bytes depend on, computed from the description of
  // the selection: equal descriptions of equal content give equal bytes, so a 304 needs no work.
  const std::string etag = "\"" +
                           sha1_hex("chihat-http-bands v" + std::to_string(kHttpBandFormatVersion) +
                                    " codec=" + std::to_string(kBandCodecVersion) + " " +
                                    model_key(model->source).text() + " select=" + canonical_text(*selection) +
                                    " from=" + std::to_string(from) + " to=" + std::to_string(to) +
                                    " encoding=" + to_string(encoding) + " format=" + to_string(*format)) +
                           "\"";
  auto cacheable = [&](Response& r) {
    r.set(http::field::etag, etag);
    r.set(http::field::cache_control, pinned ? kImmutableCacheControl : kRevalidateCacheControl);
    r.set(http::field::vary, "Accept");
  };
  if (etag_matches(field(request, http::field::if_none_match), etag)) {
    Response r{http::status::not_modified, request.version()};
    set_common_headers(service, request, r);
    cacheable(r);
    r.keep_alive(request.keep_alive());
    return r;
  }
  auto resolved = resolve_selection(*model, *selection, limits.max_selection_items);
  if (!resolved) return from_error(service, request, resolved.error());
  BandSet set;
  set.model_id = model->id;
  set.selection_hash = resolved->wire_selection_hash;
  set.encoding = encoding;
  set.from = from;
  set.to = to;
  for (int b = from; b <= to; ++b) {
    if (!service.ready()) {
      return error_response(service, request, http::status::service_unavailable, error_code::kUnavailable,
                            "server is shutting down");
    }
    auto band = service.band(*model, resolved->source, b);
    if (!band) return from_error(service, request, band.error());
    set.bands.push_back(std::move(*band));
  }
  auto body = render_bands(set, *format);
  if (!body) return from_error(service, request, body.error());
  service.metrics().http_bands_served.fetch_add(static_cast<std::uint64_t>(to - from + 1));
  Response r = make_response(service, request, http::status::ok, std::move(*body), content_type(*format));
  cacheable(r);
  return r;
}

// Index of k's representative within band_wavenumbers(band_of(k)): canonical order is
// increasing |k|², then lexicographic.
std::size_t index_in_band(const std::vector<Wavenumber>& ks, const Wavenumber& k) {
  auto norm2 = [](const Wavenumber& v) {
    return static_cast<long long>(v[0]) * v[0] + static_cast<long long>(v[1]) * v[1] +
           static_cast<long long>(v[2]) * v[2];
  };
  auto less = [&](const Wavenumber& a, const Wavenumber& b) {
    const long long na = norm2(a), nb = norm2(b);
    return na != nb ? na < nb : a < b;
  };
  auto it = std::lower_bound(ks.begin(), ks.end(), k, less);
  return it != ks.end() && *it == k ? static_cast<std::size_t>(it - ks.begin()) : ks.size();
}

Response get_coefficient(Service& service, const Request& request, const Target& target, const ModelPtr& model) {
  if (auto unknown = unknown_parameter(target, {"k", "selection"})) {
    return error_response(service, request, http::status::bad_request, error_code::kInvalidArgument,
                          "unknown query parameter '" + unknown->substr(0, 32) + "'");
  }
  const std::string* k_text = query_value(target, "k");
  if (!k_text) {
    return error_response(service, request, http::status::bad_request, error_code::kInvalidArgument,
                          "k=l,m,n is required");
  }
  auto k = parse_wavenumber(*k_text);
  if (!k) return from_error(service, request, k.error());
  const int band = band_of(*k);
  if (band > service.limits().max_band) {
    return error_response(service, request, http::status::bad_request, error_code::kLimit,
                          "k lies in band " + std::to_string(band) + ", above max_band " +
                              std::to_string(service.limits().max_band));
  }
  auto selection = selection_parameter(service, target);
  if (!selection) return from_error(service, request, selection.error());
  auto resolved = resolve_selection(*model, *selection, service.limits().max_selection_items);
  if (!resolved) return from_error(service, request, resolved.error());
  const bool representative = is_representative(*k);
  const Wavenumber rep = representative ? *k : Wavenumber{-(*k)[0], -(*k)[1], -(*k)[2]};
  std::complex<double> value;
  bool cached = false;
  // A cached band holds the value already; otherwise one coefficient costs O(T), far less than
  // the band around it.
  if (BandPtr hit = service.cache().find(model_key(resolved->source), band)) {
    const auto ks = band_wavenumbers(band);
    const std::size_t i = index_in_band(ks, rep);
    if (i < hit->values.size()) {
      value = hit->values[i];
      cached = true;
    }
  }
  if (!cached) {
    std::vector<std::uint32_t> all;
    std::span<const std::uint32_t> picked;
    if (resolved->source.triangles) {
      picked = *resolved->source.triangles;
    } else {
      all.resize(model->mesh->triangles.size());
      std::iota(all.begin(), all.end(), 0u);
      picked = all;
    }
    const ExactTransform transform(*model->mesh, picked, model->source.frame.centre());
    const Wavenumber ks[1] = {rep};
    value = fourier_coefficients(transform, model->source.frame, ks)[0];
  }
  if (!representative) value = std::conj(value);
  json body{{"model_id", model->id},
            {"selection_hash", resolved->wire_selection_hash},
            {"k", {(*k)[0], (*k)[1], (*k)[2]}},
            {"band", band},
            {"re", value.real()},
            {"im", value.imag()}};
  Response r = json_response(service, request, http::status::ok, body);
  r.set(http::field::cache_control, kRevalidateCacheControl);
  return r;
}

Result<MeshFormat> mesh_format_parameter(const Target& target) {
  const std::string* name = query_value(target, "mesh_format");
  if (!name) return MeshFormat::kUnknown;
  for (MeshFormat f : {MeshFormat::kObj, MeshFormat::kOff, MeshFormat::kPly, MeshFormat::kStl}) {
    std::string lower = to_string(f);
    std::transform(lower.begin(), lower.end(), lower.begin(), [](unsigned char c) { return std::tolower(c); });
    if (*name == lower) return f;
  }
  return make_error(ErrorCode::kInvalidArgument, "mesh_format must be obj, off, ply or stl");
}

MeshLimits upload_limits(const ServerLimits& limits) {
  MeshLimits m;
  m.max_triangles = limits.max_triangles_per_model;
  // A closed mesh has about half as many vertices as triangles; three per triangle bounds any
  // file that could still be valid.
  m.max_vertices = 3 * limits.max_triangles_per_model;
  m.max_file_bytes = limits.max_upload_bytes;
  return m;
}

Response put_model(Service& service, const Request& request, const Target& target, std::string_view id) {
  if (auto unknown = unknown_parameter(target, {"mesh_format", "name"})) {
    return error_response(service, request, http::status::bad_request, error_code::kInvalidArgument,
                          "unknown query parameter '" + unknown->substr(0, 32) + "'");
  }
  if (request.body().empty()) {
    return error_response(service, request, http::status::bad_request, error_code::kParse,
                          "empty body: PUT the mesh file (OBJ, OFF, PLY or STL) as the request body");
  }
  auto format = mesh_format_parameter(target);
  if (!format) return from_error(service, request, format.error());
  auto mesh = parse_mesh(request.body(), *format, id, upload_limits(service.limits()));
  if (!mesh) return from_error(service, request, mesh.error());
  auto solid = make_solid(std::move(*mesh), id);
  if (!solid) return from_error(service, request, solid.error());
  if (solid->report.triangles > service.limits().max_triangles_per_model) {
    return error_response(service, request, http::status::payload_too_large, error_code::kLimit,
                          "mesh has " + std::to_string(solid->report.triangles) + " triangles, at most " +
                              std::to_string(service.limits().max_triangles_per_model) + " allowed");
  }
  const std::string* name = query_value(target, "name");
  std::vector<std::string> warnings = solid->report.warnings;
  auto model = make_model(std::string(id), name ? name->substr(0, 256) : std::string(id), std::move(*solid),
                          service.cache(), service.limits().max_band);
  if (!model) return from_error(service, request, model.error());
  const bool created = service.catalog().put(*model);
  service.metrics().uploads.fetch_add(1);
  json body = model_json(**model, service.limits().max_band);
  body["warnings"] = warnings;
  Response r = json_response(service, request, created ? http::status::created : http::status::ok, body);
  r.set(http::field::location, "/v1/models/" + std::string(id));
  return r;
}

// The JSON form of a MeshEdit (docs/server.md). Unknown keys are errors, so a misspelt field
// cannot silently turn an edit into a no-op.
Result<MeshEdit> parse_edit(std::string_view body) {
  const json doc = json::parse(body, nullptr, /*allow_exceptions=*/false);
  auto bad = [](std::string message) { return make_error(ErrorCode::kInvalidArgument, "edit: " + std::move(message)); };
  if (doc.is_discarded()) return make_error(ErrorCode::kParse, "edit: body is not valid JSON");
  if (!doc.is_object()) return bad("body must be a JSON object");
  auto index = [](const json& v, std::uint32_t& out) {
    if (!v.is_number_unsigned() || v.get<std::uint64_t>() > UINT32_MAX) return false;
    out = static_cast<std::uint32_t>(v.get<std::uint64_t>());
    return true;
  };
  auto point = [](const json& v, Vec3& out) {
    if (!v.is_array() || v.size() != 3) return false;
    for (const auto& c : v) {
      if (!c.is_number() || !std::isfinite(c.get<double>())) return false;
    }
    out = {v[0].get<double>(), v[1].get<double>(), v[2].get<double>()};
    return true;
  };
  MeshEdit edit;
  for (const auto& [key, value] : doc.items()) {
    if (!value.is_array()) return bad(key + " must be an array");
    if (key == "removed_triangles") {
      for (const auto& v : value) {
        std::uint32_t i = 0;
        if (!index(v, i)) return bad("removed_triangles holds a value that is not a triangle index");
        edit.removed_triangles.push_back(i);
      }
    } else if (key == "added_vertices") {
      for (const auto& v : value) {
        Vec3 p;
        if (!point(v, p)) return bad("added_vertices entries must be [x, y, z] finite numbers");
        edit.added_vertices.push_back(p);
      }
    } else if (key == "added_triangles") {
      for (const auto& v : value) {
        Triangle t{};
        if (!v.is_array() || v.size() != 3 || !index(v[0], t[0]) || !index(v[1], t[1]) || !index(v[2], t[2])) {
          return bad("added_triangles entries must be [a, b, c] vertex indices");
        }
        edit.added_triangles.push_back(t);
      }
    } else if (key == "moved_vertices") {
      for (const auto& v : value) {
        VertexMove move;
        if (!v.is_object() || !v.contains("vertex") || !v.contains("position") || v.size() != 2 ||
            !index(v["vertex"], move.vertex) || !point(v["position"], move.position)) {
          return bad("moved_vertices entries must be {\"vertex\": i, \"position\": [x, y, z]}");
        }
        edit.moved_vertices.push_back(move);
      }
    } else {
      return bad("unknown field '" + key.substr(0, 32) + "'");
    }
  }
  return edit;
}

Response patch_model(Service& service, const Request& request, const Target& target, const ModelPtr& model) {
  if (auto unknown = unknown_parameter(target, {})) {
    return error_response(service, request, http::status::bad_request, error_code::kInvalidArgument,
                          "unknown query parameter '" + unknown->substr(0, 32) + "'");
  }
  auto edit = parse_edit(request.body());
  if (!edit) return from_error(service, request, edit.error());
  const std::size_t new_triangles =
      model->stats.triangles + edit->added_triangles.size() -
      std::min(edit->removed_triangles.size(), model->stats.triangles);
  if (new_triangles > service.limits().max_triangles_per_model) {
    return error_response(service, request, http::status::payload_too_large, error_code::kLimit,
                          "the edit leaves " + std::to_string(new_triangles) + " triangles, at most " +
                              std::to_string(service.limits().max_triangles_per_model) + " allowed");
  }
  // Bands already computed are updated incrementally (O(changed triangles) each) and stored
  // under the new content; the rest are computed on demand as for any model.
  const int available = model->availability->available();
  std::shared_ptr<const TriangleMesh> edited;
  if (available > 0) {
    auto result = apply_edit_cached(service.cache(), model->source, *edit, available - 1);
    if (!result) return from_error(service, request, result.error());
    edited = std::move(result->mesh);
  } else {
    auto result = apply_edit(*model->mesh, *edit);
    if (!result) return from_error(service, request, result.error());
    edited = std::make_shared<const TriangleMesh>(std::move(*result));
  }
  ModelStats stats;
  stats.triangles = edited->triangles.size();
  stats.vertices = edited->vertices.size();
  stats.volume = signed_volume(*edited);
  stats.bbox = bounding_box(*edited);
  // The frame is kept (so the old bands stay meaningful); a solid pushed out of its period cube
  // would overlap its periodic copies.
  const ModelFrame& frame = model->source.frame;
  const double half = frame.period() / 2;
  const Vec3 c = frame.centre();
  if (stats.bbox.min.x < c.x - half || stats.bbox.min.y < c.y - half || stats.bbox.min.z < c.z - half ||
      stats.bbox.max.x > c.x + half || stats.bbox.max.y > c.y + half || stats.bbox.max.z > c.z + half) {
    return error_response(service, request, http::status::unprocessable_entity, error_code::kInvalidMesh,
                          "the edit moves the solid outside its model frame; upload it again with PUT");
  }
  ModelPtr replacement =
      make_model(model->id, model->name, edited, stats, frame, service.cache(), service.limits().max_band);
  if (!service.catalog().replace_if_current(model, replacement)) {
    return error_response(service, request, http::status::conflict, error_code::kConflict,
                          "model '" + model->id + "' changed during the edit; retry");
  }
  service.metrics().edits.fetch_add(1);
  return json_response(service, request, http::status::ok, model_json(*replacement, service.limits().max_band));
}

Response method_not_allowed(const Service& service, const Request& request, const char* allow) {
  Response r = error_response(service, request, http::status::method_not_allowed, error_code::kMethodNotAllowed,
                              std::string(request.method_string()) + " not allowed here; allowed: " + allow);
  r.set(http::field::allow, allow);
  return r;
}

Response preflight(const Service& service, const Request& request) {
  Response r{http::status::no_content, request.version()};
  set_common_headers(service, request, r);
  if (!service.allowed_origin(field(request, http::field::origin)).empty()) {
    r.set(http::field::access_control_allow_methods, "GET, HEAD, PUT, PATCH, DELETE, OPTIONS");
    r.set(http::field::access_control_allow_headers, "Authorization, Content-Type, Accept, If-None-Match");
    r.set(http::field::access_control_max_age, "600");
  }
  r.keep_alive(request.keep_alive());
  return r;
}

// Bands 0..to of a whole model, from the cache (computed on a miss), as reconstruction input.
Result<ModelBands> model_bands(Service& service, const Model& model, int to) {
  ModelBands out{model.source.frame, {}};
  out.bands.reserve(static_cast<std::size_t>(to + 1));
  for (int b = 0; b <= to; ++b) {
    if (!service.ready()) return make_error(ErrorCode::kInternal, "server is shutting down");
    auto band = service.band(model, model.source, b);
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

Result<MeshFormat> mesh_format_parameter(const std::string* text) {
  if (!text || *text == "ply") return MeshFormat::kPly;
  if (*text == "obj") return MeshFormat::kObj;
  return make_error(ErrorCode::kInvalidArgument, "format must be ply or obj");
}

// GET /v1/models/{id}/filtered?cutoff=B[&window=lanczos|gaussian|none][&format=ply|obj]: the
// low-pass filtered solid (bands 0..B, windowed, reconstructed). Its bytes depend only on the
// content and the parameters, so it carries a strong ETag like the bands.
Response get_filtered(Service& service, const Request& request, const Target& target, const ModelPtr& model) {
  if (auto unknown = unknown_parameter(target, {"cutoff", "window", "format"})) {
    return error_response(service, request, http::status::bad_request, error_code::kInvalidArgument,
                          "unknown query parameter '" + unknown->substr(0, 32) + "'");
  }
  int cutoff = -1;
  const std::string* cutoff_text = query_value(target, "cutoff");
  if (!cutoff_text || !parse_int(*cutoff_text, cutoff) || cutoff < 0) {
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
  auto format = mesh_format_parameter(query_value(target, "format"));
  if (!format) return from_error(service, request, format.error());
  const std::string etag = "\"" +
                           sha1_hex("chihat-http-filtered v1 " + model_key(model->source).text() +
                                    " cutoff=" + std::to_string(cutoff) + " window=" + to_string(options.window) +
                                    " format=" + to_string(*format)) +
                           "\"";
  if (etag_matches(field(request, http::field::if_none_match), etag)) {
    Response r{http::status::not_modified, request.version()};
    set_common_headers(service, request, r);
    r.set(http::field::etag, etag);
    r.keep_alive(request.keep_alive());
    return r;
  }
  auto bands = model_bands(service, *model, cutoff);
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
// "window": …, "format": "ply"|"obj"}: the target's bands plus G times the source's bands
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
    static const char* const kKnown[] = {"source", "target", "from_band", "to_band", "gain", "window", "format"};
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
  ReconstructOptions options;
  options.band = to_band;
  if (doc.contains("window")) {
    if (!doc["window"].is_string()) return bad("window must be a string");
    auto window = parse_window(doc["window"].get<std::string>());
    if (!window) return from_error(service, request, window.error());
    options.window = *window;
  }
  const std::string format_text = doc.contains("format") && doc["format"].is_string() ? doc["format"].get<std::string>() : "ply";
  auto format = mesh_format_parameter(&format_text);
  if (!format) return from_error(service, request, format.error());
  ModelPtr source = service.catalog().find(doc["source"].get<std::string>());
  ModelPtr target_model = service.catalog().find(doc["target"].get<std::string>());
  if (!source || !target_model) {
    return error_response(service, request, http::status::not_found, error_code::kNotFound,
                          "transfer: no model '" + (source ? doc["target"] : doc["source"]).get<std::string>() + "'");
  }
  auto source_bands = model_bands(service, *source, to_band);
  if (!source_bands) return from_error(service, request, source_bands.error());
  auto target_bands = model_bands(service, *target_model, to_band);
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

Response route(Service& service, const Request& request, const Target& target) {
  const auto& s = target.segments;
  const http::verb method = request.method();
  const bool get = method == http::verb::get || method == http::verb::head;
  if (method == http::verb::options) return preflight(service, request);
  if (s.size() == 1 && (s[0] == "healthz" || s[0] == "readyz" || s[0] == "metrics")) {
    if (!get) return method_not_allowed(service, request, "GET, HEAD");
    if (s[0] == "healthz") return json_response(service, request, http::status::ok, json{{"status", "ok"}});
    if (s[0] == "readyz") {
      return service.ready()
                 ? json_response(service, request, http::status::ok, json{{"status", "ready"}})
                 : json_response(service, request, http::status::service_unavailable, json{{"status", "draining"}});
    }
    Response r = make_response(service, request, http::status::ok, service.metrics_text(),
                               "text/plain; version=0.0.4; charset=utf-8");
    r.set(http::field::cache_control, "no-store");
    return r;
  }
  if (s.size() < 2 || s[0] != "v1") {
    return error_response(service, request, http::status::not_found, error_code::kNotFound, "no such endpoint");
  }
  if (s.size() == 2 && s[1] == kStreamPath.substr(4)) {
    Response r = error_response(service, request, http::status::upgrade_required, error_code::kUpgradeRequired,
                                "this endpoint is a WebSocket (subprotocol chihat.v1)");
    r.set(http::field::upgrade, "websocket");
    return r;
  }
  if (s.size() == 2 && s[1] == "transfer") {
    if (method != http::verb::post) return method_not_allowed(service, request, "POST");
    return post_transfer(service, request);
  }
  if (s[1] != "models" || s.size() > 4) {
    return error_response(service, request, http::status::not_found, error_code::kNotFound, "no such endpoint");
  }
  if (s.size() == 2) {
    if (!get) return method_not_allowed(service, request, "GET, HEAD");
    return get_models(service, request, target);
  }
  const std::string_view id = s[2];
  if (!is_valid_model_id(id)) {
    return error_response(service, request, http::status::bad_request, error_code::kInvalidArgument,
                          "model ids are 1 to 64 characters of A-Z a-z 0-9 _ -");
  }
  if (s.size() == 3 && is_write(method)) {
    if (auto refused = check_write_auth(service, request)) return std::move(*refused);
    if (!service.ready()) {
      return error_response(service, request, http::status::service_unavailable, error_code::kUnavailable,
                            "server is shutting down");
    }
    if (method == http::verb::put) return put_model(service, request, target, id);
  }
  ModelPtr model = service.catalog().find(id);
  if (s.size() == 3) {
    if (method == http::verb::delete_) {
      if (!service.catalog().erase(id)) {
        return error_response(service, request, http::status::not_found, error_code::kNotFound,
                              "no model '" + std::string(id) + "'");
      }
      service.metrics().deletes.fetch_add(1);
      Response r{http::status::no_content, request.version()};
      set_common_headers(service, request, r);
      r.keep_alive(request.keep_alive());
      return r;
    }
    if (!get && method != http::verb::patch) return method_not_allowed(service, request, "GET, HEAD, PUT, PATCH, DELETE");
  } else if (!get) {
    return method_not_allowed(service, request, "GET, HEAD");
  }
  if (!model) {
    return error_response(service, request, http::status::not_found, error_code::kNotFound,
                          "no model '" + std::string(id) + "'");
  }
  if (s.size() == 3) {
    return method == http::verb::patch ? patch_model(service, request, target, model)
                                       : get_model(service, request, target, model);
  }
  if (s[3] == "bands") return get_bands(service, request, target, model);
  if (s[3] == "coefficient") return get_coefficient(service, request, target, model);
  if (s[3] == "filtered") return get_filtered(service, request, target, model);
  return error_response(service, request, http::status::not_found, error_code::kNotFound, "no such endpoint");
}

}  // namespace

Response error_response(const Service& service, const Request& request, http::status status,
                        std::string_view code, std::string_view message) {
  Response r = make_response(service, request, status,
                             dump_json(json{{"code", code}, {"message", message}}), "application/json");
  r.set(http::field::cache_control, "no-store");
  return r;
}

std::size_t body_limit(const Service& service, const Request& request) {
  return request.method() == http::verb::put || request.method() == http::verb::patch
             ? service.limits().max_upload_bytes
             : service.limits().max_request_body_bytes;
}

std::optional<Response> check_admission(Service& service, const Request& request,
                                        const RequestContext& context) {
  if (!service.rate_limiter().allow(context.client_address)) {
    service.metrics().rate_limited.fetch_add(1);
    Response r = error_response(service, request, http::status::too_many_requests, error_code::kRateLimited,
                                "too many requests from this address; slow down");
    r.set(http::field::retry_after, "1");
    return r;
  }
  const std::string_view length = field(request, http::field::content_length);
  std::uint64_t announced = 0;
  if (!length.empty()) {
    if (text::parse_integer(length, announced) && announced > body_limit(service, request)) {
      return error_response(service, request, http::status::payload_too_large, error_code::kPayloadTooLarge,
                            "body of " + std::to_string(announced) + " bytes exceeds the limit of " +
                                std::to_string(body_limit(service, request)));
    }
  }
  if (is_write(request.method())) {
    std::string problem;
    auto target = parse_target({request.target().data(), request.target().size()}, problem);
    // Only writes to a model id need a token; other targets are answered by the router.
    if (target && target->segments.size() == 3 && target->segments[0] == "v1" && target->segments[1] == "models") {
      if (auto refused = check_write_auth(service, request)) return refused;
    }
  }
  return std::nullopt;
}

bool needs_computation_thread(const Request& request) {
  if (request.method() == http::verb::put || request.method() == http::verb::patch) return true;
  const std::string_view target{request.target().data(), request.target().size()};
  const std::string_view path = target.substr(0, target.find('?'));
  auto ends_with = [&](std::string_view suffix) {
    return path.size() >= suffix.size() && path.substr(path.size() - suffix.size()) == suffix;
  };
  return ends_with("/bands") || ends_with("/coefficient") || ends_with("/filtered") || path == "/v1/transfer";
}

Response handle_request(Service& service, const Request& request, const RequestContext& /*context*/) {
  std::string problem;
  auto target = parse_target({request.target().data(), request.target().size()}, problem);
  Response response = target ? [&] {
    try {
      return route(service, request, *target);
    } catch (const std::exception& e) {
      // Out of memory or a library bug: the client gets a 500 and the server keeps serving.
      return error_response(service, request, http::status::internal_server_error, error_code::kInternal, e.what());
    }
  }()
                             : error_response(service, request, http::status::bad_request, error_code::kBadRequest, problem);
  if (!service.ready()) response.keep_alive(false);
  if (request.method() == http::verb::head) {
    // HEAD: the GET headers, Content-Length included, without the body.
    response.prepare_payload();
    const auto length = response.body().size();
    response.body().clear();
    response.content_length(length);
  }
  return response;
}

std::optional<Response> check_upgrade(Service& service, const Request& request) {
  const std::string_view target{request.target().data(), request.target().size()};
  if (target.substr(0, target.find('?')) != kStreamPath) {
    return error_response(service, request, http::status::not_found, error_code::kNotFound,
                          "WebSocket upgrades are accepted on /v1/stream only");
  }
  if (!service.ready()) {
    return error_response(service, request, http::status::service_unavailable, error_code::kUnavailable,
                          "server is shutting down");
  }
  if (!service.websocket_origin_allowed(field(request, http::field::origin))) {
    return error_response(service, request, http::status::forbidden, error_code::kForbidden, "origin not allowed");
  }
  // Sec-WebSocket-Protocol is a comma-separated list of offers.
  std::string_view offers = field(request, http::field::sec_websocket_protocol);
  bool offered = false;
  while (!offers.empty()) {
    const std::size_t comma = offers.find(',');
    std::string_view item = offers.substr(0, comma);
    offers = comma == std::string_view::npos ? std::string_view{} : offers.substr(comma + 1);
    while (!item.empty() && item.front() == ' ') item.remove_prefix(1);
    while (!item.empty() && item.back() == ' ') item.remove_suffix(1);
    offered |= item == kSubprotocol;
  }
  if (!offered) {
    return error_response(service, request, http::status::bad_request, error_code::kBadRequest,
                          "the WebSocket subprotocol chihat.v1 is required");
  }
  return std::nullopt;
}

std::string percent_decode(std::string_view text, bool& ok) {
  ok = true;
  std::string out;
  out.reserve(text.size());
  auto hex = [](char c) -> int {
    if (c >= '0' && c <= '9') return c - '0';
    if (c >= 'a' && c <= 'f') return c - 'a' + 10;
    if (c >= 'A' && c <= 'F') return c - 'A' + 10;
    return -1;
  };
  for (std::size_t i = 0; i < text.size(); ++i) {
    if (text[i] != '%') {
      out.push_back(text[i]);
      continue;
    }
    if (i + 2 >= text.size()) {
      ok = false;
      return out;
    }
    const int hi = hex(text[i + 1]), lo = hex(text[i + 2]);
    if (hi < 0 || lo < 0) {
      ok = false;
      return out;
    }
    out.push_back(static_cast<char>(hi * 16 + lo));
    i += 2;
  }
  return out;
}

bool etag_matches(std::string_view if_none_match, std::string_view etag) {
  // If-None-Match uses the weak comparison (RFC 9110 13.1.2): W/"x" matches "x".
  while (!if_none_match.empty()) {
    const std::size_t comma = if_none_match.find(',');
    std::string_view item = if_none_match.substr(0, comma);
    if_none_match = comma == std::string_view::npos ? std::string_view{} : if_none_match.substr(comma + 1);
    while (!item.empty() && item.front() == ' ') item.remove_prefix(1);
    while (!item.empty() && item.back() == ' ') item.remove_suffix(1);
    if (item == "*") return true;
    if (item.substr(0, 2) == "W/") item.remove_prefix(2);
    if (item == etag) return true;
  }
  return false;
}

}  // namespace chihat::server
