// StreamClient's connection (stream_client_impl.hpp): resolve, connect and the WebSocket
// handshake under one deadline, reconnecting with exponential backoff when the request allows,
// a write queue (Beast allows one async_write at a time) and the read loop. Every completion
// handler first checks that its connection is still the current one: a dropped connection's
// handlers still run once (with operation_aborted or a late result) and must change nothing.

#include <boost/asio/steady_timer.hpp>
#include <boost/beast/core.hpp>
#include <boost/beast/websocket.hpp>

#include <algorithm>
#include <cstdio>
#include <memory>
#include <string>

#include "chihat/wire/wire.hpp"
#include "stream_client_impl.hpp"

namespace chihat::client {

namespace {

std::string seconds_text(std::chrono::milliseconds ms) {
  char buf[32];
  std::snprintf(buf, sizeof buf, "%.1f s", static_cast<double>(ms.count()) / 1000.0);
  return buf;
}

}  // namespace

void StreamClient::Impl::drop_connection() {
  if (!conn) return;
  beast::error_code ec;
  conn->resolver.cancel();
  conn->deadline.cancel();
  beast::get_lowest_layer(conn->ws).socket().close(ec);
  conn.reset();
}

void StreamClient::Impl::connect() {
  active.phase = Phase::kConnecting;
  set_state(active.attempts == 0 ? StreamState::kConnecting : StreamState::kReconnecting,
            "connecting to " + options.url.text());
  drop_connection();
  auto c = std::make_shared<Connection>(ioc);
  conn = c;
  c->deadline.expires_after(options.connect_timeout);
  c->deadline.async_wait([this, c](beast::error_code ec) {
    if (ec || c != conn || c->open) return;
    c->timed_out = true;
    beast::error_code ignored;
    c->resolver.cancel();
    beast::get_lowest_layer(c->ws).socket().close(ignored);
  });
  c->resolver.async_resolve(options.url.host, std::to_string(options.url.port),
                            [this, c](beast::error_code ec, tcp::resolver::results_type results) {
                              if (c != conn) return;
                              if (ec) return connect_failed(c, "resolve " + options.url.host, ec);
                              beast::get_lowest_layer(c->ws).async_connect(
                                  results, [this, c](beast::error_code ec2, const tcp::endpoint&) {
                                    if (c != conn) return;
                                    if (ec2) return connect_failed(c, "connect", ec2);
                                    handshake(c);
                                  });
                            });
}

void StreamClient::Impl::handshake(const std::shared_ptr<Connection>& c) {
  beast::error_code ignored;
  beast::get_lowest_layer(c->ws).socket().set_option(tcp::no_delay(true), ignored);
  websocket::stream_base::timeout timeout;
  timeout.handshake_timeout = options.connect_timeout;
  timeout.idle_timeout = options.read_timeout;
  timeout.keep_alive_pings = true;  // a server busy computing a band still answers pings
  c->ws.set_option(timeout);
  c->ws.set_option(websocket::stream_base::decorator([](websocket::request_type& req) {
    req.set(beast::http::field::sec_websocket_protocol, "chihat.v1");
    req.set(beast::http::field::user_agent, "chihat-client");
  }));
  c->ws.read_message_max(options.max_message_bytes);
  c->ws.binary(true);
  const std::string host = options.url.host.find(':') != std::string::npos
                               ? "[" + options.url.host + "]:" + std::to_string(options.url.port)
                               : options.url.host + ":" + std::to_string(options.url.port);
  c->ws.async_handshake(c->handshake_response, host, "/v1/stream", [this, c](beast::error_code ec) {
    if (c != conn) return;
    if (ec) return connect_failed(c, "WebSocket handshake on /v1/stream", ec);
    if (c->handshake_response[beast::http::field::sec_websocket_protocol] != "chihat.v1") {
      return protocol_error("the WebSocket upgrade did not select subprotocol chihat.v1");
    }
    c->open = true;
    c->deadline.cancel();
    read_loop(c);
    on_connected();
  });
}

void StreamClient::Impl::connect_failed(const std::shared_ptr<Connection>& c, const std::string& step, beast::error_code ec) {
  const std::string why = c->timed_out ? "timed out after " + seconds_text(options.connect_timeout)
                                       : ec.message();
  connection_lost(step + " " + options.url.text() + ": " + why);
}

void StreamClient::Impl::connection_lost(const std::string& why) {
  drop_connection();
  if (active.phase == Phase::kNone || active.phase == Phase::kBackoff) return;
  const std::string where = active.next_band > active.req.bands.first
                                ? "after band " + std::to_string(active.next_band - 1)
                                : "before the first band";
  if (active.attempts < options.reconnect_attempts) {
    ++active.attempts;
    auto delay = options.reconnect_backoff;
    for (int i = 1; i < active.attempts && delay < options.reconnect_backoff_max; ++i) delay *= 2;
    delay = std::min(delay, options.reconnect_backoff_max);
    active.phase = Phase::kBackoff;
    set_state(StreamState::kReconnecting, "connection lost " + where + " (" + why + "); reconnecting in " +
                                              seconds_text(delay) + " (attempt " + std::to_string(active.attempts) +
                                              "/" + std::to_string(options.reconnect_attempts) + ")");
    const std::uint64_t gen = active.gen;
    backoff.expires_after(delay);
    backoff.async_wait([this, gen](beast::error_code ec) {
      if (ec || active.gen != gen || active.phase != Phase::kBackoff) return;
      connect();
    });
    return;
  }
  const std::string tries =
      options.reconnect_attempts > 0 ? " (after " + std::to_string(options.reconnect_attempts) + " reconnects)" : "";
  if (!active.ever_connected) {
    fail(FailureKind::kUnreachable, "cannot reach server: " + why + tries, false);
  } else {
    fail(FailureKind::kBroken, "stream broken " + where + ": " + why + tries, false);
  }
}

void StreamClient::Impl::send(std::string bytes) {
  if (!conn || !conn->open) return;
  conn->queue.push_back(std::move(bytes));
  if (!conn->writing) write_next(conn);
}

void StreamClient::Impl::send_cancel(std::uint32_t id) {
  v1::ClientMessage msg;
  msg.mutable_cancel_stream()->set_stream_id(id);
  send(msg.SerializeAsString());
}

void StreamClient::Impl::write_next(const std::shared_ptr<Connection>& c) {
  c->writing = true;
  c->ws.async_write(net::buffer(c->queue.front()), [this, c](beast::error_code ec, std::size_t) {
    c->writing = false;
    if (c != conn) return;
    c->queue.pop_front();
    if (ec) return connection_lost("write to " + options.url.text() + ": " + ec.message());
    if (!c->queue.empty()) write_next(c);
  });
}

void StreamClient::Impl::read_loop(const std::shared_ptr<Connection>& c) {
  c->ws.async_read(c->buffer, [this, c](beast::error_code ec, std::size_t n) {
    if (c != conn) return;
    if (ec == websocket::error::message_too_big) {
      return protocol_error("a message over " + std::to_string(options.max_message_bytes) + " bytes");
    }
    if (ec == websocket::error::closed) {
      const auto& reason = c->ws.reason();
      return connection_lost("server closed the connection (code " + std::to_string(reason.code) +
                             (reason.reason.empty() ? "" : ", " + wire::printable_excerpt(std::string_view(reason.reason.data(), reason.reason.size()))) + ")");
    }
    if (ec) return connection_lost("read from " + options.url.text() + ": " + ec.message());
    const bool text = !c->ws.got_binary();
    std::string bytes = beast::buffers_to_string(c->buffer.data());
    c->buffer.consume(n);
    on_message(bytes, text);
    if (c == conn) read_loop(c);
  });
}

void StreamClient::Impl::shut_down() {
  end_active();
  auto c = conn;
  if (!c || !c->open) {
    drop_connection();
    ioc.stop();
    return;
  }
  // A polite close, bounded: a server that does not answer it is cut after a second.
  auto guard = std::make_shared<net::steady_timer>(ioc, std::chrono::seconds(1));
  guard->async_wait([this](beast::error_code) { ioc.stop(); });
  c->ws.async_close(websocket::close_code::normal, [this, guard](beast::error_code) {
    guard->cancel();
    ioc.stop();
  });
}

}  // namespace chihat::client
