#include "net/websocket_session.hpp"

#include <algorithm>
#include <utility>

#include <boost/asio/dispatch.hpp>
#include <boost/asio/post.hpp>
#include <spdlog/spdlog.h>

namespace chihat::server::detail {

namespace websocket = beast::websocket;
using Clock = std::chrono::steady_clock;

WebSocketSession::WebSocketSession(tcp::socket&& socket, NetContext& context, std::string peer)
    : ws_(std::move(socket)), context_(context), peer_(std::move(peer)), watchdog_(ws_.get_executor()) {
  Metrics& m = context_.service.metrics();
  m.connections_open.fetch_add(1);
  m.websocket_sessions_total.fetch_add(1);
  m.websocket_sessions_open.fetch_add(1);
}

WebSocketSession::~WebSocketSession() {
  abandon_streams();
  context_.sessions.remove(registry_id_);
  Metrics& m = context_.service.metrics();
  m.connections_open.fetch_sub(1);
  m.websocket_sessions_open.fetch_sub(1);
  const double seconds = std::chrono::duration<double>(Clock::now() - connected_).count();
  spdlog::info("{} websocket closed after {:.1f}s: {} stream(s), {} bytes sent", peer_, seconds, streams_opened_,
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
  open_ = true;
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
    self->abandon_streams();
    // Only the frame being written may finish; everything queued behind it is dropped, so the
    // close frame is not stuck behind megabytes of bands.
    while (self->queue_.size() > (self->writing_ ? 1u : 0u)) {
      self->queued_bytes_ -= self->queue_.back()->size();
      self->queue_.pop_back();
    }
    self->start_close(websocket::close_code::going_away, "server shutting down");
  });
}

