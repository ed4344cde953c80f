#pragma once
// Private to chihat::client_core: the state behind StreamClient (stream_client.hpp), shared by
//   stream_client.cpp             the public member functions: request, cancel, stop, snapshots
//                                 and the copy of the bands;
//   stream_client_session.cpp     the request's state machine: the server's messages checked
//                                 and applied (ModelInfo, Band, EndOfStream, Error);
//   stream_client_connection.cpp  the connection: connect, handshake, reconnect with backoff,
//                                 the write queue, the read loop, the closing handshake.
// Only those files include this header (it pulls in Beast).
//
// Ownership: StreamClient holds Impl through a shared_ptr; Impl owns the io_context, the network
// thread and the connection. Thread safety: the members marked "network thread only" and the
// member functions are used by the network thread alone (the public functions post to it), so
// they need no lock; `m` guards the rest, which other threads read.
//
// A request is a small state machine:
//   connect -> GetModelInfo -> ModelInfo -> StreamRequest -> Band... [-> FinalMesh] -> EndOfStream
// and on a broken connection, when reconnects are left, backoff -> connect -> GetModelInfo ->
// StreamRequest from the first band not yet complete.

#include <boost/asio/executor_work_guard.hpp>
#include <boost/asio/io_context.hpp>
#include <boost/asio/ip/tcp.hpp>
#include <boost/asio/steady_timer.hpp>
#include <boost/beast/core.hpp>
#include <boost/beast/websocket.hpp>

#include <chrono>
#include <complex>
#include <condition_variable>
#include <cstdint>
#include <deque>
#include <memory>
#include <mutex>
#include <optional>
#include <string>
#include <thread>
#include <utility>
#include <vector>

#include "chihat/client/stream_client.hpp"
#include "chihat/v1/chihat.pb.h"

namespace chihat::client {

namespace beast = boost::beast;
namespace websocket = beast::websocket;
namespace net = boost::asio;
using tcp = net::ip::tcp;
using Clock = std::chrono::steady_clock;

namespace stream_detail {

// A state after which a request takes no more updates (kIdle: no request was made yet).
inline bool terminal(StreamState s) {
  return s == StreamState::kComplete || s == StreamState::kCancelled || s == StreamState::kFailed ||
         s == StreamState::kStopped || s == StreamState::kIdle;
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

// Where the active request stands in that state machine.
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
  bool have_final_mesh = false;  // the asked-for FinalMesh arrived
  // A resume after every band but before the final mesh asks again from the last band, which
  // arrives a second time and is skipped.
  bool repeat_last_band = false;
};

}  // namespace stream_detail

struct StreamClient::Impl {
  using Connection = stream_detail::Connection;
  using Phase = stream_detail::Phase;
  using Active = stream_detail::Active;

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
  std::shared_ptr<const TriangleMesh> final_mesh;  // of the current generation, once received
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
      if (snap.generation != gen || stream_detail::terminal(snap.state)) return false;
      f();
      if (stream_detail::terminal(snap.state)) ended_at = Clock::now();
      ++snap.version;
      event.state = snap.state;
    }
    cv.notify_all();
    if (listener) listener(event);
    return true;
  }

  void set_state(StreamState state, std::string message);
  // Ends the active request with an error. `drop` cuts the connection (the server cannot be
  // trusted after a protocol violation); otherwise an open stream is cancelled.
  void fail(FailureKind kind, std::string message, bool drop);
  void protocol_error(const std::string& what);  // fail(kProtocol), dropping the connection

  // ---- the request's state machine (stream_client_session.cpp) ----

  // Ends whatever request is active and starts request `gen`, unless it was superseded or
  // cancelled meanwhile.
  void start(std::uint64_t gen, StreamRequestOptions req);
  void end_active();    // cancels the open stream, if any; the connection stays
  void on_connected();  // the handshake finished: ask for the model info
  void ask_info();
  void open_stream();   // StreamRequest from active.next_band
  void complete();
  bool issued(std::uint32_t id) const { return conn && id >= 1 && id <= conn->last_issued; }
  void on_message(const std::string& bytes, bool text);
  void on_info(const v1::ModelInfo& info);
  void on_band(const v1::Band& band);
  void on_final_mesh(const v1::FinalMesh& message);
  void on_end(const v1::EndOfStream& end);
  bool wants_final_mesh() const { return active.req.final_mesh_bits.has_value() && !active.have_final_mesh; }
  void on_error(const v1::Error& error);

  // ---- the connection (stream_client_connection.cpp) ----

  void drop_connection();
  void connect();
  void handshake(const std::shared_ptr<Connection>& c);
  void connect_failed(const std::shared_ptr<Connection>& c, const std::string& step, beast::error_code ec);
  // The connection is gone (or never came up): reconnect when the request allows, else fail.
  void connection_lost(const std::string& why);
  void send(std::string bytes);  // queued; written in order, one at a time
  void send_cancel(std::uint32_t id);
  void write_next(const std::shared_ptr<Connection>& c);
  void read_loop(const std::shared_ptr<Connection>& c);
  // Ends the active request, closes the connection politely (bounded by a second), then stops
  // the io_context so that the network thread returns.
  void shut_down();
};

}  // namespace chihat::client
