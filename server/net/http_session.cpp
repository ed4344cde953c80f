#include "net/http_session.hpp"

#include <sys/socket.h>

#include <algorithm>
#include <cerrno>
#include <utility>

#include <boost/asio/dispatch.hpp>
#include <boost/asio/post.hpp>
#include <boost/beast/websocket/rfc6455.hpp>
#include <spdlog/spdlog.h>

#include "net/websocket_session.hpp"

namespace chihat::server::detail {

namespace {

// Beast's default is 8 KiB too; named here because it is part of what a client may send.
constexpr std::uint32_t kHeaderLimit = 8 * 1024;

std::string peer_of(const tcp::socket& socket) {
  beast::error_code ec;
  const auto endpoint = socket.remote_endpoint(ec);
  return ec ? std::string("unknown") : endpoint.address().to_string();
}

}  // namespace

HttpSession::HttpSession(tcp::socket&& socket, NetContext& context)
    : stream_(std::move(socket)), context_(context), peer_(peer_of(stream_.socket())) {
  Metrics& m = context_.service.metrics();
  m.connections_open.fetch_add(1);
  admit_ = context_.service.connection_shares().try_acquire(peer_);
  if (admit_ == AddressShares::Admit::kYes) {
    slot_ = ConnectionSlot(context_.service.connection_shares(), peer_);
  } else {
    over_capacity_ = true;
    m.connections_refused.fetch_add(1);
    if (admit_ == AddressShares::Admit::kAddressFull) m.connections_refused_address.fetch_add(1);
  }
  // Responses and band frames are written whole; Nagle's algorithm would only hold back the
  // tail of each one waiting for an ACK (tens of ms against delayed ACKs).
  beast::error_code ignored;
  stream_.socket().set_option(tcp::no_delay(true), ignored);
}

HttpSession::~HttpSession() {
  context_.sessions.remove(registry_id_);
  context_.service.metrics().connections_open.fetch_sub(1);
}

void HttpSession::run() {
  registry_id_ = context_.sessions.add(weak_from_this());
  // A session accepted just as the shutdown began would miss the broadcast.
  if (context_.shutting_down) closing_ = true;
  net::dispatch(stream_.get_executor(), [self = shared_from_this()] { self->do_read_header(); });
}

void HttpSession::shutdown() {
  net::post(stream_.get_executor(), [self = shared_from_this()] {
    self->closing_ = true;
    // Waiting for a request that may never come: close now. Otherwise the response in progress
    // goes out with Connection: close.
    if (!self->busy_) self->do_close();
  });
}

void HttpSession::force_close() {
  net::post(stream_.get_executor(), [self = shared_from_this()] {
    beast::error_code ignored;
    self->stream_.socket().close(ignored);
  });
}

void HttpSession::do_read_header() {
  if (closing_ && !first_request_) return do_close();
  const ServerLimits& limits = context_.service.limits();
  parser_.emplace();
  parser_->header_limit(kHeaderLimit);
  // Beast's default body limit (1 MB) is checked against Content-Length while the header is
  // parsed: it would refuse every upload over 1 MB with a 400 before check_admission can apply
  // the configured limits (413). The real per-request limit is set once the header is known.
  parser_->body_limit(boost::none);
  stream_.expires_after(over_capacity_ ? std::min<std::chrono::milliseconds>(limits.header_timeout, kRefusedHeaderTimeout)
                        : first_request_ ? limits.header_timeout
                                         : limits.keep_alive_timeout);
  http::async_read_header(stream_, buffer_, *parser_,
                          beast::bind_front_handler(&HttpSession::on_read_header, shared_from_this()));
}

void HttpSession::on_read_header(beast::error_code ec, std::size_t /*bytes*/) {
  if (ec == http::error::end_of_stream) return do_close();
  if (ec) {
    // A parse error (garbage, an oversized header) is answered once, then the connection ends:
    // after a framing error nothing that follows can be trusted to start a request.
    if (ec.category() == http::make_error_code(http::error::bad_target).category()) {
      busy_ = true;
      started_ = std::chrono::steady_clock::now();
      method_.clear();
      target_.clear();
      Request header;
      Response r = ec == http::error::header_limit
                       ? error_response(context_.service, header, http::status::request_header_fields_too_large,
                                        error_code::kLimit, "request header over 8 KiB")
                       : error_response(context_.service, header, http::status::bad_request, error_code::kBadRequest,
                                        "malformed HTTP request: " + ec.message());
      r.keep_alive(false);
      return send(std::move(r));
    }
    return fail(ec, "read header", peer_);
  }
  busy_ = true;
  started_ = std::chrono::steady_clock::now();
  const Request& header = parser_->get();
  method_ = std::string(header.method_string());
  target_ = std::string(header.target().substr(0, 512));
  if (over_capacity_) {
    const std::string why = admit_ == AddressShares::Admit::kAddressFull
                                ? "too many connections from this address (at most " +
                                      std::to_string(context_.service.limits().max_connections_per_address) +
                                      "); retry later"
                                : "server at its connection limit; retry later";
    return send(error_response(context_.service, header, http::status::service_unavailable, error_code::kUnavailable,
                               why));
  }
  if (auto refused = check_admission(context_.service, header, RequestContext{peer_})) {
    // The body (if any) is left unread, so the connection cannot be reused.
    refused->keep_alive(false);
    return send(std::move(*refused));
  }
  parser_->body_limit(body_limit(context_.service, header));
  if (beast::iequals(header[http::field::expect], "100-continue")) {
    continue_.emplace(http::status::continue_, header.version());
    return http::async_write(stream_, *continue_, [self = shared_from_this()](beast::error_code wec, std::size_t) {
      self->continue_.reset();
      if (wec) return fail(wec, "write 100-continue", self->peer_);
      self->do_read_body();
    });
  }
  do_read_body();
}

void HttpSession::do_read_body() {
  const ServerLimits& limits = context_.service.limits();
  const bool upload = parser_->get().method() == http::verb::put || parser_->get().method() == http::verb::patch;
  stream_.expires_after(upload ? limits.body_timeout : limits.header_timeout);
  http::async_read(stream_, buffer_, *parser_, beast::bind_front_handler(&HttpSession::on_read_body, shared_from_this()));
}

void HttpSession::on_read_body(beast::error_code ec, std::size_t /*bytes*/) {
  if (ec == http::error::body_limit) {
    Response r = error_response(context_.service, parser_->get(), http::status::payload_too_large,
                                error_code::kPayloadTooLarge,
                                "body exceeds the limit of " + std::to_string(body_limit(context_.service, parser_->get())) +
                                    " bytes");
    r.keep_alive(false);
    return send(std::move(r));
  }
  if (ec && ec.category() == http::make_error_code(http::error::bad_chunk).category() &&
      ec != http::error::partial_message) {
    // A malformed body (a bad or overflowing chunk size, say) is answered, then the connection
    // ends: nothing after a framing error can be trusted to start a request.
    Response r = error_response(context_.service, parser_->get(), http::status::bad_request, error_code::kBadRequest,
                                "malformed HTTP body: " + ec.message());
    r.keep_alive(false);
    return send(std::move(r));
  }
  if (ec) return fail(ec, "read body", peer_);
  Request request = parser_->release();
  if (beast::websocket::is_upgrade(request)) {
    if (auto refused = check_upgrade(context_.service, request)) {
      refused->keep_alive(false);
      return send(std::move(*refused));
    }
    stream_.expires_never();
    context_.service.metrics().count_request(101);
    spdlog::info("{} \"{} {}\" 101 upgrade", peer_, method_, target_);
    // The socket moves to the WebSocket session; this session ends with this handler.
    std::make_shared<WebSocketSession>(stream_.release_socket(), context_, peer_, std::move(slot_))
        ->run(std::move(request));
    return;
  }
  dispatch(std::move(request));
}

void HttpSession::dispatch(Request request) {
  Service& service = context_.service;
  if (!needs_computation_thread(request)) return send(handle_request(service, request, RequestContext{peer_}));
  // Slow work leaves the network thread; the answer comes back to this session's strand.
  stream_.expires_never();
  gone_ = std::make_shared<std::atomic<bool>>(false);
  RequestContext request_context{peer_, gone_};
  auto shared_request = std::make_shared<const Request>(std::move(request));
  const bool read_only = shared_request->method() == http::verb::get || shared_request->method() == http::verb::head;
  // A write is carried out whether or not its client stays to read the answer, and always computes.
  if (!read_only) return submit_computation(std::move(shared_request), std::move(request_context));
  watch_client();
  const bool queued = service.pool().submit_store([self = shared_from_this(), shared_request, request_context] {
    if (request_context.gone()) return;
    auto answer = answer_from_store(self->context_.service, *shared_request, request_context);
    net::post(self->stream_.get_executor(), [self, shared_request, request_context, answer = std::move(answer)]() mutable {
      if (answer) return self->send(std::move(*answer));
      self->submit_computation(std::move(shared_request), std::move(request_context));
    });
  });
  if (!queued) {
    send(error_response(service, *shared_request, http::status::service_unavailable, error_code::kUnavailable,
                        "server is shutting down"));
  }
}

void HttpSession::submit_computation(std::shared_ptr<const Request> request, RequestContext request_context) {
  if (abandoned_) return;
  Service& service = context_.service;
  const Submission submitted = service.pool().submit(
      [self = shared_from_this(), request, request_context] {
        if (request_context.gone()) return;
        Response response = handle_request(self->context_.service, *request, request_context);
        net::post(self->stream_.get_executor(),
                  [self, response = std::move(response)]() mutable { self->send(std::move(response)); });
      },
      peer_, service.limits().max_queued_computations_per_address);
  if (submitted) {
    ticket_ = submitted.ticket;
    return;
  }
  if (submitted.over_share) {
    service.metrics().http_compute_refused.fetch_add(1);
    Response r = error_response(service, *request, http::status::service_unavailable, error_code::kUnavailable,
                                "too many computations queued from this address (at most " +
                                    std::to_string(service.limits().max_queued_computations_per_address) +
                                    "); retry later");
    r.set(http::field::retry_after, "1");
    return send(std::move(r));
  }
  send(error_response(service, *request, http::status::service_unavailable, error_code::kUnavailable,
                      "server is shutting down"));
}

// Readable while a request waits: either the client closed (EOF or reset: it will never read the
// answer) or it is pipelining its next request (it is there; watching stops). A half-close after
// the request counts as leaving, as in most servers: HTTP/1.1 clients do not half-close.
void HttpSession::watch_client() {
  watching_ = true;
  stream_.socket().async_wait(tcp::socket::wait_read,
                              beast::bind_front_handler(&HttpSession::on_client_readable, shared_from_this()));
}

void HttpSession::on_client_readable(beast::error_code ec) {
  if (!watching_ || ec == net::error::operation_aborted) return;  // the answer went first
  if (!ec) {
    char byte = 0;
    const ssize_t n = ::recv(stream_.socket().native_handle(), &byte, 1, MSG_PEEK | MSG_DONTWAIT);
    if (n > 0) {
      watching_ = false;
      return;
    }
    if (n < 0 && (errno == EAGAIN || errno == EWOULDBLOCK || errno == EINTR)) return watch_client();
  }
  watching_ = false;
  abandon();
}

void HttpSession::abandon() {
  abandoned_ = true;
  if (gone_) gone_->store(true);
  Service& service = context_.service;
  service.metrics().http_abandoned.fetch_add(1);
  const bool dropped = ticket_ != 0 && service.pool().cancel(peer_, ticket_);
  ticket_ = 0;
  const double ms = std::chrono::duration<double, std::milli>(std::chrono::steady_clock::now() - started_).count();
  spdlog::info("{} \"{} {}\" client gone after {:.1f}ms{}", peer_, method_, target_, ms,
               dropped ? ": queued computation dropped" : "");
  busy_ = false;
  do_close();
}

void HttpSession::send(Response response) {
  if (abandoned_) return;  // closed; nobody reads this answer
  if (watching_) {
    watching_ = false;
    beast::error_code ignored;
    stream_.socket().cancel(ignored);  // the close watch: nothing else is pending on the socket now
  }
  ticket_ = 0;
  gone_.reset();
  if (closing_ || context_.shutting_down) response.keep_alive(false);
  const bool close = !response.keep_alive() || over_capacity_;
  if (close) response.keep_alive(false);
  response_.emplace(std::move(response));
  // Counted before the write, not after it: a client that has read this answer and then asks
  // /metrics must find it counted (the write's completion can run after the client's next request).
  context_.service.metrics().count_request(static_cast<int>(response_->result_int()));
  stream_.expires_after(context_.service.limits().send_stall_timeout);
  http::async_write(stream_, *response_, beast::bind_front_handler(&HttpSession::on_write, shared_from_this(), close));
}

void HttpSession::on_write(bool close, beast::error_code ec, std::size_t bytes) {
  const int status = static_cast<int>(response_->result_int());
  context_.service.metrics().http_response_bytes.fetch_add(bytes);
  const double ms = std::chrono::duration<double, std::milli>(std::chrono::steady_clock::now() - started_).count();
  spdlog::info("{} \"{} {}\" {} {} {:.1f}ms", peer_, method_.empty() ? "-" : method_, target_.empty() ? "-" : target_,
               status, bytes, ms);
  response_.reset();
  busy_ = false;
  first_request_ = false;
  if (ec) return fail(ec, "write", peer_);
  if (close || closing_) return do_close();
  do_read_header();
}

void HttpSession::do_close() {
  beast::error_code ec;
  // Send a FIN so the client reads the whole response before the connection ends.
  stream_.socket().shutdown(tcp::socket::shutdown_send, ec);
  stream_.socket().close(ec);
}

}  // namespace chihat::server::detail
