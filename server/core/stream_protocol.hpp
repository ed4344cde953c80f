#pragma once
// StreamProtocol: the rules of one chihat.v1 WebSocket connection, with no socket, no Asio and
// no timer of its own (the shape of handle_request in http_api.hpp, for a conversation). Events
// go in — a whole frame from the client, a band computed, a rate timer fired, a frame written —
// and each returns the actions the network layer performs, in order: send a serialized
// ServerMessage, submit a band job to the computation threads, arm or cancel a stream's rate
// timer, close with a code and reason, drop the socket. net/websocket_session.cpp moves the
// bytes; the wire behaviour is docs/server.md, "WebSocket".
//
// What it enforces: frame validation (binary, a non-empty ClientMessage; kMaxProtocolErrors
// malformed frames close with 1008), the stream limits of ServerLimits (max_band, selections,
// streams per connection and per server, the rate limiter), every stream ending with exactly one
// EndOfStream or one Error carrying its id, bands in increasing order with one in preparation per
// stream, back-pressure (a stream asks for its next band only while fewer than send_queue_bytes
// are queued; a control reply past twice that drops the client), the per-stream byte rate, and
// a requested FinalMesh after the last band and before EndOfStream (limits max_final_mesh_*; its
// bytes paced by the stream's rate like a band's; none after a cancel or an early end).
// Once it has asked for a close or a drop, or been told the transport is gone, it is finished:
// it sends and schedules nothing more (a Close may still be followed by a Drop, for a write that
// stalls in front of the close frame).
//
// Ownership: the session owns one; it references the Service, which outlives it. BandJob owns a
// share of its stream's state, so a job may outlive the protocol.
// Thread safety: none; call from one strand. BandJob::run is for a computation thread.
// Complexity: O(log streams) per event plus the message's own size, O(streams) for a write.

#include <chrono>
#include <cstddef>
#include <cstdint>
#include <functional>
#include <map>
#include <memory>
#include <optional>
#include <string>
#include <string_view>
#include <variant>
#include <vector>

#include "chihat/base/result.hpp"
#include "chihat/v1/chihat.pb.h"
#include "core/service.hpp"

namespace chihat::server {

// Malformed frames tolerated per connection before it is closed with 1008 (policy violation).
inline constexpr int kMaxProtocolErrors = 16;

// The WebSocket close codes the protocol asks for (RFC 6455 §7.4.1).
enum class CloseCode : std::uint16_t { kGoingAway = 1001, kPolicyViolation = 1008 };

// One stream instance: its client id and a serial unique within the protocol, so that an event
// meant for a stream that ended (and whose id was reused) is recognised and ignored.
struct StreamRef {
  std::uint32_t id = 0;
  std::uint64_t serial = 0;
};

// A computed band, encoded and serialized on the computation thread.
struct BandReady {
  std::shared_ptr<const std::string> message;  // serialized ServerMessage{Band}
  std::size_t payload_bytes = 0;
};

struct StreamWork;  // what a stream's jobs share with the protocol (stream_protocol.cpp)

// Band `band` of one stream: resolve its selection (first job only), take the band from the
// cache or compute it, encode and serialize it. Or, with final_mesh, the stream's final mesh
// (StreamRequest.final_mesh) after its last band `band`: the kept Draco encoding or a new one
// (Service::final_mesh), serialized as a FinalMesh (BandReady::payload_bytes: its Draco bytes).
// Jobs of one stream run one at a time.
struct BandJob {
  StreamRef stream;
  int band = 0;
  int last_band = 0;  // the stream's last band when the job was submitted: what its plan covers
  std::shared_ptr<StreamWork> work;
  Service* service = nullptr;
  bool final_mesh = false;  // the final mesh's job, not a band's
  // On a computation thread; nullopt when the stream ended before the job started (nothing to
  // report back). May take seconds.
  std::optional<Result<BandReady>> run() const;
  // The store lane's pass (compute_pool.hpp): the band, encoded as run() does, when it is stored
  // (memory or cache directory); nullopt when run() must decide (the band is not stored, or the
  // stream ended). Never computes a band (a selection is resolved, O(T), on a stream's first job).
  std::optional<Result<BandReady>> run_if_stored() const;

 private:
  Result<bool> resolve() const;
  Result<BandReady> encoded(const BandPtr& values) const;
  Result<BandReady> final_message(const FinalMeshPtr& mesh) const;
};

namespace stream_action {
struct Send {  // queue for the socket, after everything sent before
  std::shared_ptr<const std::string> bytes;
};
struct Submit {  // run on the computation threads; report with band_computed or job_refused
  BandJob job;
};
struct ArmTimer {  // (re)arm the stream's rate timer; report with timer_fired
  StreamRef stream;
  std::chrono::steady_clock::time_point deadline;
};
struct CancelTimer {
  std::uint32_t stream_id = 0;
};
struct Close {  // close frame after the frame being written; queued frames are not sent
  CloseCode code = CloseCode::kGoingAway;
  const char* reason = "";
};
struct Drop {  // cut the socket now
  const char* reason = "";
};
}  // namespace stream_action

using StreamAction = std::variant<stream_action::Send, stream_action::Submit, stream_action::ArmTimer,
                                  stream_action::CancelTimer, stream_action::Close, stream_action::Drop>;
using StreamActions = std::vector<StreamAction>;

class StreamProtocol {
 public:
  using Clock = std::chrono::steady_clock;

