// GET /v1/models and GET /v1/models/{id}: JSON or protobuf (ModelList / ModelInfo).

#include "chihat/v1/chihat.pb.h"
#include "core/http_endpoints.hpp"
#include "core/http_response.hpp"
#include "core/model_wire.hpp"

namespace chihat::server::api {

namespace {

// The shared shape of both metadata routes: only format= is known, JSON or protobuf by
// negotiation, and never cached unrevalidated (bands_available changes as bands are computed).
template <class ProtobufBody, class JsonBody>
Response metadata_response(Service& service, const Request& request, const Target& target,
                           ProtobufBody&& protobuf_body, JsonBody&& json_body) {
  if (auto refused = refuse_unknown_parameters(service, request, target, {"format"})) return std::move(*refused);
  std::string problem;
  auto format =
      negotiate(target, header_field(request, http::field::accept), {BandFormat::kJson, BandFormat::kProtobuf}, problem);
  if (!format) return error_response(service, request, http::status::not_acceptable, error_code::kNotAcceptable, problem);
  Response r = *format == BandFormat::kProtobuf
                   ? make_response(service, request, http::status::ok, protobuf_body(), "application/protobuf")
                   : json_response(service, request, http::status::ok, json_body());
  r.set(http::field::cache_control, "no-cache");
  r.set(http::field::vary, "Accept");
  return r;
}

}  // namespace

Response get_models(Service& service, const Request& request, const Target& target) {
  const int max_band = service.limits().max_band;
  return metadata_response(
      service, request, target,
      [&] {
        v1::ModelList list;
        for (const auto& m : service.catalog().list()) fill_model_info(*m, max_band, *list.add_models());
        return list.SerializeAsString();
      },
      [&] {
        json list = json::array();
        for (const auto& m : service.catalog().list()) list.push_back(model_json(*m, max_band));
        return json{{"models", std::move(list)}};
      });
}

Response get_model(Service& service, const Request& request, const Target& target, const ModelPtr& model) {
  const int max_band = service.limits().max_band;
  return metadata_response(
      service, request, target,
      [&] {
        v1::ModelInfo info;
        fill_model_info(*model, max_band, info);
        return info.SerializeAsString();
      },
      [&] { return model_json(*model, max_band); });
}

}  // namespace chihat::server::api
