// fetch_model_info (stream_client.hpp): one HTTP/1.1 GET of /v1/models/{id} as protobuf, with
// every step under one deadline — Beast's synchronous calls have no timeouts, so the
// asynchronous ones run on a private io_context.

#include <boost/asio/ip/tcp.hpp>
#include <boost/beast/core.hpp>
#include <boost/beast/http.hpp>
#include <nlohmann/json.hpp>

#include "chihat/client/stream_client.hpp"
#include "chihat/wire/wire.hpp"

namespace chihat::client {

namespace beast = boost::beast;
namespace http = beast::http;
namespace net = boost::asio;
using tcp = net::ip::tcp;

Result<ModelSummary> fetch_model_info(const ServerUrl& url, std::string_view model_id, std::chrono::milliseconds timeout) {
  if (!wire::is_valid_model_id(model_id)) {
    return make_error(ErrorCode::kInvalidArgument,
                      "model id '" + wire::printable_excerpt(model_id) + "' is not [A-Za-z0-9_-]{1,64}");
  }
  net::io_context ioc;
  tcp::resolver resolver(ioc);
  beast::tcp_stream stream(ioc);
  http::request<http::empty_body> req(http::verb::get, "/v1/models/" + std::string(model_id), 11);
  const bool v6 = url.host.find(':') != std::string::npos;
  req.set(http::field::host, (v6 ? "[" + url.host + "]" : url.host) + ":" + std::to_string(url.port));
  req.set(http::field::accept, "application/protobuf");
  req.set(http::field::user_agent, "chihat-client");
  beast::flat_buffer buffer;
  http::response_parser<http::string_body> parser;
  parser.body_limit(std::size_t{1} << 20);  // a ModelInfo is a few hundred bytes
  std::string failure;
  bool timed_out = false;
  net::steady_timer deadline(ioc, timeout);
  deadline.async_wait([&](beast::error_code ec) {
    if (ec) return;
    timed_out = true;
    resolver.cancel();
    stream.cancel();
  });
  const auto step_failed = [&](const char* step, beast::error_code ec) {
    failure = std::string(step) + " " + url.text() + ": " + (timed_out ? "timed out" : ec.message());
    deadline.cancel();
  };
  resolver.async_resolve(url.host, std::to_string(url.port), [&](beast::error_code ec, tcp::resolver::results_type r) {
    if (ec) return step_failed("resolve", ec);
    stream.async_connect(r, [&](beast::error_code ec2, const tcp::endpoint&) {
      if (ec2) return step_failed("connect", ec2);
      http::async_write(stream, req, [&](beast::error_code ec3, std::size_t) {
        if (ec3) return step_failed("write to", ec3);
        http::async_read(stream, buffer, parser, [&](beast::error_code ec4, std::size_t) {
          if (ec4) return step_failed("read from", ec4);
          deadline.cancel();
        });
      });
    });
  });
  ioc.run();
  if (!failure.empty()) return make_error(ErrorCode::kIo, failure);
  const auto& res = parser.get();
  if (res.result() != http::status::ok) {
    std::string message = wire::printable_excerpt(res.body());
    auto json = nlohmann::json::parse(res.body(), nullptr, false);
    if (json.is_object() && json.contains("message") && json["message"].is_string()) {
      message = wire::printable_excerpt(json["message"].get<std::string>());
    }
    const ErrorCode code = res.result() == http::status::not_found ? ErrorCode::kNotFound : ErrorCode::kIo;
    return make_error(code, "GET " + url.text() + "/v1/models/" + std::string(model_id) + ": HTTP " +
                                std::to_string(res.result_int()) + ": " + message);
  }
  v1::ModelInfo info;
  if (!info.ParseFromString(res.body())) {
    return make_error(ErrorCode::kParse, "GET " + url.text() + "/v1/models/" + std::string(model_id) +
                                             ": body does not parse as chihat.v1.ModelInfo");
  }
  return wire::summary_from_proto(info);
}

}  // namespace chihat::client
