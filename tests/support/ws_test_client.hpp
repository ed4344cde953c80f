#pragma once
// Blocking loopback clients for the tests that talk to a real listener (in-process or a
// chihat-server child): a Beast WebSocket client speaking chihat.v1 and one-shot HTTP requests.
// Every operation has a deadline (kNetTimeout unless given), after which the socket is closed,
// so a dead or stuck server fails the test instead of hanging it. Each client owns its
// io_context and socket. Not thread-safe: one client per thread.

#include <gtest/gtest.h>

#include <chrono>
#include <cstdint>
#include <optional>
#include <string>
#include <utility>
#include <vector>

#include <boost/asio/connect.hpp>
#include <boost/asio/io_context.hpp>
#include <boost/asio/ip/tcp.hpp>
#include <boost/asio/write.hpp>
#include <boost/beast/core.hpp>
#include <boost/beast/http.hpp>
#include <boost/beast/websocket.hpp>
#include <nlohmann/json.hpp>

#include "chihat/v1/chihat.pb.h"
#include "support/client_messages.hpp"

namespace chihat::test {

namespace beast = boost::beast;
namespace http = beast::http;
namespace websocket = beast::websocket;
namespace net = boost::asio;
using tcp = net::ip::tcp;
using namespace std::chrono_literals;

inline constexpr std::chrono::milliseconds kNetTimeout = 10s;

// Runs the asynchronous operation `start` launches until it completes or `timeout` passes; on
// timeout the socket is closed and net::error::timed_out returned.
template <class Socket, class Start>
beast::error_code run_for(net::io_context& ioc, Socket& socket, Start&& start,
                          std::chrono::milliseconds timeout = kNetTimeout) {
  using Clock = std::chrono::steady_clock;
  std::optional<beast::error_code> result;
  start([&result](beast::error_code ec, auto&&...) { result = ec; });
  ioc.restart();
  const auto deadline = Clock::now() + timeout;
  while (!result && Clock::now() < deadline) {
    if (ioc.run_one_until(deadline) == 0 && ioc.stopped()) break;
  }
  if (result) return *result;
  beast::error_code ignored;
  beast::get_lowest_layer(socket).close(ignored);
  ioc.restart();
  ioc.run_for(1s);
  return net::error::timed_out;
}

// A WebSocket connection to ws://127.0.0.1:port/v1/stream. An empty subprotocol offers none;
// receive_buffer > 0 shrinks the socket's receive buffer (a client that reads slowly).
class WsClient {
 public:
  explicit WsClient(std::uint16_t port, std::string subprotocol = "chihat.v1", int receive_buffer = 0) : ws_(ioc_) {
    auto& socket = ws_.next_layer();
    socket.open(tcp::v4());
    if (receive_buffer > 0) socket.set_option(net::socket_base::receive_buffer_size(receive_buffer));
    socket.connect({net::ip::make_address("127.0.0.1"), port}, handshake_error);
    if (handshake_error) return;
    ws_.set_option(websocket::stream_base::decorator([subprotocol](websocket::request_type& r) {
      if (!subprotocol.empty()) r.set(http::field::sec_websocket_protocol, subprotocol);
    }));
    ws_.auto_fragment(false);
    ws_.read_message_max(64 << 20);
    handshake_error = run_for(ioc_, ws_, [&](auto handler) {
      ws_.async_handshake(response, "127.0.0.1:" + std::to_string(port), "/v1/stream", std::move(handler));
    });
  }

  bool open() const { return !handshake_error; }

  beast::error_code send_raw(const std::string& bytes, bool binary = true) {
    ws_.binary(binary);
    last_error = run_for(ioc_, ws_, [&](auto handler) { ws_.async_write(net::buffer(bytes), std::move(handler)); });
    return last_error;
  }
  beast::error_code send(const v1::ClientMessage& message) { return send_raw(message.SerializeAsString()); }
  // Bytes straight onto the TCP stream after the handshake: hand-made frame headers.
  beast::error_code send_wire(const std::string& bytes) {
    last_error = run_for(ioc_, ws_.next_layer(), [&](auto handler) {
      net::async_write(ws_.next_layer(), net::buffer(bytes), std::move(handler));
    });
    return last_error;
  }

  // The next ServerMessage; nullopt when the read fails (closed, timed out: see last_error) or the
  // frame is not a ServerMessage (a test failure).
  std::optional<v1::ServerMessage> receive(std::chrono::milliseconds timeout = kNetTimeout) {
    buffer_.clear();
    last_error = run_for(ioc_, ws_, [&](auto handler) { ws_.async_read(buffer_, std::move(handler)); }, timeout);
    if (last_error) return std::nullopt;
    v1::ServerMessage message;
    const auto data = buffer_.data();
    if (!message.ParseFromArray(data.data(), static_cast<int>(data.size()))) {
      ADD_FAILURE() << "a " << data.size() << "-byte frame from the server is not a ServerMessage";
      return std::nullopt;
    }
    return message;
  }

  // The next Error (skipping other messages), or nullopt when the connection ends first.
  std::optional<v1::Error> next_error() {
    for (int i = 0; i < 200; ++i) {
      auto m = receive();
      if (!m) return std::nullopt;
      if (m->has_error()) return m->error();
    }
    return std::nullopt;
  }

  // Reads until the connection ends: the close code the server sent, or 0 when it was reset /
  // ended without a close frame.
  int read_until_closed(std::chrono::milliseconds timeout = kNetTimeout) {
    using Clock = std::chrono::steady_clock;
    const auto deadline = Clock::now() + timeout;
    while (Clock::now() < deadline) {
      if (!receive(std::chrono::duration_cast<std::chrono::milliseconds>(deadline - Clock::now()))) break;
    }
    return last_error == websocket::error::closed ? static_cast<int>(ws_.reason().code) : 0;
  }

  websocket::response_type response;
  beast::error_code handshake_error;
  beast::error_code last_error;

 private:
  net::io_context ioc_;
  websocket::stream<tcp::socket> ws_;
  beast::flat_buffer buffer_;
};

struct HttpResult {
  http::response<http::string_body> response;
  beast::error_code ec;
  unsigned status() const { return response.result_int(); }
  // The JSON error body's code and message ("<none>" when absent).
  std::string code() const { return json_field("code"); }
  std::string message() const { return json_field("message"); }
  std::string json_field(const char* name) const {
    const auto body = nlohmann::json::parse(response.body(), nullptr, false);
    return body.is_object() && body.contains(name) && body[name].is_string() ? body[name].get<std::string>() : "<none>";
  }
};

// One request on a fresh connection to 127.0.0.1:port.
inline HttpResult http_request(std::uint16_t port, http::verb method, const std::string& target, std::string body = {},
                               std::vector<std::pair<http::field, std::string>> headers = {}) {
  net::io_context ioc;
  tcp::socket stream(ioc);
  HttpResult out;
  stream.connect({net::ip::make_address("127.0.0.1"), port}, out.ec);
  if (out.ec) return out;
  http::request<http::string_body> request{method, target, 11};
  request.set(http::field::host, "127.0.0.1");
  for (auto& [f, v] : headers) request.set(f, v);
  request.body() = std::move(body);
  request.prepare_payload();
  out.ec = run_for(ioc, stream, [&](auto handler) { http::async_write(stream, request, std::move(handler)); });
  if (out.ec) return out;
  beast::flat_buffer buffer;
  out.ec = run_for(ioc, stream, [&](auto handler) { http::async_read(stream, buffer, out.response, std::move(handler)); });
  return out;
}

}  // namespace chihat::test