  // `peer` is the client's address: the rate limiter's key and the log lines' prefix. `now`
  // is the clock of the rate spacing and the log durations (tests pass their own).
  StreamProtocol(Service& service, std::string peer, std::function<Clock::time_point()> now = Clock::now);
  ~StreamProtocol();  // releases the streams' slots, as abandon() does
  StreamProtocol(const StreamProtocol&) = delete;
  StreamProtocol& operator=(const StreamProtocol&) = delete;

  // One whole message from the client; `binary` false for a text frame.
  StreamActions frame_received(std::string_view data, bool binary);
  // A job's outcome (BandJob::run returned a value), or the pool's refusal of the job.
  StreamActions band_computed(const BandJob& job, Result<BandReady> ready);
  StreamActions job_refused(const BandJob& job);
  StreamActions timer_fired(StreamRef stream);
  // A frame of `bytes` (a Send's size) has left the queue, written; streams waiting for room go on.
  StreamActions frame_written(std::size_t bytes);
  // Queued frames of `bytes` in all were discarded unwritten (shutdown trims the queue).
  void frames_discarded(std::size_t bytes);
  // The write in flight has made no progress within send_stall_timeout.
  StreamActions send_stalled();
  // Server shutdown: the streams are abandoned and the connection closes with 1001.
  StreamActions shutdown();
  // The socket is gone (read or write error, cut): the streams are abandoned, nothing more.
  void transport_closed();

  bool finished() const { return closing_ || cut_; }
  std::size_t queued_bytes() const { return queued_bytes_; }
  std::size_t open_streams() const { return streams_.size(); }
  std::uint64_t streams_opened() const { return streams_opened_; }

 private:
  struct Stream {
    std::uint64_t serial = 0;
    std::shared_ptr<StreamWork> work;
    int next_band = 0;
    int last_band = 0;
    std::uint64_t bytes_per_second = 0;  // 0: unlimited
    bool computing = false;              // a job, or the rate timer, holds the stream's turn
    bool waiting_for_queue = false;
    std::uint32_t bands_sent = 0;
    std::uint64_t payload_bytes = 0;
    // StreamRequest.final_mesh: after the last band, the final mesh's job, then (at the rate's
    // time) its message, then EndOfStream. final_message holds it encoded until it may be sent.
    bool final_mesh = false;
    std::shared_ptr<const std::string> final_message;
    std::size_t final_bytes = 0;
    Clock::time_point opened{};
    Clock::time_point next_send{};  // rate limit
  };
  using Streams = std::map<std::uint32_t, Stream>;

  void handle(const v1::ClientMessage& message, StreamActions& out);
  void open_stream(const v1::StreamRequest& request, StreamActions& out);
  void cancel_stream(const v1::CancelStream& request, StreamActions& out);
  void update_stream(const v1::UpdateStreamRange& request, StreamActions& out);
  void model_info(const v1::GetModelInfo& request, StreamActions& out);
  void protocol_error(const std::string& message, StreamActions& out);
  void schedule(std::uint32_t id, StreamActions& out);
  void finish_stream(std::uint32_t id, bool cancelled, StreamActions& out);
  void send_final_mesh(std::uint32_t id, StreamActions& out);
  void fail_stream(std::uint32_t id, v1::ErrorCode code, const std::string& message, StreamActions& out);
  void erase_stream(Streams::iterator it, StreamActions& out);
  void abandon(StreamActions* out);
  void send(std::shared_ptr<const std::string> bytes, bool control, StreamActions& out);
  void send_error(v1::ErrorCode code, const std::string& message, const std::uint32_t* stream_id,
                  StreamActions& out);
  void close(CloseCode code, const char* reason, StreamActions& out);
  void drop(const char* why, StreamActions& out);
  void log(LogLevel level, const std::string& message) const;
  std::uint64_t stream_rate(std::uint64_t client_rate) const;

  Service& service_;
  std::string peer_;
  std::function<Clock::time_point()> now_;
  Streams streams_;
  std::uint64_t next_serial_ = 1;
  std::size_t queued_bytes_ = 0;  // sent and not yet written (frame_written, frames_discarded)
  int protocol_errors_ = 0;
  std::uint64_t streams_opened_ = 0;
  bool closing_ = false;  // a Close was asked for
  bool cut_ = false;      // a Drop was asked for, or the transport is gone
};

}  // namespace chihat::server
