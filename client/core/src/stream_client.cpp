// StreamClient (stream_client.hpp): Beast WebSocket client of chihat-server.
//
// Everything that touches the connection runs on the one network thread, so the connection and
// the `Active` request need no lock; the mutex guards only what other threads read (the
// snapshot, the bands, the frame). A request is a small state machine:
//   connect -> GetModelInfo -> ModelInfo -> StreamRequest -> Band... -> EndOfStream
// and on a broken connection, when reconnects are left, backoff -> connect -> GetModelInfo ->
// StreamRequest from the first band not yet complete.

#include <boost/asio/ip/tcp.hpp>
#include <boost/asio/post.hpp>
#include <boost/asio/steady_timer.hpp>
#include <boost/beast/core.hpp>
#include <boost/beast/websocket.hpp>

#include <algorithm>
#include <condition_variable>
#include <cstdio>
#include <deque>
#include <mutex>
#include <thread>

#include "chihat/client/stream_client.hpp"
#include "chihat/bands/bands.hpp"
#include "chihat/wire/wire.hpp"

namespace chihat::client {

namespace beast = boost::beast;
namespace websocket = beast::websocket;
namespace net = boost::asio;
using tcp = net::ip::tcp;
using Clock = std::chrono::steady_clock;

const char* to_string(StreamState state) noexcept {
  switch (state) {
    case StreamState::kIdle: return "idle";
    case StreamState::kConnecting: return "connecting";
    case StreamState::kStreaming: return "streaming";
    case StreamState::kReconnecting: return "reconnecting";
    case StreamState::kComplete: return "complete";
    case StreamState::kCancelled: return "cancelled";
    case StreamState::kFailed: return "failed";
    case StreamState::kStopped: return "stopped";
  }
  return "unknown";
}

const char* to_string(FailureKind kind) noexcept {
  switch (kind) {
    case FailureKind::kNone: return "none";
    case FailureKind::kUnreachable: return "unreachable";
    case FailureKind::kNotFound: return "not_found";
    case FailureKind::kRefused: return "refused";
    case FailureKind::kBroken: return "broken";
    case FailureKind::kProtocol: return "protocol";
    case FailureKind::kInvalidArgument: return "invalid_argument";
  }
  return "unknown";
}

namespace {

bool terminal(StreamState s) {
  return s == StreamState::kComplete || s == StreamState::kCancelled || s == StreamState::kFailed ||
         s == StreamState::kStopped || s == StreamState::kIdle;
}

std::string seconds_text(std::chrono::milliseconds ms) {
  char buf[32];
  std::snprintf(buf, sizeof buf, "%.1f s", static_cast<double>(ms.count()) / 1000.0);
  return buf;
}

const char* server_code_name(int code) {
  return v1::ErrorCode_IsValid(code) ? v1::ErrorCode_Name(static_cast<v1::ErrorCode>(code)).c_str() : "unknown code";
}

struct Connection {
  explicit Connection(net::io_context& ioc) : resolver(ioc), ws(ioc), deadline(ioc) {}
  tcp::resolver resolver;
  websocket::stream<beast::tcp_stream> ws;
  net::steady_timer deadline;  // resolve + connect + handshake
  websocket::response_type handshake_response;
  beast::flat_buffer buffer;
  std::deque<std::string> queue;
  bool writing = false;
  bool open = false;
  bool timed_out = false;
  std::uint32_t last_issued = 0;  // stream ids 1..last_issued were opened on this connection
};

enum class Phase { kNone, kConnecting, kAwaitInfo, kStreaming, kBackoff };

// The request the network thread is working on.
struct Active {
  std::uint64_t gen = 0;
  StreamRequestOptions req;
  Phase phase = Phase::kNone;
  std::uint32_t stream_id = 0;
  int next_band = 0;  // the first band not yet complete
  int last = -1;      // resolved once the model info arrived
  int attempts = 0;   // reconnects used
  bool ever_connected = false;
  bool have_info = false;
  std::string content_hash;
  std::string selection_hash;
  bool have_selection_hash = false;
};

}  // namespace

struct StreamClient::Impl {
  Impl(ClientOptions o, Listener l) : options(std::move(o)), listener(std::move(l)), backoff(ioc) {}

