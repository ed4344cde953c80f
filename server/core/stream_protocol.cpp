#include "core/stream_protocol.hpp"

#include <algorithm>
#include <atomic>
#include <cstdio>
#include <utility>

#include "chihat/wire/wire.hpp"
#include "core/model_wire.hpp"

namespace chihat::server {

// `resolved` is touched only by the jobs, which run one at a time per stream; `cancelled` tells
// a queued job that its stream has ended.
struct StreamWork {
  ModelPtr model;
  Selection selection;
  BandEncoding encoding = kDefaultBandEncoding;
  std::atomic<bool> cancelled{false};
  double fill_tolerance = 0;  // Service::fill_tolerance of the request
  int final_mesh_bits = 0;    // StreamRequest.final_mesh_position_bits, when final_mesh is asked
  std::optional<ResolvedSource> resolved;
  // The plan of the bands still to come (Service::plan), made by the first job and again when
  // the stream's range grows past it (UpdateStreamRange).
  std::optional<BandPlan> plan;
};

// The stream's selection on the model, resolved by its first job (either pass).
Result<bool> BandJob::resolve() const {
  if (work->resolved) return true;
  auto resolved = resolve_selection(*work->model, work->selection, service->limits().max_selection_items);
  if (!resolved) return resolved.error();
  work->resolved.emplace(std::move(*resolved));
  work->resolved->source.fill_tolerance = work->fill_tolerance;
  return true;
}

std::optional<Result<BandReady>> BandJob::run() const {
  if (work->cancelled) return std::nullopt;
  if (auto resolved = resolve(); !resolved) return Result<BandReady>(resolved.error());
  if (final_mesh) {
    auto mesh = service->final_mesh(*work->model, work->resolved->source, work->final_mesh_bits);
    if (!mesh) return Result<BandReady>(mesh.error());
    return final_message(*mesh);
  }
  if (!work->plan || !work->plan->step_for(band) || !work->plan->step_for(last_band)) {
    auto plan = service->plan(*work->model, work->resolved->source, band, std::max(band, last_band));
    if (!plan) return Result<BandReady>(plan.error());
    work->plan.emplace(std::move(*plan));
  }
  auto values = service->band(*work->model, work->resolved->source, band, work->plan->step_for(band));
  if (!values) return Result<BandReady>(values.error());
  return encoded(*values);
}

std::optional<Result<BandReady>> BandJob::run_if_stored() const {
  if (work->cancelled) return std::nullopt;
  if (auto resolved = resolve(); !resolved) return Result<BandReady>(resolved.error());
  if (final_mesh) {
    FinalMeshPtr kept = service->stored_final_mesh(work->resolved->source, work->final_mesh_bits);
    if (!kept) return std::nullopt;
    return final_message(kept);
  }
  BandPtr stored = service->stored_band(*work->model, work->resolved->source, band);
  if (!stored) return std::nullopt;
  return encoded(stored);
}

// Encoding and serializing on the job's thread keeps the network threads to moving bytes.
Result<BandReady> BandJob::encoded(const BandPtr& values) const {
  v1::ServerMessage message;
  auto filled = wire::fill_band(*values, work->encoding, work->model->id, work->resolved->wire_selection_hash, stream.id,
                                *message.mutable_band());
  if (!filled) return filled.error();
  BandReady ready;
  ready.payload_bytes = message.band().payload().size();
  ready.message = std::make_shared<const std::string>(message.SerializeAsString());
  return ready;
}

Result<BandReady> BandJob::final_message(const FinalMeshPtr& mesh) const {
  v1::ServerMessage message;
  wire::fill_final_mesh(*mesh, work->model->id, work->resolved->wire_selection_hash, stream.id,
                        *message.mutable_final_mesh());
  BandReady ready;
  ready.payload_bytes = mesh->draco.size();
  ready.message = std::make_shared<const std::string>(message.SerializeAsString());
  return ready;
}

namespace {

std::shared_ptr<const std::string> serialized(const v1::ServerMessage& message) {
  return std::make_shared<const std::string>(message.SerializeAsString());
}

std::string stream_final_mesh_text(std::optional<int> bits) {
  if (!bits) return {};
  return *bits == 0 ? " + final mesh (lossless)" : " + final mesh (" + std::to_string(*bits) + " bits)";
}

// The log's note of a looser fill tolerance (0, the server's own, says nothing).
std::string stream_tolerance_text(double tolerance) {
  if (!(tolerance > 0)) return {};
  char text[48];
  std::snprintf(text, sizeof text, " tolerance %.3g", tolerance);
  return text;
}

// A stream's rate: the next message may leave once `bytes` are paid for at `bytes_per_second`
// (0: no limit) after the later of now and the previous message's time.
void pace(StreamProtocol::Clock::time_point& next_send, std::uint64_t bytes_per_second, std::size_t bytes,
          StreamProtocol::Clock::time_point now) {
  if (bytes_per_second == 0) return;
  const auto cost = std::chrono::duration<double>(static_cast<double>(bytes) / static_cast<double>(bytes_per_second));
  next_send = std::max(next_send, now) + std::chrono::duration_cast<StreamProtocol::Clock::duration>(cost);
}

double seconds_between(StreamProtocol::Clock::time_point from, StreamProtocol::Clock::time_point to) {
  return std::chrono::duration<double>(to - from).count();
}

}  // namespace

StreamProtocol::StreamProtocol(Service& service, std::string peer, std::function<Clock::time_point()> now)
    : service_(service), peer_(std::move(peer)), now_(std::move(now)) {}

StreamProtocol::~StreamProtocol() { abandon(nullptr); }

// Once finished, frames are still counted but not acted on. (Before StreamProtocol, a frame read
// while the close frame waited behind a write could still open a stream, which nothing was sent
// for; now it opens none.)
StreamActions StreamProtocol::frame_received(std::string_view data, bool binary) {
  StreamActions out;
  service_.metrics().websocket_messages_received.fetch_add(1);
  if (!binary) {
    protocol_error("text frame: chihat.v1 frames are binary ClientMessages", out);
    return out;
  }
  v1::ClientMessage message;
  if (!message.ParseFromArray(data.data(), static_cast<int>(data.size()))) {
    protocol_error("frame is not a ClientMessage", out);
  } else if (message.kind_case() == v1::ClientMessage::KIND_NOT_SET) {
    protocol_error("empty ClientMessage", out);
  } else if (!finished()) {
    handle(message, out);
  }
  return out;
}

void StreamProtocol::protocol_error(const std::string& message, StreamActions& out) {
  // Counted even once finished: the metric is about what the client sends.
  service_.metrics().websocket_protocol_errors.fetch_add(1);
  if (finished()) return;
  send_error(v1::ERROR_CODE_PROTOCOL, message, nullptr, out);
  if (++protocol_errors_ >= kMaxProtocolErrors) {
    log(LogLevel::kInfo, peer_ + " websocket: " + std::to_string(protocol_errors_) + " malformed frames, closing with 1008");
    abandon(&out);
    close(CloseCode::kPolicyViolation, "too many malformed frames", out);
  }
}

void StreamProtocol::handle(const v1::ClientMessage& message, StreamActions& out) {
  switch (message.kind_case()) {
    case v1::ClientMessage::kStreamRequest:
      return open_stream(message.stream_request(), out);
    case v1::ClientMessage::kCancelStream:
      return cancel_stream(message.cancel_stream(), out);
    case v1::ClientMessage::kUpdateStreamRange:
      return update_stream(message.update_stream_range(), out);
    case v1::ClientMessage::kGetModelInfo:
      return model_info(message.get_model_info(), out);
    case v1::ClientMessage::KIND_NOT_SET:
      return;
  }
}

std::uint64_t StreamProtocol::stream_rate(std::uint64_t client_rate) const {
  const std::uint64_t server_rate = service_.limits().max_stream_bytes_per_second;
  if (client_rate == 0) return server_rate;
  return server_rate == 0 ? client_rate : std::min(client_rate, server_rate);
}

// The checks run in this order (the refusals of docs/server.md, "WebSocket"); the first that
// fails answers.
void StreamProtocol::open_stream(const v1::StreamRequest& request, StreamActions& out) {
  const ServerLimits& limits = service_.limits();
  const std::uint32_t id = request.stream_id();
  auto refuse = [&](v1::ErrorCode code, const std::string& message) {
    service_.metrics().streams_refused.fetch_add(1);
    send_error(code, message, &id, out);
  };
  if (auto it = streams_.find(id); it != streams_.end()) {
    // The id's stream ends here with the Error, so "every stream ends with one EndOfStream or
    // one Error" still holds for a client that reused an open id.
    it->second.work->cancelled = true;
    erase_stream(it, out);
    return refuse(v1::ERROR_CODE_INVALID_ARGUMENT, "stream id " + std::to_string(id) + " is already open");
  }
  if (!service_.ready()) return refuse(v1::ERROR_CODE_OVERLOADED, "server is shutting down");
  if (!service_.rate_limiter().allow(peer_)) {
    service_.metrics().rate_limited.fetch_add(1);
    return refuse(v1::ERROR_CODE_OVERLOADED, "too many requests from this address; slow down");
  }
  ModelPtr model = service_.catalog().find(request.model_id());
  if (!model) return refuse(v1::ERROR_CODE_NOT_FOUND, "no model '" + request.model_id().substr(0, 64) + "'");
  if (request.first_band() > request.last_band()) {
    return refuse(v1::ERROR_CODE_INVALID_ARGUMENT, "first_band above last_band");
  }
  if (request.last_band() > static_cast<std::uint64_t>(limits.max_band)) {
    return refuse(v1::ERROR_CODE_LIMIT, "last_band " + std::to_string(request.last_band()) +
                                            " above this server's max_band " + std::to_string(limits.max_band));
  }
  auto encoding = wire::encoding_from_proto(request.encoding());
  if (!encoding) return refuse(v1::ERROR_CODE_INVALID_ARGUMENT, encoding.error().message);
  auto tolerance = service_.fill_tolerance(request.tolerance());
  if (!tolerance) return refuse(v1::ERROR_CODE_INVALID_ARGUMENT, tolerance.error().message);
  auto final_mesh = wire::final_mesh_request(request);
  if (!final_mesh) return refuse(v1::ERROR_CODE_INVALID_ARGUMENT, final_mesh.error().message);
  // The model's count bounds a selection's: refused before any band rather than after the last.
  if (*final_mesh && model->stats.triangles > limits.max_final_mesh_triangles) {
    return refuse(v1::ERROR_CODE_LIMIT, "final mesh of model '" + model->id + "': " +
                                            std::to_string(model->stats.triangles) +
                                            " triangles, over this server's max_final_mesh_triangles " +
                                            std::to_string(limits.max_final_mesh_triangles));
  }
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
  switch (service_.try_open_stream(peer_)) {
    case AddressShares::Admit::kYes:
      break;
    case AddressShares::Admit::kTotalFull:
      return refuse(v1::ERROR_CODE_OVERLOADED, "server at its limit of " + std::to_string(limits.max_streams) +
                                                   " open streams; retry later");
    case AddressShares::Admit::kAddressFull:
      return refuse(v1::ERROR_CODE_OVERLOADED, "at most " + std::to_string(limits.max_streams_per_address) +
                                                   " open streams per client address");
  }
  Stream stream;
  stream.serial = next_serial_++;
  stream.work = std::make_shared<StreamWork>();
  stream.work->model = model;
  stream.work->selection = std::move(*selection);
  stream.work->encoding = *encoding;
  stream.work->fill_tolerance = *tolerance;
  stream.work->final_mesh_bits = final_mesh->value_or(0);
  stream.final_mesh = final_mesh->has_value();
  stream.next_band = static_cast<int>(request.first_band());
  stream.last_band = static_cast<int>(request.last_band());
  stream.bytes_per_second = stream_rate(request.max_bytes_per_second());
  stream.opened = now_();
  stream.next_send = stream.opened;
  streams_.emplace(id, std::move(stream));
  ++streams_opened_;
  log(LogLevel::kInfo, peer_ + " stream " + std::to_string(id) + " open: model " + model->id + " bands " +
                           std::to_string(request.first_band()) + ".." + std::to_string(request.last_band()) + " " +
                           to_string(*encoding) + (request.has_selection() ? " (selection)" : "") +
                           (stream_final_mesh_text(*final_mesh)) + stream_tolerance_text(*tolerance));
  v1::ServerMessage info;
  fill_model_info(*model, limits.max_band, *info.mutable_model_info());
  send(serialized(info), true, out);
  schedule(id, out);
}

void StreamProtocol::cancel_stream(const v1::CancelStream& request, StreamActions& out) {
  if (!streams_.count(request.stream_id())) {
    // No stream_id in the Error: the id is not open (it may have just ended), and an Error
    // carrying it would look like a second end of that stream.
    return send_error(v1::ERROR_CODE_NOT_FOUND, "cancel: stream " + std::to_string(request.stream_id()) + " is not open",
                      nullptr, out);
  }
  service_.metrics().streams_cancelled.fetch_add(1);
  finish_stream(request.stream_id(), true, out);
}

void StreamProtocol::update_stream(const v1::UpdateStreamRange& request, StreamActions& out) {
  auto it = streams_.find(request.stream_id());
  if (it == streams_.end()) {
    return send_error(v1::ERROR_CODE_NOT_FOUND, "update: stream " + std::to_string(request.stream_id()) + " is not open",
                      nullptr, out);
  }
  const int max_band = service_.limits().max_band;
  if (request.last_band() > static_cast<std::uint64_t>(max_band)) {
    // The stream goes on unchanged, so the Error does not carry its id.
    return send_error(v1::ERROR_CODE_LIMIT, "update of stream " + std::to_string(request.stream_id()) + ": last_band " +
                                                std::to_string(request.last_band()) + " above max_band " +
                                                std::to_string(max_band),
                      nullptr, out);
  }
  Stream& stream = it->second;
  const int previous_last = stream.last_band;
  stream.last_band = static_cast<int>(request.last_band());
  if (request.has_max_bytes_per_second()) stream.bytes_per_second = stream_rate(request.max_bytes_per_second());
  // Below the next band ends the stream now, without a final mesh; an unchanged last band while
  // the final mesh is on its way (every band sent) is no lowering and keeps it coming.
  const bool unchanged_final = stream.final_mesh && stream.last_band == previous_last;
  if (stream.last_band < stream.next_band && !unchanged_final) return finish_stream(request.stream_id(), false, out);
  schedule(request.stream_id(), out);
}

void StreamProtocol::model_info(const v1::GetModelInfo& request, StreamActions& out) {
  ModelPtr model = service_.catalog().find(request.model_id());
  if (!model) {
    return send_error(v1::ERROR_CODE_NOT_FOUND, "no model '" + request.model_id().substr(0, 64) + "'", nullptr, out);
  }
  v1::ServerMessage info;
  fill_model_info(*model, service_.limits().max_band, *info.mutable_model_info());
  send(serialized(info), true, out);
}

void StreamProtocol::schedule(std::uint32_t id, StreamActions& out) {
  auto it = streams_.find(id);
  if (it == streams_.end() || finished()) return;
  Stream& stream = it->second;
  const bool bands_done = stream.next_band > stream.last_band;  // the final mesh's turn, if asked
  if (stream.computing || (bands_done && !stream.final_mesh)) return;
  if (queued_bytes_ >= service_.limits().send_queue_bytes) {
    stream.waiting_for_queue = true;
    return;
  }
  stream.waiting_for_queue = false;
  stream.computing = true;  // the job, or until then the rate timer, holds the stream's turn
  if (stream.bytes_per_second > 0 && now_() < stream.next_send) {
    out.emplace_back(stream_action::ArmTimer{StreamRef{id, stream.serial}, stream.next_send});
    return;
  }
  if (bands_done && stream.final_message) return send_final_mesh(id, out);
  // The final mesh's job carries the last band as its band (the one it follows).
  out.emplace_back(stream_action::Submit{BandJob{StreamRef{id, stream.serial}, bands_done ? stream.last_band : stream.next_band,
                                                 stream.last_band, stream.work, &service_, bands_done}});
}

// The final mesh leaves once its own bytes are paid for at the stream's rate (after the last
// band's spacing), so a large mesh does not burst past the rate; then the stream ends.
void StreamProtocol::send_final_mesh(std::uint32_t id, StreamActions& out) {
  auto it = streams_.find(id);
  if (it == streams_.end()) return;
  Stream& stream = it->second;
  stream.computing = false;
  Metrics& metrics = service_.metrics();
  metrics.final_meshes_sent.fetch_add(1);
  metrics.final_mesh_bytes.fetch_add(stream.final_bytes);
  char line[128];
  std::snprintf(line, sizeof line, " stream %u: final mesh of %zu Draco bytes", id, stream.final_bytes);
  log(LogLevel::kDebug, peer_ + line);
  send(std::move(stream.final_message), false, out);
  finish_stream(id, false, out);
}

StreamActions StreamProtocol::timer_fired(StreamRef ref) {
  StreamActions out;
  auto it = streams_.find(ref.id);
  if (it == streams_.end() || it->second.serial != ref.serial) return out;
  it->second.computing = false;
  schedule(ref.id, out);
  return out;
}

StreamActions StreamProtocol::job_refused(const BandJob& job) {
  StreamActions out;
  auto it = streams_.find(job.stream.id);
  if (it != streams_.end() && it->second.serial == job.stream.serial) {
    fail_stream(job.stream.id, v1::ERROR_CODE_OVERLOADED, "server is shutting down", out);
  }
  return out;
}

StreamActions StreamProtocol::band_computed(const BandJob& job, Result<BandReady> ready) {
  StreamActions out;
  const std::uint32_t id = job.stream.id;
  auto it = streams_.find(id);
  // Cancelled, lowered below this band, or the id reused by a newer stream: drop the result.
  if (it == streams_.end() || it->second.serial != job.stream.serial || finished()) return out;
  Stream& stream = it->second;
  stream.computing = false;
  if (!ready) {
    const Error& e = ready.error();
    fail_stream(id, wire::to_proto(e.code), e.message, out);
    return out;
  }
  const auto now = now_();
  if (job.final_mesh) {
    // Kept even when an update raised the last band meanwhile: the mesh is the same whatever the
    // range, and goes after the new last band.
    stream.final_message = std::move(ready->message);
    stream.final_bytes = ready->payload_bytes;
    pace(stream.next_send, stream.bytes_per_second, ready->payload_bytes, now);
    schedule(id, out);
    return out;
  }
  if (job.band != stream.next_band) {
    schedule(id, out);
    return out;
  }
  Metrics& metrics = service_.metrics();
  metrics.bands_sent.fetch_add(1);
  metrics.band_payload_bytes.fetch_add(ready->payload_bytes);
  if (stream.bands_sent == 0) {
    char line[256];
    std::snprintf(line, sizeof line, " stream %u: first band %d after %.1f ms", id, job.band,
                  seconds_between(stream.opened, now) * 1000);
    log(LogLevel::kDebug, peer_ + line);
  }
  ++stream.bands_sent;
  stream.payload_bytes += ready->payload_bytes;
  ++stream.next_band;
  pace(stream.next_send, stream.bytes_per_second, ready->payload_bytes, now);
  send(std::move(ready->message), false, out);
  if (stream.next_band > stream.last_band && !stream.final_mesh) {
    finish_stream(id, false, out);
  } else {
    schedule(id, out);
  }
  return out;
}

void StreamProtocol::finish_stream(std::uint32_t id, bool cancelled, StreamActions& out) {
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
  char line[256];
  std::snprintf(line, sizeof line, " stream %u %s: %u band(s), %llu payload bytes in %.3fs", id,
                cancelled ? "cancelled" : "done", stream.bands_sent,
                static_cast<unsigned long long>(stream.payload_bytes), seconds_between(stream.opened, now_()));
  log(LogLevel::kInfo, peer_ + line);
  erase_stream(it, out);
  send(serialized(message), true, out);
}

void StreamProtocol::fail_stream(std::uint32_t id, v1::ErrorCode code, const std::string& message, StreamActions& out) {
  auto it = streams_.find(id);
  if (it == streams_.end()) return;
  it->second.work->cancelled = true;
  log(LogLevel::kInfo, peer_ + " stream " + std::to_string(id) + " failed: " + message);
  erase_stream(it, out);
  send_error(code, message, &id, out);
}

void StreamProtocol::erase_stream(Streams::iterator it, StreamActions& out) {
  out.emplace_back(stream_action::CancelTimer{it->first});
  streams_.erase(it);
  service_.close_stream(peer_);
}

// `out` null: from the destructor, where nobody performs actions any more.
void StreamProtocol::abandon(StreamActions* out) {
  for (auto& [id, stream] : streams_) {
    stream.work->cancelled = true;
    if (out) out->emplace_back(stream_action::CancelTimer{id});
    service_.close_stream(peer_);
  }
  streams_.clear();
}

void StreamProtocol::send_error(v1::ErrorCode code, const std::string& message, const std::uint32_t* stream_id,
                                StreamActions& out) {
  send(std::make_shared<const std::string>(wire::serialized_error(code, message, stream_id)), true, out);
}

void StreamProtocol::send(std::shared_ptr<const std::string> bytes, bool control, StreamActions& out) {
  if (finished()) return;
  const std::size_t limit = service_.limits().send_queue_bytes;
  // Bands are only produced below the bound; replies to the client's own messages are not, so
  // a client that sends requests without reading would grow the queue without this cap.
  if (control && queued_bytes_ + bytes->size() > 2 * limit) return drop("send queue over its bound", out);
  queued_bytes_ += bytes->size();
  out.emplace_back(stream_action::Send{std::move(bytes)});
}

StreamActions StreamProtocol::frame_written(std::size_t bytes) {
  StreamActions out;
  queued_bytes_ -= std::min(bytes, queued_bytes_);
  if (queued_bytes_ >= service_.limits().send_queue_bytes) return out;
  std::vector<std::uint32_t> waiting;
  for (const auto& [id, stream] : streams_) {
    if (stream.waiting_for_queue) waiting.push_back(id);
  }
  for (std::uint32_t id : waiting) schedule(id, out);
  return out;
}

void StreamProtocol::frames_discarded(std::size_t bytes) { queued_bytes_ -= std::min(bytes, queued_bytes_); }

StreamActions StreamProtocol::send_stalled() {
  StreamActions out;
  drop("no write progress within send_stall_timeout", out);
  return out;
}

StreamActions StreamProtocol::shutdown() {
  StreamActions out;
  if (finished()) return out;
  abandon(&out);
  close(CloseCode::kGoingAway, "server shutting down", out);
  return out;
}

void StreamProtocol::transport_closed() {
  cut_ = true;
  abandon(nullptr);
}

void StreamProtocol::close(CloseCode code, const char* reason, StreamActions& out) {
  closing_ = true;
  out.emplace_back(stream_action::Close{code, reason});
}

// Allowed while a close waits for the write in flight: a stalled write would hold it forever.
void StreamProtocol::drop(const char* why, StreamActions& out) {
  if (cut_) return;
  service_.metrics().clients_dropped.fetch_add(1);
  log(LogLevel::kWarn, peer_ + " websocket dropped: " + why + " (" + std::to_string(queued_bytes_) + " bytes queued, " +
                           std::to_string(streams_.size()) + " stream(s))");
  cut_ = true;
  abandon(&out);
  out.emplace_back(stream_action::Drop{why});
}

void StreamProtocol::log(LogLevel level, const std::string& message) const { service_.log(level, message); }

}  // namespace chihat::server
