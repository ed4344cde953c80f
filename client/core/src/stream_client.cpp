// StreamClient (stream_client.hpp): Beast WebSocket client of chihat-server. This file holds
// the public member functions; the network thread's work is in stream_client_session.cpp (the
// request's state machine) and stream_client_connection.cpp (connect, reconnect, read, write),
// their shared state in stream_client_impl.hpp.
//
// Everything that touches the connection runs on the one network thread, so the connection and
// the `Active` request need no lock; the mutex guards only what other threads read (the
// snapshot, the bands, the frame). The public functions therefore change the snapshot under the
// lock and post the rest to the network thread.

#include <boost/asio/post.hpp>

#include <chrono>
#include <mutex>
#include <optional>
#include <string>
#include <thread>
#include <utility>

#include "chihat/client/stream_client.hpp"
#include "chihat/bands/bands.hpp"
#include "chihat/wire/wire.hpp"
#include "stream_client_impl.hpp"

namespace chihat::client {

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
  if (request.final_mesh_bits && (*request.final_mesh_bits < 0 || *request.final_mesh_bits > wire::kMaxFinalMeshPositionBits)) {
    return make_error(ErrorCode::kInvalidArgument, "final mesh position bits " + std::to_string(*request.final_mesh_bits) +
                                                       ": 0 (lossless) or 1.." +
                                                       std::to_string(wire::kMaxFinalMeshPositionBits));
  }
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
    impl.final_mesh.reset();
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
    if (stream_detail::terminal(impl.snap.state)) return;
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
    if (!stream_detail::terminal(impl.snap.state) || impl.snap.state == StreamState::kIdle) {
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

std::shared_ptr<const TriangleMesh> StreamClient::final_mesh() const {
  std::lock_guard lock(impl_->m);
  return impl_->final_mesh;
}

}  // namespace chihat::client
