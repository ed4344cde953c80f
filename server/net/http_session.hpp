#pragma once
// HttpSession: one HTTP/1.1 connection, one request at a time (no pipelining: a client that
// pipelines is answered in order, just not concurrently). Per request:
//   read the header (header_timeout, keep_alive_timeout between requests) -> check_admission
//   (rate limit, Content-Length, token: refused before the body is read) -> 100 Continue when
//   asked -> read the body (body_limit, body_timeout) -> a WebSocket upgrade hands the socket to
//   a WebSocketSession; anything else goes to handle_request, on a computation thread when it
//   may be slow -> write the response -> one access-log line.
// Internal to server/net.

#include <chrono>
#include <memory>
#include <optional>
#include <string>

#include <boost/beast/core/flat_buffer.hpp>
#include <boost/beast/core/tcp_stream.hpp>
#include <boost/beast/http.hpp>

#include "core/http_api.hpp"
#include "net/net.hpp"

namespace chihat::server::detail {

class HttpSession : public Session, public std::enable_shared_from_this<HttpSession> {
 public:
  // `over_capacity`: the server is at max_connections; the first request is answered 503 and
  // the connection closed.
  HttpSession(tcp::socket&& socket, NetContext& context, bool over_capacity);
  ~HttpSession() override;

  void run();
  void shutdown() override;
  void force_close() override;

 private:
  void do_read_header();
  void on_read_header(beast::error_code ec, std::size_t bytes);
  void do_read_body();
  void on_read_body(beast::error_code ec, std::size_t bytes);
  void dispatch(Request request);
  void send(Response response);
  void on_write(bool close, beast::error_code ec, std::size_t bytes);
  void do_close();

  beast::tcp_stream stream_;
  beast::flat_buffer buffer_;
  NetContext& context_;
  std::string peer_;
  std::uint64_t registry_id_ = 0;
  bool over_capacity_;
  bool first_request_ = true;
  bool busy_ = false;     // between a complete header and the end of its response
  bool closing_ = false;  // shutdown asked: close after the response in progress
  std::optional<http::request_parser<http::string_body>> parser_;
  std::optional<http::response<http::empty_body>> continue_;
  std::optional<Response> response_;
  // For the access log.
  std::string method_;
  std::string target_;
  std::chrono::steady_clock::time_point started_{};
};

}  // namespace chihat::server::detail
