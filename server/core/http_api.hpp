#pragma once
// The HTTP API as a pure function from a request to a response (the shape of Beast's
// handle_request): no sockets, no threads of its own, so it is tested without a network.
// Endpoints, formats, statuses and error codes are documented in docs/server.md.
//
// The network layer calls, per request:
//   1. check_admission(header) as soon as the header is read: rate limit, body size announced by
//      Content-Length, draining, the bearer token of writing methods — so an over-limit or
//      unauthenticated upload is refused before its body is read;
//   2. handle_request(request) once the body is in, on a computation thread when
//      needs_computation_thread(request) (bands, coefficients, uploads and edits may take long),
//      inline otherwise.
// Every response carries Server, CORS headers when the Origin is allowed, and a JSON
// {"code", "message"} body for errors.
// Thread safety: the functions may run concurrently; Service is thread-safe.

#include <atomic>
#include <memory>
#include <optional>
#include <string>
#include <string_view>
#include <utility>

#include <boost/beast/http/message.hpp>
#include <boost/beast/http/status.hpp>
#include <boost/beast/http/string_body.hpp>

#include "core/service.hpp"

namespace chihat::server {

namespace http = boost::beast::http;
using Request = http::request<http::string_body>;
using Response = http::response<http::string_body>;

struct RequestContext {
  RequestContext(std::string address = {}, std::shared_ptr<const std::atomic<bool>> gone = nullptr)
      : client_address(std::move(address)), client_gone(std::move(gone)) {}
  std::string client_address;  // the peer IP, the rate limiter's and the shares' key
  // Set by the network layer once the client has closed its connection: a request still running
  // stops between bands (its answer would never be read). Null: the client is never gone.
  std::shared_ptr<const std::atomic<bool>> client_gone;
  bool gone() const { return client_gone && client_gone->load(); }
};

// The path the WebSocket upgrade is accepted on.
inline constexpr std::string_view kStreamPath = "/v1/stream";
inline constexpr std::string_view kSubprotocol = "chihat.v1";

// Stable error codes of the JSON error bodies.
namespace error_code {
inline constexpr const char* kBadRequest = "bad_request";
inline constexpr const char* kInvalidArgument = "invalid_argument";
inline constexpr const char* kLimit = "limit_exceeded";
inline constexpr const char* kParse = "parse_error";
inline constexpr const char* kInvalidMesh = "invalid_mesh";
inline constexpr const char* kNotFound = "not_found";
inline constexpr const char* kMethodNotAllowed = "method_not_allowed";
inline constexpr const char* kUnauthorized = "unauthorized";
inline constexpr const char* kForbidden = "forbidden";
inline constexpr const char* kNotAcceptable = "not_acceptable";
inline constexpr const char* kPayloadTooLarge = "payload_too_large";
inline constexpr const char* kRateLimited = "rate_limited";
inline constexpr const char* kUnavailable = "unavailable";
inline constexpr const char* kConflict = "conflict";
// A write that could not be made durable (the data directory failed, Redis is unreachable).
inline constexpr const char* kStoreUnavailable = "store_unavailable";
inline constexpr const char* kUpgradeRequired = "upgrade_required";
inline constexpr const char* kNotImplemented = "not_implemented";
inline constexpr const char* kInternal = "internal";
}  // namespace error_code

// A JSON error response, with the common headers for `request`.
Response error_response(const Service& service, const Request& request, http::status status,
                        std::string_view code, std::string_view message);

// Functions below that run before the body is read (check_admission, body_limit,
// needs_computation_thread, check_upgrade) look at the header only: the parser's message with its
// body still empty.

// Admission after the header: nullopt to go on, or the refusal to send (the body is then not
// read and the connection is closed).
std::optional<Response> check_admission(Service& service, const Request& request,
                                        const RequestContext& context);

// The largest body the request may carry (uploads: max_upload_bytes; others small).
std::size_t body_limit(const Service& service, const Request& request);

bool needs_computation_thread(const Request& request);

Response handle_request(Service& service, const Request& request, const RequestContext& context);

// The store lane's pass (compute_pool.hpp, submit_store) over a request that
// needs_computation_thread: its answer when it needs no computation — every band it asks for is
// stored (memory or cache directory), or it is refused (400, 404, 304, ...) — and nullopt when it
// would compute (a band missing, a reconstruction, an upload or edit). Never computes, so that a
// request for cached data is answered however busy the computation threads are. O(values).
std::optional<Response> answer_from_store(Service& service, const Request& request, const RequestContext& context);

// The body of a 101-less refusal of a WebSocket upgrade, or nullopt when the upgrade may go on
// (path, subprotocol, origin, draining and stream capacity are checked).
std::optional<Response> check_upgrade(Service& service, const Request& request);

}  // namespace chihat::server
