#pragma once
// HttpSession: one HTTP/1.1 connection, one request at a time (no pipelining: a client that
// pipelines is answered in order, just not concurrently). Per request:
//   read the header (header_timeout, keep_alive_timeout between requests) -> check_admission
//   (rate limit, Content-Length, token: refused before the body is read) -> 100 Continue when
//   asked -> read the body (body_limit, body_timeout) -> a WebSocket upgrade hands the socket to
//   a WebSocketSession; anything else goes to handle_request, inline when it is quick -> write
//   the response -> one access-log line.
// A request that may be slow (needs_computation_thread) first goes to the store lane
// (answer_from_store: answered there when every band it needs is stored), then, if it must
// compute, to the computation queue under the address's share (max_queued_computations_per_address).
// While a GET waits or runs, the socket is watched: a client that closes its connection has its
// queued computation cancelled (a running one stops between bands) and no answer is written.
// Admission: each connection takes a slot of its address (Service::connection_shares); one
// refused a slot (max_connections, max_connections_per_address) answers its first request 503,
// waiting for it at most kRefusedHeaderTimeout, and closes.
// Internal to server/net.

#include <atomic>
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

// How long a connection refused a slot may take to send the request its 503 answers.
inline constexpr std::chrono::milliseconds kRefusedHeaderTimeout{2000};

class HttpSession : public Session, public std::enable_shared_from_this<HttpSession> {
 public:
  // Takes a connection slot of the peer's address; without one (the server or the address at
  // its limit) the first request is answered 503 and the connection closed.
  HttpSession(tcp::socket&& socket, NetContext& context);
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
  void submit_computation(std::shared_ptr<const Request> request, RequestContext context);
  void watch_client();
  void on_client_readable(beast::error_code ec);
  void abandon();
  void send(Response response);
  void on_write(bool close, beast::error_code ec, std::size_t bytes);
  void do_close();

  beast::tcp_stream stream_;
  beast::flat_buffer buffer_;
  NetContext& context_;
  std::string peer_;
  std::uint64_t registry_id_ = 0;
  ConnectionSlot slot_;
  AddressShares::Admit admit_ = AddressShares::Admit::kYes;
  bool over_capacity_ = false;  // refused a slot
  // The request in the store lane or the computation queue: its client's presence, its ticket.
  std::shared_ptr<std::atomic<bool>> gone_;
  std::uint64_t ticket_ = 0;
  bool watching_ = false;   // an async_wait for the client's close is pending
  bool abandoned_ = false;  // the client left: nothing more is written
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
