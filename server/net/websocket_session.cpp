#include "net/websocket_session.hpp"

#include <utility>
#include <variant>

#include <boost/asio/dispatch.hpp>
#include <boost/asio/post.hpp>
#include <spdlog/spdlog.h>

namespace chihat::server::detail {

namespace websocket = beast::websocket;
using Clock = std::chrono::steady_clock;

namespace {

// std::visit over the actions with one lambda per kind.
template <class... F>
struct Overloaded : F... {
  using F::operator()...;
};
template <class... F>
Overloaded(F...) -> Overloaded<F...>;

}  // namespace

WebSocketSession::WebSocketSession(tcp::socket&& socket, NetContext& context, std::string peer, ConnectionSlot slot)
    : ws_(std::move(socket)),
      context_(context),
      peer_(std::move(peer)),
      slot_(std::move(slot)),
      protocol_(context.service, peer_),
      watchdog_(ws_.get_executor()) {
  Metrics& m = context_.service.metrics();
  m.connections_open.fetch_add(1);
  m.websocket_sessions_total.fetch_add(1);
  m.websocket_sessions_open.fetch_add(1);
}

WebSocketSession::~WebSocketSession() {
  protocol_.transport_closed();
  context_.sessions.remove(registry_id_);
  Metrics& m = context_.service.metrics();
  m.connections_open.fetch_sub(1);
  m.websocket_sessions_open.fetch_sub(1);
  const double seconds = std::chrono::duration<double>(Clock::now() - connected_).count();
  spdlog::info("{} websocket closed after {:.1f}s: {} stream(s), {} bytes sent", peer_, seconds, protocol_.streams_opened(),
               bytes_sent_);
}

void WebSocketSession::run(Request request) {
  registry_id_ = context_.sessions.add(weak_from_this());
  connected_ = Clock::now();
  const ServerLimits& limits = context_.service.limits();
  websocket::stream_base::timeout timeout = websocket::stream_base::timeout::suggested(beast::role_type::server);
  timeout.idle_timeout = limits.websocket_idle_timeout;
  ws_.set_option(timeout);
  ws_.set_option(websocket::stream_base::decorator([name = context_.service.options().server_name](
                                                       websocket::response_type& response) {
    response.set(http::field::server, name);
    response.set(http::field::sec_websocket_protocol, kSubprotocol);
  }));
  ws_.read_message_max(limits.max_client_message_bytes);
  // One frame per message: the messages are already bounded (a band) and clients read whole
  // messages anyway; fragmenting would only add headers.
  ws_.auto_fragment(false);
  ws_.binary(true);
  net::dispatch(ws_.get_executor(), [self = shared_from_this(), request = std::move(request)]() mutable {
    self->ws_.async_accept(request, beast::bind_front_handler(&WebSocketSession::on_accept, self));
  });
}

void WebSocketSession::on_accept(beast::error_code ec) {
  if (ec) return fail(ec, "websocket accept", peer_);
  accepted_ = true;
  spdlog::info("{} websocket open (chihat.v1)", peer_);
  if (context_.shutting_down) return shutdown();
  arm_watchdog();
  do_read();
}

void WebSocketSession::shutdown() {
  net::post(ws_.get_executor(), [self = shared_from_this()] {
    // Before the handshake completes no close frame may be sent; on_accept sees the shutdown
    // flag and comes back here.
    if (!self->accepted_ || self->closed_ || self->close_pending_) return;
    // Only the frame being written may finish; everything queued behind it is dropped, so the
    // close frame is not stuck behind megabytes of bands.
    std::size_t discarded = 0;
    while (self->queue_.size() > (self->writing_ ? 1u : 0u)) {
      discarded += self->queue_.back()->size();
      self->queue_.pop_back();
    }
    self->protocol_.frames_discarded(discarded);
    self->perform(self->protocol_.shutdown());
  });
}

void WebSocketSession::force_close() {
  net::post(ws_.get_executor(), [self = shared_from_this()] {
    self->cut();
    beast::error_code ignored;
    beast::get_lowest_layer(self->ws_).socket().close(ignored);
  });
}

void WebSocketSession::do_read() {
  ws_.async_read(buffer_, beast::bind_front_handler(&WebSocketSession::on_read, shared_from_this()));
}

void WebSocketSession::on_read(beast::error_code ec, std::size_t /*bytes*/) {
  if (ec) {
    if (ec == websocket::error::message_too_big) {
      context_.service.metrics().websocket_protocol_errors.fetch_add(1);
      spdlog::info("{} websocket message over {} bytes: closed with 1009", peer_,
                   context_.service.limits().max_client_message_bytes);
    }
    cut();
    return fail(ec, "websocket read", peer_);
  }
  const auto data = buffer_.data();
  StreamActions actions = protocol_.frame_received(
      std::string_view(static_cast<const char*>(data.data()), data.size()), ws_.got_binary());
  buffer_.consume(buffer_.size());
  perform(std::move(actions));
  if (closed_) return;
  do_read();
}

void WebSocketSession::perform(StreamActions actions) {
  for (StreamAction& action : actions) {
    std::visit(Overloaded{
                   [&](stream_action::Send& a) { send(std::move(a.bytes)); },
                   [&](stream_action::Submit& a) { submit(std::move(a.job)); },
                   [&](stream_action::ArmTimer& a) { arm_timer(a); },
                   [&](stream_action::CancelTimer& a) { rate_timers_.erase(a.stream_id); },
                   [&](stream_action::Close& a) { start_close(static_cast<websocket::close_code>(a.code), a.reason); },
                   [&](stream_action::Drop&) { drop(); },
               },
               action);
  }
}

// A band job goes to the store lane first (a stored band never waits behind computations), then,
// when the band must be computed, to the computation queue under the peer's address: the pool
// serves waiting addresses round-robin. No share cap there: a stream has one job at a time, and
// streams are capped per address already.
void WebSocketSession::submit(BandJob job) {
  ComputePool& pool = context_.service.pool();
  // Back to this strand: the band (or its error), or nullopt when the pool refused the job.
  auto report = [weak = weak_from_this(), executor = ws_.get_executor()](BandJob done,
                                                                        std::optional<Result<BandReady>> result) {
    net::post(executor, [weak, done = std::move(done), result = std::move(result)]() mutable {
      auto self = weak.lock();
      if (!self) return;
      self->perform(result ? self->protocol_.band_computed(done, std::move(*result)) : self->protocol_.job_refused(done));
    });
  };
  const bool queued = pool.submit_store([&pool, peer = peer_, job, report] {
    if (auto stored = job.run_if_stored()) return report(job, std::move(*stored));
    const bool computing = static_cast<bool>(pool.submit(
        [job, report] {
          // nullopt: the stream ended before the job started, nothing to report.
          if (auto result = job.run()) report(job, std::move(*result));
        },
        peer));
    if (!computing) report(job, std::nullopt);  // the pool stopped meanwhile
  });
  if (!queued) perform(protocol_.job_refused(job));
}

// One timer per rate-limited stream; destroying it (CancelTimer) cancels its wait.
void WebSocketSession::arm_timer(const stream_action::ArmTimer& arm) {
  auto& timer = rate_timers_[arm.stream.id];
  if (!timer) timer = std::make_unique<net::steady_timer>(ws_.get_executor());
  timer->expires_at(arm.deadline);
  timer->async_wait([weak = weak_from_this(), stream = arm.stream](beast::error_code ec) {
    auto self = weak.lock();
    if (!self || ec) return;
    self->perform(self->protocol_.timer_fired(stream));
  });
}

void WebSocketSession::send(std::shared_ptr<const std::string> bytes) {
  if (closed_ || close_pending_) return;
  queue_.push_back(std::move(bytes));
  if (!writing_) do_write();
}

void WebSocketSession::do_write() {
  writing_ = true;
  write_started_ = Clock::now();
  ws_.async_write(net::buffer(*queue_.front()), beast::bind_front_handler(&WebSocketSession::on_write, shared_from_this()));
}

void WebSocketSession::on_write(beast::error_code ec, std::size_t bytes) {
  writing_ = false;
  if (ec) {
    cut();
    return fail(ec, "websocket write", peer_);
  }
  bytes_sent_ += bytes;
  context_.service.metrics().websocket_sent_bytes.fetch_add(bytes);
  const std::size_t written = queue_.front()->size();
  queue_.pop_front();
  StreamActions resumed = protocol_.frame_written(written);
  if (close_pending_) {
    close_pending_ = false;
    std::size_t discarded = 0;
    for (const auto& frame : queue_) discarded += frame->size();
    protocol_.frames_discarded(discarded);
    queue_.clear();
    return start_close(pending_close_code_, pending_close_reason_);
  }
  if (!queue_.empty()) do_write();
  perform(std::move(resumed));
}

void WebSocketSession::start_close(websocket::close_code code, const char* reason) {
  if (closed_) return;
  if (writing_) {
    // One write at a time: the close frame follows the frame in flight.
    close_pending_ = true;
    pending_close_code_ = code;
    pending_close_reason_ = reason;
    return;
  }
  closed_ = true;
  watchdog_.cancel();
  ws_.async_close(websocket::close_reason(code, reason), [self = shared_from_this()](beast::error_code ec) {
    if (ec) fail(ec, "websocket close", self->peer_);
    // The read loop ends when the client's close frame (or the close timeout) arrives.
  });
}

void WebSocketSession::arm_watchdog() {
  watchdog_.expires_after(kWatchdogPeriod);
  watchdog_.async_wait([weak = weak_from_this()](beast::error_code ec) {
    auto self = weak.lock();
    if (!self || ec || self->closed_) return;
    if (self->writing_ && Clock::now() - self->write_started_ > self->context_.service.limits().send_stall_timeout) {
      return self->perform(self->protocol_.send_stalled());
    }
    self->arm_watchdog();
  });
}

// The socket is unusable (an I/O error, a forced close): nothing is sent any more.
void WebSocketSession::cut() {
  closed_ = true;
  protocol_.transport_closed();
  rate_timers_.clear();
  watchdog_.cancel();
}

// The protocol asked for it (and has logged and counted it): cut the socket now.
void WebSocketSession::drop() {
  if (closed_) return;
  cut();
  beast::error_code ignored;
  beast::get_lowest_layer(ws_).socket().close(ignored);
}

}  // namespace chihat::server::detail