void WebSocketSession::force_close() {
  net::post(ws_.get_executor(), [self = shared_from_this()] {
    self->closed_ = true;
    self->abandon_streams();
    beast::error_code ignored;
    beast::get_lowest_layer(self->ws_).socket().close(ignored);
    self->watchdog_.cancel();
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
    closed_ = true;
    abandon_streams();
    watchdog_.cancel();
    return fail(ec, "websocket read", peer_);
  }
  Metrics& metrics = context_.service.metrics();
  metrics.websocket_messages_received.fetch_add(1);
  if (!ws_.got_binary()) {
    buffer_.consume(buffer_.size());
    protocol_error("text frame: chihat.v1 frames are binary ClientMessages");
  } else {
    v1::ClientMessage message;
    const auto data = buffer_.data();
    const bool parsed = message.ParseFromArray(data.data(), static_cast<int>(data.size()));
    buffer_.consume(buffer_.size());
    if (!parsed) {
      protocol_error("frame is not a ClientMessage");
    } else if (message.kind_case() == v1::ClientMessage::KIND_NOT_SET) {
      protocol_error("empty ClientMessage");
    } else if (open_) {
      handle(message);
    }
  }
  if (closed_) return;
  do_read();
}

void WebSocketSession::protocol_error(const std::string& message) {
  context_.service.metrics().websocket_protocol_errors.fetch_add(1);
  send_error(v1::ERROR_CODE_PROTOCOL, message);
  if (++protocol_errors_ >= kMaxProtocolErrors) {
    spdlog::info("{} websocket: {} malformed frames, closing with 1008", peer_, protocol_errors_);
    abandon_streams();
    start_close(websocket::close_code::policy_error, "too many malformed frames");
  }
}

void WebSocketSession::handle(const v1::ClientMessage& message) {
  switch (message.kind_case()) {
    case v1::ClientMessage::kStreamRequest:
      return open_stream(message.stream_request());
    case v1::ClientMessage::kCancelStream:
      return cancel_stream(message.cancel_stream());
    case v1::ClientMessage::kUpdateStreamRange:
      return update_stream(message.update_stream_range());
    case v1::ClientMessage::kGetModelInfo:
      return model_info(message.get_model_info());
    case v1::ClientMessage::KIND_NOT_SET:
      return;
  }
}

void WebSocketSession::open_stream(const v1::StreamRequest& request) {
  Service& service = context_.service;
  const ServerLimits& limits = service.limits();
  const std::uint32_t id = request.stream_id();
  auto refuse = [&](v1::ErrorCode code, const std::string& message) {
    service.metrics().streams_refused.fetch_add(1);
    send_error(code, message, &id);
  };
  if (auto it = streams_.find(id); it != streams_.end()) {
    // The id's stream ends here with the Error, so "every stream ends with one EndOfStream or
    // one Error" still holds for a client that reused an open id.
    it->second.work->cancelled = true;
    erase_stream(it);
    return refuse(v1::ERROR_CODE_INVALID_ARGUMENT, "stream id " + std::to_string(id) + " is already open");
  }
  if (!service.ready()) return refuse(v1::ERROR_CODE_OVERLOADED, "server is shutting down");
  if (!service.rate_limiter().allow(peer_)) {
    service.metrics().rate_limited.fetch_add(1);
    return refuse(v1::ERROR_CODE_OVERLOADED, "too many requests from this address; slow down");
  }
  ModelPtr model = service.catalog().find(request.model_id());
  if (!model) return refuse(v1::ERROR_CODE_NOT_FOUND, "no model '" + request.model_id().substr(0, 64) + "'");
  if (request.first_band() > request.last_band()) {
    return refuse(v1::ERROR_CODE_INVALID_ARGUMENT, "first_band above last_band");
  }
  if (request.last_band() > static_cast<std::uint32_t>(limits.max_band)) {
    return refuse(v1::ERROR_CODE_LIMIT, "last_band " + std::to_string(request.last_band()) +
                                            " above this server's max_band " + std::to_string(limits.max_band));
  }
  auto encoding = wire::encoding_from_proto(request.encoding());
  if (!encoding) return refuse(v1::ERROR_CODE_INVALID_ARGUMENT, encoding.error().message);
  auto selection = wire::selection_from_proto(request.selection());
  if (!selection) return refuse(wire::to_proto(selection.error().code), selection.error().message);
  SelectionOptions selection_options;
  selection_options.max_indices = limits.max_selection_items;
  if (auto valid = validate(*selection, selection_options); !valid) {
    return refuse(wire::to_proto(valid.error().code), valid.error().message);
  }
  if (streams_.size() >= limits.max_streams_per_connection) {
    return refuse(v1::ERROR_CODE_OVERLOADED, "at most " + std::to_string(limits.max_streams_per_connection) +
                                                 " open streams per connection");
  }
  if (!service.try_open_stream()) {
    return refuse(v1::ERROR_CODE_OVERLOADED, "server at its limit of " + std::to_string(limits.max_streams) +
                                                 " open streams; retry later");
  }
  Stream stream;
  stream.work = std::make_shared<StreamWork>();
  stream.work->model = model;
  stream.work->selection = std::move(*selection);
  stream.work->encoding = *encoding;
  stream.next_band = static_cast<int>(request.first_band());
  stream.last_band = static_cast<int>(request.last_band());
  const std::uint64_t client_rate = request.max_bytes_per_second();
  const std::uint64_t server_rate = limits.max_stream_bytes_per_second;
  stream.bytes_per_second = client_rate == 0 ? server_rate : server_rate == 0 ? client_rate : std::min(client_rate, server_rate);
  stream.opened = Clock::now();
  stream.next_send = stream.opened;
  stream.rate_timer = std::make_unique<net::steady_timer>(ws_.get_executor());
  streams_.emplace(id, std::move(stream));
  ++streams_opened_;
  spdlog::info("{} stream {} open: model {} bands {}..{} {}{}", peer_, id, model->id, request.first_band(),
               request.last_band(), to_string(*encoding), request.has_selection() ? " (selection)" : "");
  v1::ServerMessage info;
  fill_model_info(*model, limits.max_band, *info.mutable_model_info());
  send(std::make_shared<const std::string>(info.SerializeAsString()), true);
  schedule(id);
}

void WebSocketSession::cancel_stream(const v1::CancelStream& request) {
  if (!streams_.count(request.stream_id())) {
    // No stream_id in the Error: the id is not open (it may have just ended), and an Error
    // carrying it would look like a second end of that stream.
    return send_error(v1::ERROR_CODE_NOT_FOUND, "cancel: stream " + std::to_string(request.stream_id()) + " is not open");
  }
  context_.service.metrics().streams_cancelled.fetch_add(1);
  finish_stream(request.stream_id(), true);
}

void WebSocketSession::update_stream(const v1::UpdateStreamRange& request) {
  auto it = streams_.find(request.stream_id());
  if (it == streams_.end()) {
    return send_error(v1::ERROR_CODE_NOT_FOUND, "update: stream " + std::to_string(request.stream_id()) + " is not open");
  }
  const int max_band = context_.service.limits().max_band;
  if (request.last_band() > static_cast<std::uint32_t>(max_band)) {
    // The stream goes on unchanged, so the Error does not carry its id.
    return send_error(v1::ERROR_CODE_LIMIT, "update of stream " + std::to_string(request.stream_id()) + ": last_band " +
                                                std::to_string(request.last_band()) + " above max_band " +
                                                std::to_string(max_band));
  }
  Stream& stream = it->second;
  stream.last_band = static_cast<int>(request.last_band());
  if (request.has_max_bytes_per_second()) {
    const std::uint64_t server_rate = context_.service.limits().max_stream_bytes_per_second;
    const std::uint64_t client_rate = request.max_bytes_per_second();
    stream.bytes_per_second =
        client_rate == 0 ? server_rate : server_rate == 0 ? client_rate : std::min(client_rate, server_rate);
  }
  if (stream.last_band < stream.next_band) return finish_stream(request.stream_id(), false);
  schedule(request.stream_id());
}

void WebSocketSession::model_info(const v1::GetModelInfo& request) {
  ModelPtr model = context_.service.catalog().find(request.model_id());
  if (!model) return send_error(v1::ERROR_CODE_NOT_FOUND, "no model '" + request.model_id().substr(0, 64) + "'");
  v1::ServerMessage info;
  fill_model_info(*model, context_.service.limits().max_band, *info.mutable_model_info());
  send(std::make_shared<const std::string>(info.SerializeAsString()), true);
}

void WebSocketSession::schedule(std::uint32_t id) {
  auto it = streams_.find(id);
  if (it == streams_.end() || closed_ || close_pending_) return;
  Stream& stream = it->second;
  if (stream.computing || stream.next_band > stream.last_band) return;
  if (queued_bytes_ >= context_.service.limits().send_queue_bytes) {
    stream.waiting_for_queue = true;
    return;
  }
  stream.waiting_for_queue = false;
  const auto now = Clock::now();
  if (stream.bytes_per_second > 0 && now < stream.next_send) {
    stream.computing = true;  // the timer holds the stream's turn
    stream.rate_timer->expires_at(stream.next_send);
    stream.rate_timer->async_wait([weak = weak_from_this(), id, work = stream.work](beast::error_code ec) {
      auto self = weak.lock();
      if (!self || ec || work->cancelled) return;
      auto found = self->streams_.find(id);
      if (found == self->streams_.end() || found->second.work != work) return;
      found->second.computing = false;
      self->schedule(id);
    });
    return;
  }
  start_job(id, stream);
}

void WebSocketSession::start_job(std::uint32_t id, Stream& stream) {
  stream.computing = true;
  const int band = stream.next_band;
  Service& service = context_.service;
  const bool queued = service.pool().submit([weak = weak_from_this(), executor = ws_.get_executor(), &service, id,
                                             work = stream.work, band] {
    if (work->cancelled) return;
    auto result = [&]() -> Result<BandReady> {
      if (!work->resolved) {
        auto resolved = resolve_selection(*work->model, work->selection, service.limits().max_selection_items);
        if (!resolved) return resolved.error();
        work->resolved.emplace(std::move(*resolved));
      }
      auto values = service.band(*work->model, work->resolved->source, band);
      if (!values) return values.error();
      // Encoding and serializing here keeps the network threads to moving bytes.
      v1::ServerMessage message;
      auto filled = wire::fill_band(**values, work->encoding, work->model->id, work->resolved->wire_selection_hash, id,
                              *message.mutable_band());
      if (!filled) return filled.error();
      BandReady ready;
      ready.payload_bytes = message.band().payload().size();
      ready.message = std::make_shared<const std::string>(message.SerializeAsString());
      return ready;
    }();
    net::post(executor, [weak, id, work, band, result = std::move(result)]() mutable {
      if (auto self = weak.lock()) self->on_band(id, work, band, std::move(result));
    });
  });
  if (!queued) fail_stream(id, v1::ERROR_CODE_OVERLOADED, "server is shutting down");
}

void WebSocketSession::on_band(std::uint32_t id, const std::shared_ptr<StreamWork>& work, int band,
                               Result<BandReady> ready) {
  auto it = streams_.find(id);
  // Cancelled, lowered below this band, or the id reused by a newer stream: drop the result.
  if (it == streams_.end() || it->second.work != work || closed_ || close_pending_) return;
  Stream& stream = it->second;
  stream.computing = false;
  if (!ready) {
    const Error& e = ready.error();
    return fail_stream(id, wire::to_proto(e.code), e.message);
  }
  if (band != stream.next_band) return schedule(id);
  const auto now = Clock::now();
  Metrics& metrics = context_.service.metrics();
  metrics.bands_sent.fetch_add(1);
  metrics.band_payload_bytes.fetch_add(ready->payload_bytes);
  if (stream.bands_sent == 0) {
    spdlog::debug("{} stream {}: first band {} after {:.1f} ms", peer_, id, band,
                  std::chrono::duration<double, std::milli>(now - stream.opened).count());
  }
  ++stream.bands_sent;
  stream.payload_bytes += ready->payload_bytes;
  ++stream.next_band;
  if (stream.bytes_per_second > 0) {
    const auto spacing = std::chrono::duration<double>(static_cast<double>(ready->payload_bytes) /
                                                       static_cast<double>(stream.bytes_per_second));
    stream.next_send = std::max(stream.next_send, now) + std::chrono::duration_cast<Clock::duration>(spacing);
  }
  send(std::move(ready->message), false);
  if (stream.next_band > stream.last_band) return finish_stream(id, false);
  schedule(id);
}

void WebSocketSession::finish_stream(std::uint32_t id, bool cancelled) {
  auto it = streams_.find(id);
  if (it == streams_.end()) return;
  Stream& stream = it->second;
  stream.work->cancelled = true;
  v1::ServerMessage message;
  auto* end = message.mutable_end_of_stream();
  end->set_stream_id(id);
  end->set_bands_sent(stream.bands_sent);
  end->set_bytes_sent(stream.payload_bytes);
  end->set_cancelled(cancelled);
  spdlog::info("{} stream {} {}: {} band(s), {} payload bytes in {:.3f}s", peer_, id,
               cancelled ? "cancelled" : "done", stream.bands_sent, stream.payload_bytes,
               std::chrono::duration<double>(Clock::now() - stream.opened).count());
  erase_stream(it);
  send(std::make_shared<const std::string>(message.SerializeAsString()), true);
}

void WebSocketSession::fail_stream(std::uint32_t id, v1::ErrorCode code, const std::string& message) {
  auto it = streams_.find(id);
  if (it == streams_.end()) return;
  it->second.work->cancelled = true;
  spdlog::info("{} stream {} failed: {}", peer_, id, message);
  erase_stream(it);
  send_error(code, message, &id);
}

void WebSocketSession::erase_stream(std::map<std::uint32_t, Stream>::iterator it) {
  if (it->second.rate_timer) it->second.rate_timer->cancel();
  streams_.erase(it);
  context_.service.close_stream();
}

void WebSocketSession::abandon_streams() {
  for (auto& [id, stream] : streams_) {
    stream.work->cancelled = true;
    if (stream.rate_timer) stream.rate_timer->cancel();
    context_.service.close_stream();
  }
  streams_.clear();
}

void WebSocketSession::send_error(v1::ErrorCode code, const std::string& message, const std::uint32_t* stream_id) {
  send(std::make_shared<const std::string>(wire::serialized_error(code, message, stream_id)), true);
}

void WebSocketSession::send(std::shared_ptr<const std::string> bytes, bool control) {
  if (closed_ || close_pending_) return;
  const std::size_t limit = context_.service.limits().send_queue_bytes;
  // Bands are only produced below the bound; replies to the client's own messages are not, so
  // a client that sends requests without reading would grow the queue without this cap.
  if (control && queued_bytes_ + bytes->size() > 2 * limit) return drop("send queue over its bound");
  queued_bytes_ += bytes->size();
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
    closed_ = true;
    abandon_streams();
    watchdog_.cancel();
    return fail(ec, "websocket write", peer_);
  }
  bytes_sent_ += bytes;
  context_.service.metrics().websocket_sent_bytes.fetch_add(bytes);
  queued_bytes_ -= queue_.front()->size();
  queue_.pop_front();
  if (close_pending_) {
    close_pending_ = false;
    queue_.clear();
    queued_bytes_ = 0;
    return start_close(pending_close_code_, pending_close_reason_);
  }
  if (!queue_.empty()) do_write();
  resume_waiting_streams();
}

void WebSocketSession::resume_waiting_streams() {
  if (queued_bytes_ >= context_.service.limits().send_queue_bytes) return;
  std::vector<std::uint32_t> waiting;
  for (const auto& [id, stream] : streams_) {
    if (stream.waiting_for_queue) waiting.push_back(id);
  }
  for (std::uint32_t id : waiting) schedule(id);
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
  open_ = false;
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
      return self->drop("no write progress within send_stall_timeout");
    }
    self->arm_watchdog();
  });
}

void WebSocketSession::drop(const char* why) {
  if (closed_) return;
  context_.service.metrics().clients_dropped.fetch_add(1);
  spdlog::warn("{} websocket dropped: {} ({} bytes queued, {} stream(s))", peer_, why, queued_bytes_, streams_.size());
  closed_ = true;
  abandon_streams();
  watchdog_.cancel();
  beast::error_code ignored;
  beast::get_lowest_layer(ws_).socket().close(ignored);
}

}  // namespace chihat::server::detail
