// libFuzzer harness for the HTTP API as the network layer drives it (server/net/http_session.cpp):
// the input is the raw bytes of one request; Beast's parser reads the header (8 KiB limit, as the
// session), check_admission runs on the header, the body is read within body_limit, then an
// upgrade goes to check_upgrade and anything else to handle_request — query strings, percent
// escapes, selections, wavenumbers, Accept / If-None-Match / Origin / Authorization headers and
// upload bodies all come from the fuzzer. Properties: every error response is the documented
// JSON {"code", "message"}; no request makes the handler catch an exception (a 500).
#include <cstddef>
#include <cstdint>
#include <string>

#include <boost/beast/http/parser.hpp>
#include <boost/beast/websocket/rfc6455.hpp>
#include <nlohmann/json.hpp>

#include "core/http_api.hpp"
#include "fuzz_support.hpp"

using namespace chihat;
using namespace chihat::server;
namespace beast = boost::beast;

namespace {

void check_response(const Response& response, const std::string& where, bool head = false) {
  const unsigned status = response.result_int();
  fuzz::require(status >= 200 && status < 600, where + ": status " + std::to_string(status));
  fuzz::require(status != 500, where + ": 500 (an exception escaped the route): " + response.body().substr(0, 300));
  fuzz::require(!response[http::field::server].empty(), where + ": no Server header");
  if (status >= 400 && !head) {  // HEAD answers carry the GET headers without the body
    const auto body = nlohmann::json::parse(response.body(), nullptr, /*allow_exceptions=*/false);
    fuzz::require(body.is_object() && body.contains("code") && body["code"].is_string() && body.contains("message") &&
                      body["message"].is_string(),
                  where + ": error body is not {code, message}: " + response.body().substr(0, 300));
  }
}

}  // namespace

extern "C" int LLVMFuzzerTestOneInput(const std::uint8_t* data, std::size_t size) {
  Service& service = fuzz::fuzz_service();
  const RequestContext context{"192.0.2.1"};
  http::request_parser<http::string_body> parser;
  parser.header_limit(8 * 1024);
  // Up to the end of the header first, as async_read_header: put() stops there when not eager.
  beast::error_code ec;
  parser.eager(false);
  std::size_t used = 0;
  while (!ec && !parser.is_header_done() && used < size) {
    const std::size_t n = parser.put(boost::asio::buffer(data + used, size - used), ec);
    if (n == 0) break;
    used += n;
  }
  if (ec || !parser.is_header_done()) return 0;
  if (auto refused = check_admission(service, parser.get(), context)) {
    check_response(*refused, "check_admission");
    return 0;
  }
  parser.body_limit(body_limit(service, parser.get()));
  parser.eager(true);
  while (!ec && !parser.is_done() && used < size) {
    const std::size_t n = parser.put(boost::asio::buffer(data + used, size - used), ec);
    if (n == 0) break;
    used += n;
  }
  if (ec == http::error::need_more) ec = {};
  if (ec || !parser.is_done()) return 0;  // the session answers 413 or drops the connection
  Request request = parser.release();
  if (beast::websocket::is_upgrade(request)) {
    if (auto refused = check_upgrade(service, request)) check_response(*refused, "check_upgrade");
    return 0;
  }
  (void)needs_computation_thread(request);
  check_response(handle_request(service, request, context), "handle_request", request.method() == http::verb::head);
  fuzz::reset_catalog(service);
  return 0;
}
