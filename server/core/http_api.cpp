// The HTTP API's entry points (http_api.hpp): admission on the header, the router from a
// parsed target to the endpoint functions (http_endpoints.hpp), HEAD and the upgrade check.

#include "core/http_api.hpp"

#include <algorithm>
#include <exception>

#include "chihat/base/text_parse.hpp"
#include "chihat/wire/model_id.hpp"
#include "core/http_endpoints.hpp"
#include "core/http_query.hpp"
#include "core/http_response.hpp"

namespace chihat::server {

namespace api {
namespace {

bool is_write(http::verb method) {
  return method == http::verb::put || method == http::verb::patch || method == http::verb::delete_;
}

// Dispatch by path and method: the endpoint table of docs/server.md, in one place so that each
// path's allowed methods read together.
std::optional<Response> route(Service& service, const Request& request, const Target& target,
                              const RequestContext& context, Pass pass) {
  const auto& s = target.segments;
  const http::verb method = request.method();
  const bool get = method == http::verb::get || method == http::verb::head;
  if (method == http::verb::options) return preflight(service, request);
  if (s.size() == 1 && (s[0] == "healthz" || s[0] == "readyz" || s[0] == "metrics")) {
    if (!get) return method_not_allowed(service, request, "GET, HEAD");
    if (s[0] == "healthz") return json_response(service, request, http::status::ok, json{{"status", "ok"}});
    if (s[0] == "readyz") {
      json body{{"status", service.ready() ? "ready" : "draining"}};
      // A replica whose shared store is down still streams (local tiers, computation): it stays
      // ready, and says so, while writes answer 503 (docs/scaling.md).
      if (service.options().shared_store_status) {
        body["shared_store"] = service.options().shared_store_status().up ? "up" : "unreachable";
      }
      return json_response(service, request, service.ready() ? http::status::ok : http::status::service_unavailable,
                           body);
    }
    Response r = make_response(service, request, http::status::ok, service.metrics_text(),
                               "text/plain; version=0.0.4; charset=utf-8");
    r.set(http::field::cache_control, "no-store");
    return r;
  }
  if (auto page = get_static(service, request, target)) return std::move(*page);  // the web viewer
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
  if (!wire::is_valid_model_id(id)) {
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
    if (method == http::verb::delete_) return delete_model(service, request, id);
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
  if (s[3] == "bands") return get_bands(service, request, target, model, context, pass);
  if (s[3] == "coefficient") return get_coefficient(service, request, target, model, pass);
  if (s[3] == "filtered") {
    if (pass == Pass::kStoreOnly) return std::nullopt;  // a reconstruction computes
    return get_filtered(service, request, target, model);
  }
  return error_response(service, request, http::status::not_found, error_code::kNotFound, "no such endpoint");
}

}  // namespace
}  // namespace api

std::size_t body_limit(const Service& service, const Request& request) {
  return request.method() == http::verb::put || request.method() == http::verb::patch
             ? service.limits().max_upload_bytes
             : service.limits().max_request_body_bytes;
}

namespace {

// RFC 9112 §6: the framing of a request's body, checked before anything reads it. A request whose
// length cannot be determined reliably must get 400 and a closed connection (the caller closes
// every refusal): what follows it could be taken as a second request (request smuggling behind a
// proxy that frames it differently). Transfer-Encoding is a list over every field line.
std::optional<Response> check_framing(Service& service, const Request& request) {
  std::vector<std::string> codings;
  for (const auto& field : request) {
    if (field.name() != http::field::transfer_encoding) continue;
    const std::string_view value = field.value();
    std::size_t start = 0;
    while (start <= value.size()) {
      std::size_t end = value.find(',', start);
      if (end == std::string_view::npos) end = value.size();
      std::string_view item = value.substr(start, end - start);
      while (!item.empty() && (item.front() == ' ' || item.front() == '\t')) item.remove_prefix(1);
      while (!item.empty() && (item.back() == ' ' || item.back() == '\t')) item.remove_suffix(1);
      std::string lower(item);
      for (char& c : lower) c = static_cast<char>(std::tolower(static_cast<unsigned char>(c)));
      codings.push_back(std::move(lower));
      start = end + 1;
    }
  }
  if (codings.empty()) return std::nullopt;
  auto bad = [&](http::status status, std::string message) {
    return error_response(service, request, status,
                          status == http::status::not_implemented ? error_code::kNotImplemented : error_code::kBadRequest,
                          std::move(message));
  };
  if (request.version() < 11) return bad(http::status::bad_request, "Transfer-Encoding in an HTTP/1.0 request");
  if (request.find(http::field::content_length) != request.end()) {
    return bad(http::status::bad_request, "both Transfer-Encoding and Content-Length: the body's length is ambiguous");
  }
  if (codings.back() != "chunked") {
    return bad(http::status::bad_request, "Transfer-Encoding must end with chunked (RFC 9112 §6.3), got '" +
                                              codings.back().substr(0, 64) + "'");
  }
  for (std::size_t i = 0; i + 1 < codings.size(); ++i) {
    if (codings[i] == "chunked") return bad(http::status::bad_request, "chunked applied more than once");
    return bad(http::status::not_implemented,
               "transfer coding '" + codings[i].substr(0, 64) + "' not supported (only chunked)");
  }
  return std::nullopt;
}

}  // namespace

std::optional<Response> check_admission(Service& service, const Request& request,
                                        const RequestContext& context) {
  if (auto refused = check_framing(service, request)) return refused;
  if (!service.rate_limiter().allow(context.client_address)) {
    service.metrics().rate_limited.fetch_add(1);
    Response r = error_response(service, request, http::status::too_many_requests, error_code::kRateLimited,
                                "too many requests from this address; slow down");
    r.set(http::field::retry_after, "1");
    return r;
  }
  const std::string_view length = api::header_field(request, http::field::content_length);
  std::uint64_t announced = 0;
  if (!length.empty()) {
    if (text::parse_integer(length, announced) && announced > body_limit(service, request)) {
      return error_response(service, request, http::status::payload_too_large, error_code::kPayloadTooLarge,
                            "body of " + std::to_string(announced) + " bytes exceeds the limit of " +
                                std::to_string(body_limit(service, request)));
    }
  }
  if (api::is_write(request.method())) {
    std::string problem;
    auto target = parse_target({request.target().data(), request.target().size()}, problem);
    // Only writes to a model id need a token; other targets are answered by the router.
    if (target && target->segments.size() == 3 && target->segments[0] == "v1" && target->segments[1] == "models") {
      if (auto refused = api::check_write_auth(service, request)) return refused;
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

namespace {

std::optional<Response> serve(Service& service, const Request& request, const RequestContext& context, api::Pass pass) {
  std::string problem;
  auto target = parse_target({request.target().data(), request.target().size()}, problem);
  std::optional<Response> response = target ? [&]() -> std::optional<Response> {
    try {
      return api::route(service, request, *target, context, pass);
    } catch (const std::exception& e) {
      // Out of memory or a library bug: the client gets a 500 and the server keeps serving.
      return error_response(service, request, http::status::internal_server_error, error_code::kInternal, e.what());
    }
  }()
                                            : error_response(service, request, http::status::bad_request,
                                                             error_code::kBadRequest, problem);
  if (!response) return response;
  if (!service.ready()) response->keep_alive(false);
  if (request.method() == http::verb::head) {
    // HEAD: the GET headers, Content-Length included, without the body.
    response->prepare_payload();
    const auto length = response->body().size();
    response->body().clear();
    response->content_length(length);
  }
  return response;
}

}  // namespace

Response handle_request(Service& service, const Request& request, const RequestContext& context) {
  return *serve(service, request, context, api::Pass::kCompute);
}

std::optional<Response> answer_from_store(Service& service, const Request& request, const RequestContext& context) {
  // Uploads, edits and transfers always compute (and writes are not to be answered twice).
  const http::verb method = request.method();
  if (method != http::verb::get && method != http::verb::head) return std::nullopt;
  auto response = serve(service, request, context, api::Pass::kStoreOnly);
  if (response) service.metrics().http_store_answers.fetch_add(1);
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
  // The web viewer's page (http_static.cpp) is same-origin, allowed whatever --cors-origin says.
  const std::string_view origin = api::header_field(request, http::field::origin);
  if (!api::is_same_origin(origin, api::header_field(request, http::field::host)) &&
      !service.websocket_origin_allowed(origin)) {
    return error_response(service, request, http::status::forbidden, error_code::kForbidden, "origin not allowed");
  }
  // Sec-WebSocket-Protocol is a comma-separated list of offers.
  const std::string_view offers = api::header_field(request, http::field::sec_websocket_protocol);
  const auto items = header_list_items(offers);
  if (std::find(items.begin(), items.end(), kSubprotocol) == items.end()) {
    return error_response(service, request, http::status::bad_request, error_code::kBadRequest,
                          "the WebSocket subprotocol chihat.v1 is required");
  }
  return std::nullopt;
}

}  // namespace chihat::server
