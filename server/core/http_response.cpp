#include "core/http_response.hpp"

#include "chihat/base/sha1.hpp"
#include "chihat/wire/model_summary.hpp"
#include "core/model_wire.hpp"

namespace chihat::server {

namespace api {

std::string_view header_field(const Request& request, http::field name) {
  auto it = request.find(name);
  if (it == request.end()) return {};
  return {it->value().data(), it->value().size()};
}

void set_common_headers(const Service& service, const Request& request, Response& response) {
  response.set(http::field::server, service.options().server_name);
  const std::string origin = service.allowed_origin(header_field(request, http::field::origin));
  if (!origin.empty()) {
    response.set(http::field::access_control_allow_origin, origin);
    response.set(http::field::access_control_expose_headers, "ETag, Content-Length, Location");
    if (origin != "*") response.insert(http::field::vary, "Origin");
  }
}

Response make_response(const Service& service, const Request& request, http::status status, std::string body,
                       std::string_view type) {
  Response response{status, request.version()};
  set_common_headers(service, request, response);
  if (!type.empty()) response.set(http::field::content_type, type);
  response.body() = std::move(body);
  response.keep_alive(request.keep_alive());
  response.prepare_payload();
  return response;
}

Response empty_response(const Service& service, const Request& request, http::status status) {
  Response r{status, request.version()};
  set_common_headers(service, request, r);
  r.keep_alive(request.keep_alive());
  return r;
}

Response not_modified(const Service& service, const Request& request,
                      std::initializer_list<std::pair<http::field, std::string_view>> headers) {
  Response r{http::status::not_modified, request.version()};
  set_common_headers(service, request, r);
  for (const auto& [name, value] : headers) r.set(name, value);
  r.keep_alive(request.keep_alive());
  return r;
}

std::string dump_json(const json& body) { return body.dump(-1, ' ', false, json::error_handler_t::replace); }

Response json_response(const Service& service, const Request& request, http::status status, const json& body) {
  return make_response(service, request, status, dump_json(body), "application/json");
}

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

std::optional<Response> refuse_unknown_parameters(const Service& service, const Request& request, const Target& target,
                                                  std::initializer_list<std::string_view> known) {
  auto unknown = unknown_parameter(target, known);
  if (!unknown) return std::nullopt;
  return error_response(service, request, http::status::bad_request, error_code::kInvalidArgument,
                        "unknown query parameter '" + unknown->substr(0, 32) + "'");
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
  if (!service.allowed_origin(header_field(request, http::field::origin)).empty()) {
    r.set(http::field::access_control_allow_methods, "GET, HEAD, PUT, PATCH, DELETE, OPTIONS");
    r.set(http::field::access_control_allow_headers, "Authorization, Content-Type, Accept, If-None-Match");
    r.set(http::field::access_control_max_age, "600");
  }
  r.keep_alive(request.keep_alive());
  return r;
}

std::optional<Response> check_write_auth(const Service& service, const Request& request) {
  if (!service.writing_enabled()) {
    return error_response(service, request, http::status::forbidden, error_code::kForbidden,
                          "writing is disabled on this server (no --token configured)");
  }
  if (!service.authorized(header_field(request, http::field::authorization))) {
    Response r = error_response(service, request, http::status::unauthorized, error_code::kUnauthorized,
                                "missing or wrong bearer token");
    r.set(http::field::www_authenticate, "Bearer realm=\"chihat\"");
    return r;
  }
  return std::nullopt;
}

std::string strong_etag(std::string_view description) {
  // Appended rather than "\"" + ...: GCC 12 reports a false -Wrestrict on that concatenation.
  std::string etag = "\"";
  etag += sha1_hex(description);
  etag += '"';
  return etag;
}

json model_json(const Model& model, int max_band) {
  const wire::ModelSummary s = model_summary(model, max_band);
  const auto vec = [](Vec3 v) { return json::array({v.x, v.y, v.z}); };
  return json{{"id", s.id},
              {"name", s.name},
              {"content_hash", s.content_hash},
              {"triangles", s.triangles},
              {"vertices", s.vertices},
              {"volume", s.volume},
              {"bbox_min", vec(s.bbox_min)},
              {"bbox_max", vec(s.bbox_max)},
              {"frame_centre", vec(s.frame_centre)},
              {"frame_period", s.frame_period},
              {"bands_available", s.bands_available},
              {"max_band", s.max_band}};
}

}  // namespace api

Response error_response(const Service& service, const Request& request, http::status status,
                        std::string_view code, std::string_view message) {
  Response r = api::make_response(service, request, status,
                                  api::dump_json(api::json{{"code", code}, {"message", message}}), "application/json");
  r.set(http::field::cache_control, "no-store");
  return r;
}

}  // namespace chihat::server
