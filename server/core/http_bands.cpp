// GET /v1/models/{id}/bands (a run of bands in JSON, protobuf or npy, with a strong ETag) and
// GET /v1/models/{id}/coefficient (one c_k, from a cached band or computed alone).

#include <algorithm>
#include <complex>
#include <numeric>
#include <span>
#include <vector>

#include "chihat/bands/bands.hpp"
#include "chihat/base/sha1.hpp"
#include "chihat/base/text_parse.hpp"
#include "chihat/exact/exact_transform.hpp"
#include "core/band_formats.hpp"
#include "core/http_endpoints.hpp"
#include "core/http_response.hpp"
#include "core/model_wire.hpp"

namespace chihat::server::api {

namespace {

// Version of the HTTP band renderings, part of every ETag: bump when a rendering changes.
constexpr int kHttpBandFormatVersion = 1;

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

// from= and to= (to defaults to from, from to 0) within this server's limits on band, count and
// values, or the 400 that says which limit.
std::optional<Response> refuse_band_range(const Service& service, const Request& request, const Target& target,
                                          int& from, int& to) {
  const ServerLimits& limits = service.limits();
  from = 0;
  const std::string* from_text = query_value(target, "from");
  const std::string* to_text = query_value(target, "to");
  if (from_text && !text::parse_integer(*from_text, from)) {
    return error_response(service, request, http::status::bad_request, error_code::kInvalidArgument,
                          "from must be an integer");
  }
  to = from;
  if (to_text && !text::parse_integer(*to_text, to)) {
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
  return std::nullopt;
}

}  // namespace

Result<double> tolerance_parameter(const Service& service, const Target& target) {
  const std::string* text = query_value(target, "tolerance");
  if (!text) return 0.0;
  double requested = 0;
  if (!text::parse_finite_double(*text, requested)) {
    return make_error(ErrorCode::kInvalidArgument, "tolerance must be a number, e.g. 1e-8 (got " + text::quoted_excerpt(*text) + ")");
  }
  return service.fill_tolerance(requested);
}

std::optional<Response> get_bands(Service& service, const Request& request, const Target& target,
                                  const ModelPtr& model, const RequestContext& context, Pass pass) {
  const ServerLimits& limits = service.limits();
  if (auto refused = refuse_unknown_parameters(service, request, target,
                                               {"from", "to", "selection", "encoding", "format", "content_hash",
                                                "tolerance"})) {
    return std::move(*refused);
  }
  int from = 0, to = 0;
  if (auto refused = refuse_band_range(service, request, target, from, to)) return std::move(*refused);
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
  auto tolerance = tolerance_parameter(service, target);
  if (!tolerance) return from_error(service, request, tolerance.error());
  ModelSource keyed = model->source;
  keyed.fill_tolerance = *tolerance;
  std::string problem;
  auto format = negotiate(target, header_field(request, http::field::accept),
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
  const std::string etag = strong_etag("chihat-http-bands v" + std::to_string(kHttpBandFormatVersion) +
                                       " codec=" + std::to_string(kBandCodecVersion) + " " +
                                       model_key(keyed).text() + " select=" + canonical_text(*selection) +
                                       " from=" + std::to_string(from) + " to=" + std::to_string(to) +
                                       " encoding=" + to_string(encoding) + " format=" + to_string(*format));
  const char* cache_control = pinned ? kImmutableCacheControl : kRevalidateCacheControl;
  if (etag_matches(header_field(request, http::field::if_none_match), etag)) {
    return not_modified(service, request,
                        {{http::field::etag, etag},
                         {http::field::cache_control, cache_control},
                         {http::field::vary, "Accept"}});
  }
  auto resolved = resolve_selection(*model, *selection, limits.max_selection_items);
  if (!resolved) return from_error(service, request, resolved.error());
  resolved->source.fill_tolerance = *tolerance;
  BandSet set;
  set.model_id = model->id;
  set.selection_hash = resolved->wire_selection_hash;
  set.encoding = encoding;
  set.from = from;
  set.to = to;
  if (pass == Pass::kStoreOnly) {
    // All stored, or the computation threads' turn (nothing is planned here).
    for (int b = from; b <= to; ++b) {
      BandPtr stored = service.stored_band(*model, resolved->source, b);
      if (!stored) return std::nullopt;
      set.bands.push_back(std::move(stored));
    }
  } else {
    auto plan = service.plan(*model, resolved->source, from, to);
    if (!plan) return from_error(service, request, plan.error());
    for (int b = from; b <= to; ++b) {
      if (!service.ready()) {
        return error_response(service, request, http::status::service_unavailable, error_code::kUnavailable,
                              "server is shutting down");
      }
      // Nobody will read the answer: the bands computed so far stay cached, the rest is not computed.
      if (context.gone()) {
        return error_response(service, request, http::status::service_unavailable, error_code::kUnavailable,
                              "client closed the connection");
      }
      auto band = service.band(*model, resolved->source, b, plan->step_for(b));
      if (!band) return from_error(service, request, band.error());
      set.bands.push_back(std::move(*band));
    }
  }
  auto body = render_bands(set, *format);
  if (!body) return from_error(service, request, body.error());
  service.metrics().http_bands_served.fetch_add(static_cast<std::uint64_t>(to - from + 1));
  Response r = make_response(service, request, http::status::ok, std::move(*body), content_type(*format));
  r.set(http::field::etag, etag);
  r.set(http::field::cache_control, cache_control);
  r.set(http::field::vary, "Accept");
  return r;
}

std::optional<Response> get_coefficient(Service& service, const Request& request, const Target& target,
                                        const ModelPtr& model, Pass pass) {
  if (auto refused = refuse_unknown_parameters(service, request, target, {"k", "selection"})) {
    return std::move(*refused);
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
  if (!cached && pass == Pass::kStoreOnly) return std::nullopt;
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

}  // namespace chihat::server::api