  ClientOptions options;
  Listener listener;
  net::io_context ioc;
  std::optional<net::executor_work_guard<net::io_context::executor_type>> work;
  std::thread thread;
  net::steady_timer backoff;
  std::shared_ptr<Connection> conn;  // network thread only
  Active active;                     // network thread only

  mutable std::mutex m;
  mutable std::condition_variable cv;
  bool started = false;
  bool stopped = false;
  std::uint64_t generations = 0;
  StreamSnapshot snap;
  std::vector<std::vector<std::complex<double>>> bands;  // index = band; empty until received
  std::optional<ModelFrame> frame;
  Clock::time_point started_at{};
  std::optional<Clock::time_point> ended_at;

  // ---- snapshot updates (network thread) ----

  // Applies `f` to the snapshot of `gen` unless that request is over (cancelled by the user,
  // superseded, failed), then wakes waiters and tells the listener.
  template <class F>
  bool update(std::uint64_t gen, ClientEvent::Kind kind, int band, F&& f) {
    ClientEvent event{kind, gen, band, StreamState::kIdle};
    {
      std::lock_guard lock(m);
      if (snap.generation != gen || terminal(snap.state)) return false;
      f();
      if (terminal(snap.state)) ended_at = Clock::now();
      ++snap.version;
      event.state = snap.state;
    }
    cv.notify_all();
    if (listener) listener(event);
    return true;
  }

  void set_state(StreamState state, std::string message) {
    update(active.gen, ClientEvent::Kind::kState, -1, [&] {
      snap.state = state;
      snap.message = std::move(message);
    });
  }

  // Ends the active request with an error. `drop` cuts the connection (the server cannot be
  // trusted after a protocol violation); otherwise an open stream is cancelled.
  void fail(FailureKind kind, std::string message, bool drop) {
    update(active.gen, ClientEvent::Kind::kState, -1, [&] {
      snap.state = StreamState::kFailed;
      snap.failure = kind;
      snap.message = std::move(message);
    });
    if (drop) {
      drop_connection();
    } else if (active.phase == Phase::kStreaming && conn && conn->open && active.stream_id != 0) {
      send_cancel(active.stream_id);
    }
    backoff.cancel();
    active.phase = Phase::kNone;
    active.stream_id = 0;
  }

  void protocol_error(const std::string& what) {
    fail(FailureKind::kProtocol, "protocol error from " + options.url.text() + ": " + what, true);
  }

  // ---- connection ----

  void drop_connection() {
    if (!conn) return;
    beast::error_code ec;
    conn->resolver.cancel();
    conn->deadline.cancel();
    beast::get_lowest_layer(conn->ws).socket().close(ec);
    conn.reset();
  }

