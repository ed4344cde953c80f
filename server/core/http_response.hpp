#pragma once
// Internal to the HTTP API (http_*.cpp): how every response is built — common headers (Server,
// CORS), JSON bodies that survive non-UTF-8 client text, a chihat::Error as a status and code,
// and the answers shared by several routes. Routes are in http_endpoints.hpp.
// Thread safety: pure functions of their arguments; Service is thread-safe.

#include <initializer_list>
#include <optional>
#include <string>
#include <string_view>
#include <utility>

#include <nlohmann/json.hpp>

#include "core/catalog.hpp"
#include "core/http_api.hpp"
#include "core/http_query.hpp"

namespace chihat::server::api {

using json = nlohmann::json;

// Bands and coefficients of a given content never change: a year is the conventional
// "forever" of Cache-Control (RFC 9111 advises against more).
inline constexpr const char* kImmutableCacheControl = "public, max-age=31536000, immutable";
// Without the content hash in the URL the id may later name other content: caches may keep the
// response but must revalidate it (a cheap 304 by ETag).
inline constexpr const char* kRevalidateCacheControl = "public, no-cache";

// The value of header `name`, empty when absent; a view into `request`.
std::string_view header_field(const Request& request, http::field name);

void set_common_headers(const Service& service, const Request& request, Response& response);

// A response with `body` of content type `type` (none when empty), keep-alive as the request.
Response make_response(const Service& service, const Request& request, http::status status, std::string body,
                       std::string_view type);
// A body-less response (204) with the common headers.
Response empty_response(const Service& service, const Request& request, http::status status);
// 304 Not Modified: the common headers, then `headers` in order (ETag, caching), then keep-alive
// as the request — the header order of the 200 it stands for.
Response not_modified(const Service& service, const Request& request,
                      std::initializer_list<std::pair<http::field, std::string_view>> headers);

// Strings in bodies can come from clients (query parameters echoed in errors, upload names) and
// need not be UTF-8: invalid bytes become U+FFFD instead of an exception.
std::string dump_json(const json& body);
Response json_response(const Service& service, const Request& request, http::status status, const json& body);

// A chihat::Error as an HTTP status and code (docs/server.md).
Response from_error(const Service& service, const Request& request, const Error& error);

// 400 invalid_argument naming the first query parameter the route does not know, or nullopt.
std::optional<Response> refuse_unknown_parameters(const Service& service, const Request& request, const Target& target,
                                                  std::initializer_list<std::string_view> known);

Response method_not_allowed(const Service& service, const Request& request, const char* allow);
Response preflight(const Service& service, const Request& request);

// 403 when writing is disabled, 401 for a missing or wrong bearer token, nullopt when allowed.
std::optional<Response> check_write_auth(const Service& service, const Request& request);

// A strong ETag ("<sha1 hex>") naming `description`: everything the response bytes depend on.
std::string strong_etag(std::string_view description);

// The JSON form of a model (the fields of ModelInfo, docs/server.md).
json model_json(const Model& model, int max_band);

}  // namespace chihat::server::api
