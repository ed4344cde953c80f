#pragma once
// Internal to the HTTP API: the routes behind route() in http_api.cpp, one function per
// endpoint (docs/server.md), each checking its own query parameters. The router has already
// checked the method, the model id's form and the write token where one is needed.
// Thread safety: as handle_request (any thread; Service is thread-safe).

#include <cstddef>
#include <optional>
#include <string_view>

#include "core/catalog.hpp"
#include "core/http_api.hpp"
#include "core/http_query.hpp"

namespace chihat::server::api {

// http_models.cpp: GET /v1/models, GET /v1/models/{id}. O(models), O(1).
Response get_models(Service& service, const Request& request, const Target& target);
Response get_model(Service& service, const Request& request, const Target& target, const ModelPtr& model);

// How an endpoint that may compute is run: kCompute on a computation thread, computing what is
// missing; kStoreOnly on the store lane (answer_from_store), answering from stored bands only and
// returning nullopt where it would compute.
enum class Pass { kCompute, kStoreOnly };

// tolerance= of an endpoint that may fill bands with the full-spectrum engine (absent: 0, the
// server's own) as a ModelSource::fill_tolerance, checked by Service::fill_tolerance. O(1).
Result<double> tolerance_parameter(const Service& service, const Target& target);

// http_bands.cpp: GET /v1/models/{id}/bands (O(values), computing missing bands; a request whose
// client is gone stops between bands) and /coefficient (O(T) on a cache miss). Under kCompute
// the answer is always there.
std::optional<Response> get_bands(Service& service, const Request& request, const Target& target,
                                  const ModelPtr& model, const RequestContext& context, Pass pass);
std::optional<Response> get_coefficient(Service& service, const Request& request, const Target& target,
                                        const ModelPtr& model, Pass pass);

// http_writes.cpp: PUT (upload, O(file)), PATCH (edit, O(changed triangles) per cached band)
// and DELETE of /v1/models/{id}.
Response put_model(Service& service, const Request& request, const Target& target, std::string_view id);
Response patch_model(Service& service, const Request& request, const Target& target, const ModelPtr& model);
Response delete_model(Service& service, const Request& request, std::string_view id);

// http_reconstruction.cpp: GET /v1/models/{id}/filtered and POST /v1/transfer (bands 0..B of
// the models involved, then a reconstruction).
Response get_filtered(Service& service, const Request& request, const Target& target, const ModelPtr& model);
Response post_transfer(Service& service, const Request& request);

// http_static.cpp: the web viewer's files from ServiceOptions::web_root — GET / and /view/{id}
// (the page), /web/{file} (its assets); nullopt for any other path. Reads one file, at most
// kMaxStaticFileBytes, per 200; a 304 reads none. Refuses names outside [A-Za-z0-9._-], leading
// dots, percent escapes and paths that leave the root through a link.
inline constexpr std::size_t kMaxStaticFileBytes = std::size_t{8} << 20;
inline constexpr std::size_t kMaxStaticNameBytes = 128;  // one path segment
inline constexpr std::size_t kMaxStaticDepth = 4;        // segments after /web/
std::optional<Response> get_static(Service& service, const Request& request, const Target& target);
// True when `origin` is this server as the request reached it ("http://" or "https://" + the
// Host header): the page get_static served, whose WebSocket is then allowed without being in
// --cors-origin. A browser sets Origin to the page's own origin, so a page elsewhere cannot pass.
bool is_same_origin(std::string_view origin, std::string_view host);

}  // namespace chihat::server::api