  void connect() {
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

  void handshake(const std::shared_ptr<Connection>& c) {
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

  void connect_failed(const std::shared_ptr<Connection>& c, const std::string& step, beast::error_code ec) {
    const std::string why = c->timed_out ? "timed out after " + seconds_text(options.connect_timeout)
                                         : ec.message();
    connection_lost(step + " " + options.url.text() + ": " + why);
  }

  // The connection is gone (or never came up): reconnect when the request allows, else fail.
  void connection_lost(const std::string& why) {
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

  void on_connected() {
    if (active.phase != Phase::kConnecting) return;  // cancelled meanwhile: stay connected, idle
    active.ever_connected = true;
    ask_info();
  }

  void ask_info() {
    active.phase = Phase::kAwaitInfo;
    v1::ClientMessage msg;
    msg.mutable_get_model_info()->set_model_id(active.req.model_id);
    send(msg.SerializeAsString());
  }

  // ---- writing ----

  void send(std::string bytes) {
    if (!conn || !conn->open) return;
    conn->queue.push_back(std::move(bytes));
    if (!conn->writing) write_next(conn);
  }

  void send_cancel(std::uint32_t id) {
    v1::ClientMessage msg;
    msg.mutable_cancel_stream()->set_stream_id(id);
    send(msg.SerializeAsString());
  }

  void write_next(const std::shared_ptr<Connection>& c) {
    c->writing = true;
    c->ws.async_write(net::buffer(c->queue.front()), [this, c](beast::error_code ec, std::size_t) {
      c->writing = false;
      if (c != conn) return;
      c->queue.pop_front();
      if (ec) return connection_lost("write to " + options.url.text() + ": " + ec.message());
      if (!c->queue.empty()) write_next(c);
    });
  }

  // ---- reading ----

  void read_loop(const std::shared_ptr<Connection>& c) {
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

  bool issued(std::uint32_t id) const { return conn && id >= 1 && id <= conn->last_issued; }

  void on_message(const std::string& bytes, bool text) {
    if (active.phase != Phase::kNone) {
      std::lock_guard lock(m);
      if (snap.generation == active.gen) snap.bytes_received += bytes.size();
    }
    if (text) return protocol_error("a text frame of " + std::to_string(bytes.size()) + " bytes");
    v1::ServerMessage msg;
    if (!msg.ParseFromString(bytes)) {
      return protocol_error("a frame of " + std::to_string(bytes.size()) +
                            " bytes that does not parse as chihat.v1.ServerMessage");
    }
    switch (msg.kind_case()) {
      case v1::ServerMessage::kModelInfo: return on_info(msg.model_info());
      case v1::ServerMessage::kBand: return on_band(msg.band());
      case v1::ServerMessage::kEndOfStream: return on_end(msg.end_of_stream());
      case v1::ServerMessage::kError: return on_error(msg.error());
      case v1::ServerMessage::KIND_NOT_SET:
        return;  // a newer message kind (proto/README.md: v1 peers ignore what they do not know)
    }
  }

  void on_info(const v1::ModelInfo& info) {
    if (active.phase != Phase::kAwaitInfo && active.phase != Phase::kStreaming) return;
    if (info.id() != active.req.model_id) return;  // an old stream's, of another model
    auto summary = wire::summary_from_proto(info);
    if (!summary) return protocol_error(summary.error().message);
    if (active.have_info && summary->content_hash != active.content_hash) {
      return fail(FailureKind::kBroken,
                  "model '" + active.req.model_id + "' changed on the server (content hash " + active.content_hash +
                      " -> " + summary->content_hash + "); the bands received cannot be continued",
                  false);
    }
    if (active.phase == Phase::kStreaming) return;  // the stream's own copy: checked above
    auto model_frame = ModelFrame::from(summary->frame_centre, summary->frame_period);
    if (!model_frame) return protocol_error("model info: " + model_frame.error().message);
    const bool resume = active.have_info;
    if (!resume) {
      const auto& r = active.req.bands;
      const int last = r.last < 0 ? summary->max_band : r.last;
      if (last > summary->max_band) {
        return fail(FailureKind::kInvalidArgument,
                    "bands " + std::to_string(r.first) + ":" + std::to_string(last) + ": model '" + summary->id +
                        "' is served up to band " + std::to_string(summary->max_band),
                    false);
      }
      if (r.first > last) {
        return fail(FailureKind::kInvalidArgument,
                    "bands " + std::to_string(r.first) + ": above the model's max band " +
                        std::to_string(summary->max_band),
                    false);
      }
      active.last = last;
      active.content_hash = summary->content_hash;
      active.have_info = true;
    }
    const bool applied = update(active.gen, ClientEvent::Kind::kModelInfo, -1, [&] {
      snap.model = *summary;
      snap.bands = {active.req.bands.first, active.last};
      if (resume) ++snap.reconnects;
      if (bands.size() != static_cast<std::size_t>(active.last) + 1) bands.assign(static_cast<std::size_t>(active.last) + 1, {});
      frame = *model_frame;
    });
    if (!applied) return;
    if (active.next_band > active.last) return complete();  // everything arrived before the break
    open_stream();
  }

  void open_stream() {
    v1::ClientMessage msg;
    auto* r = msg.mutable_stream_request();
    active.stream_id = ++conn->last_issued;
    r->set_stream_id(active.stream_id);
    r->set_model_id(active.req.model_id);
    r->set_first_band(static_cast<std::uint32_t>(active.next_band));
    r->set_last_band(static_cast<std::uint32_t>(active.last));
    if (!active.req.selection.is_all()) wire::to_proto(active.req.selection, *r->mutable_selection());
    r->set_encoding(wire::to_proto(active.req.encoding));
    r->set_max_bytes_per_second(active.req.max_bytes_per_second);
    active.phase = Phase::kStreaming;
    send(msg.SerializeAsString());
    set_state(StreamState::kStreaming, "streaming bands " + std::to_string(active.next_band) + ".." +
                                           std::to_string(active.last) + " of '" + active.req.model_id + "'");
  }

  void on_band(const v1::Band& band) {
    const std::uint32_t id = band.stream_id();
    if (active.phase != Phase::kStreaming || id != active.stream_id) {
      if (issued(id)) return;  // a cancelled stream's band still in flight
      return protocol_error("a band for stream " + std::to_string(id) + ", which this client never opened");
    }
    const int b = static_cast<int>(std::min<std::uint32_t>(band.band(), kMaxSupportedBand + 1));
    const std::string name = "band " + std::to_string(band.band());
    if (band.model_id() != active.req.model_id) {
      return protocol_error(name + ": model '" + wire::printable_excerpt(band.model_id()) + "', requested '" +
                            active.req.model_id + "'");
    }
    if (b != active.next_band) {
      return protocol_error(name + " out of order: expected band " + std::to_string(active.next_band));
    }
    if (b > active.last) return protocol_error(name + " beyond the requested last band " + std::to_string(active.last));
    const auto wire_encoding = wire::encoding_from_proto(band.encoding());
    if (!wire_encoding) return protocol_error(name + ": unknown encoding " + std::to_string(band.encoding()));
    const BandEncoding encoding = *wire_encoding;
    if (encoding != active.req.encoding) {
      return protocol_error(name + ": encoding " + to_string(encoding) + ", requested " + to_string(active.req.encoding));
    }
    const std::size_t expected = band_size(b);
    if (band.count() != expected) {
      return protocol_error(name + ": count " + std::to_string(band.count()) + ", expected " + std::to_string(expected));
    }
    if (active.have_selection_hash && band.selection_hash() != active.selection_hash) {
      return protocol_error(name + ": selection hash changed within the request");
    }
    auto values = decode_band(band.payload(), encoding, expected, b);
    if (!values) return protocol_error(values.error().message);
    if (encoding == BandEncoding::kQuantized16) {
      auto scale = read_quantized16_scale(band.payload(), b);
      if (!scale) return protocol_error(scale.error().message);
      if (*scale != band.scale()) return protocol_error(name + ": scale field differs from the payload's header");
    }
    active.selection_hash = band.selection_hash();
    active.have_selection_hash = true;
    ++active.next_band;
    const std::size_t payload = band.payload().size();
    update(active.gen, ClientEvent::Kind::kBand, b, [&] {
      bands[static_cast<std::size_t>(b)] = std::move(*values);
      snap.complete_band = b;
      snap.coefficients += expected;
      snap.payload_bytes += payload;
      snap.selection_hash = wire::printable_excerpt(band.selection_hash());
      if (!snap.first_band_seconds) {
        snap.first_band_seconds = std::chrono::duration<double>(Clock::now() - started_at).count();
      }
      snap.message = "received band " + std::to_string(b) + " of " + std::to_string(active.last);
    });
  }

  void complete() {
    active.phase = Phase::kNone;
    active.stream_id = 0;
    update(active.gen, ClientEvent::Kind::kState, -1, [&] {
      snap.state = StreamState::kComplete;
      snap.message = "complete: bands " + std::to_string(snap.bands.first) + ".." + std::to_string(snap.bands.last) +
                     ", " + std::to_string(snap.coefficients) + " coefficients";
    });
  }

  void on_end(const v1::EndOfStream& end) {
    const std::uint32_t id = end.stream_id();
    if (active.phase != Phase::kStreaming || id != active.stream_id) {
      if (issued(id)) return;
      return protocol_error("end of stream " + std::to_string(id) + ", which this client never opened");
    }
    if (end.cancelled()) {
      return fail(FailureKind::kRefused, "the server cancelled the stream after band " + std::to_string(active.next_band - 1),
                  false);
    }
    if (active.next_band <= active.last) {
      return protocol_error("the stream ended before band " + std::to_string(active.next_band) + " (requested up to " +
                            std::to_string(active.last) + ")");
    }
    complete();
  }

  void on_error(const v1::Error& error) {
    const std::string text = std::string(server_code_name(error.code())) + ": " + wire::printable_excerpt(error.message());
    if (error.has_stream_id()) {
      const std::uint32_t id = error.stream_id();
      if (active.phase != Phase::kStreaming || id != active.stream_id) {
        if (issued(id)) return;
        return protocol_error("an error for stream " + std::to_string(id) + ", which this client never opened (" + text + ")");
      }
    } else if (active.phase != Phase::kAwaitInfo && active.phase != Phase::kStreaming) {
      return;  // about nothing this client is waiting for
    }
    if (error.code() == v1::ERROR_CODE_NOT_FOUND) {
      return fail(FailureKind::kNotFound,
                  "model '" + active.req.model_id + "' not found on " + options.url.text() + " (" + text + ")", false);
    }
    fail(FailureKind::kRefused, "server error from " + options.url.text() + ": " + text, false);
  }

  // ---- requests (network thread) ----

  void start(std::uint64_t gen, StreamRequestOptions req) {
    {
      std::lock_guard lock(m);
      if (snap.generation != gen || terminal(snap.state)) return;  // superseded or cancelled already
    }
    end_active();
    active = Active{};
    active.gen = gen;
    active.req = std::move(req);
    active.next_band = active.req.bands.first;
    if (conn && conn->open) {
      active.ever_connected = true;
      ask_info();
    } else {
      connect();
    }
  }

  void end_active() {
    if (active.phase == Phase::kStreaming && conn && conn->open && active.stream_id != 0) send_cancel(active.stream_id);
    backoff.cancel();
    active.phase = Phase::kNone;
    active.stream_id = 0;
  }

  void shut_down() {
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
};

StreamClient::StreamClient(ClientOptions options, Listener listener)
    : options_(options), impl_(std::make_shared<Impl>(std::move(options), std::move(listener))) {}

StreamClient::~StreamClient() { stop(); }

Result<std::uint64_t> StreamClient::request(StreamRequestOptions request) {
  if (!wire::is_valid_model_id(request.model_id)) {
    return make_error(ErrorCode::kInvalidArgument,
                      "model id '" + wire::printable_excerpt(request.model_id) + "' is not [A-Za-z0-9_-]{1,64}");
  }
  const auto& r = request.bands;
  if (r.first < 0 || r.first > kMaxSupportedBand || r.last < -1 || r.last > kMaxSupportedBand ||
      (r.last >= 0 && r.first > r.last)) {
    return make_error(ErrorCode::kInvalidArgument, "bands " + std::to_string(r.first) + ":" + std::to_string(r.last) +
                                                       ": need 0 <= first <= last <= " +
                                                       std::to_string(kMaxSupportedBand));
  }
  if (auto ok = validate(request.selection); !ok) return ok.error();
  Impl& impl = *impl_;
  std::uint64_t gen = 0;
  {
    std::lock_guard lock(impl.m);
    if (impl.stopped) return make_error(ErrorCode::kInvalidArgument, "the client was stopped");
    gen = ++impl.generations;
    StreamSnapshot fresh;
    fresh.version = impl.snap.version + 1;
    fresh.generation = gen;
    fresh.state = StreamState::kConnecting;
    fresh.message = "connecting to " + impl.options.url.text();
    fresh.bands = request.bands;
    fresh.encoding = request.encoding;
    impl.snap = std::move(fresh);
    impl.bands.clear();
    impl.frame.reset();
    impl.started_at = Clock::now();
    impl.ended_at.reset();
    if (!impl.started) {
      impl.started = true;
      impl.work.emplace(impl.ioc.get_executor());
      impl.thread = std::thread([&impl] { impl.ioc.run(); });
    }
  }
  impl.cv.notify_all();
  net::post(impl.ioc, [&impl, gen, req = std::move(request)]() mutable { impl.start(gen, std::move(req)); });
  return gen;
}

void StreamClient::cancel() {
  Impl& impl = *impl_;
  std::uint64_t gen = 0;
  {
    std::lock_guard lock(impl.m);
    if (terminal(impl.snap.state)) return;
    impl.snap.state = StreamState::kCancelled;
    impl.snap.message = "cancelled";
    impl.ended_at = Clock::now();
    ++impl.snap.version;
    gen = impl.snap.generation;
  }
  impl.cv.notify_all();
  net::post(impl.ioc, [&impl, gen] {
    if (impl.active.gen == gen) impl.end_active();
  });
}

void StreamClient::stop() {
  Impl& impl = *impl_;
  {
    std::lock_guard lock(impl.m);
    if (impl.stopped) return;
    impl.stopped = true;
  }
  if (impl.thread.joinable()) {
    net::post(impl.ioc, [&impl] { impl.shut_down(); });
    impl.work.reset();
    impl.thread.join();
  }
  {
    std::lock_guard lock(impl.m);
    if (!terminal(impl.snap.state) || impl.snap.state == StreamState::kIdle) {
      impl.snap.state = StreamState::kStopped;
      impl.snap.message = "stopped";
      impl.ended_at = Clock::now();
      ++impl.snap.version;
    }
  }
  impl.cv.notify_all();
}

namespace {

StreamSnapshot timed(const StreamSnapshot& s, Clock::time_point start, const std::optional<Clock::time_point>& end) {
  StreamSnapshot out = s;
  if (s.generation != 0) out.seconds_since_connect = std::chrono::duration<double>(end.value_or(Clock::now()) - start).count();
  return out;
}

}  // namespace

StreamSnapshot StreamClient::snapshot() const {
  std::lock_guard lock(impl_->m);
  return timed(impl_->snap, impl_->started_at, impl_->ended_at);
}

StreamSnapshot StreamClient::wait_for_update(std::uint64_t seen_version, std::chrono::milliseconds timeout) const {
  std::unique_lock lock(impl_->m);
  impl_->cv.wait_for(lock, timeout, [&] { return impl_->snap.version != seen_version; });
  return timed(impl_->snap, impl_->started_at, impl_->ended_at);
}

std::optional<ModelBands> StreamClient::bands_through(int band) const {
  std::lock_guard lock(impl_->m);
  const Impl& impl = *impl_;
  if (!impl.frame || band < 0 || band > impl.snap.complete_band) return std::nullopt;
  ModelBands out{*impl.frame, {}};
  out.bands.reserve(static_cast<std::size_t>(band) + 1);
  for (int b = 0; b <= band; ++b) {
    if (b < impl.snap.bands.first) {
      out.bands.emplace_back(band_size(b));  // not requested: zero
    } else {
      out.bands.push_back(impl.bands[static_cast<std::size_t>(b)]);
    }
  }
  return out;
}

}  // namespace chihat::client
