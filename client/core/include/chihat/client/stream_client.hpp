#pragma once
// The chihat client library (target chihat::client_core): a WebSocket client of chihat-server
// (subprotocol chihat.v1, proto/README.md) that receives coefficient bands on its own network
// thread, plus the pieces both frontends (chihat-client, chihat-view) share: the server URL
// parser, the selection text form, the band-range form and the level-of-detail scheduler.
//
// Threading: StreamClient owns one network thread (an Asio io_context) started by the first
// request(). Every public member function may be called from any thread (a GUI thread polling
// snapshot(), a CLI thread blocked in wait_for_update()); state is guarded by one mutex that is
// never held across I/O or user callbacks. The Listener runs on the network thread.
//
// Untrusted server: every ServerMessage is checked before use — envelope parse, stream id,
// model id, band order (first_band, first_band + 1, ...), band <= the requested last band,
// count == band_size(band), encoding == the requested one, payload size and values
// (band_codec.hpp), quantized16 scale header == Band.scale, ModelInfo frame finite with period
// > 0, max_band <= kMaxSupportedBand, frame bytes <= ClientOptions::max_message_bytes; a
// FinalMesh only when asked, once, after the last band and before EndOfStream, with the bands'
// selection hash and the requested position bits, decoding (decode_draco) within the model's
// counts (at most its triangles, exactly them for the whole model; vertices at most 3 per
// triangle) to its stated counts and finite positions, and an EndOfStream without the FinalMesh
// asked for is a violation too. A
// violation ends the stream with StreamState::kFailed, FailureKind::kProtocol and a message
// naming the field ("band 12: count 600, expected 1218"); it never crashes the client.
//
// Units: positions in mesh units (the model's), times in seconds (steady clock), sizes in
// bytes. Coefficients are model-frame c_k (model_frame.hpp), bands as in bands.hpp.

#include <chrono>
#include <complex>
#include <cstddef>
#include <cstdint>
#include <functional>
#include <memory>
#include <optional>
#include <string>
#include <string_view>
#include <vector>

#include "chihat/bands/band_codec.hpp"
#include "chihat/recon/reconstruct.hpp"
#include "chihat/base/result.hpp"
#include "chihat/mesh/mesh.hpp"
#include "chihat/mesh/selection.hpp"
#include "chihat/base/vec3.hpp"
#include "chihat/wire/model_summary.hpp"

namespace chihat::client {

// ---------------------------------------------------------------------------------------------
// Server URL

// "ws://HOST[:PORT][/v1/stream]" or "http://HOST[:PORT][/]": the server's base. HOST is a name,
// an IPv4 address or a bracketed IPv6 address; PORT 1..65535, default 80. wss:// and https://
// are kInvalidArgument ("TLS is not supported"), as are other schemes, an empty host, a bad
// port, user info, queries, fragments and other paths; the message quotes the URL. O(length).
struct ServerUrl {
  std::string host;         // without brackets
  std::uint16_t port = 80;
  std::string text() const;  // "http://host:port" (brackets restored for IPv6)
};
Result<ServerUrl> parse_server_url(std::string_view url);

// ---------------------------------------------------------------------------------------------
// Text forms shared with the server's query parameters (docs/server.md)

// all | indices:RUN[,RUN...] (RUN = a or a..b, half-open) | box:minx,miny,minz,maxx,maxy,maxz |
// sphere:cx,cy,cz,r | frustum:ex,ey,ez,dx,dy,dz,ux,uy,uz,fov,aspect,near,far[,front=0|1].
// Empty text is all. The result is validate()d (selection.hpp); kInvalidArgument (kLimit for
// more than max_items runs) naming the part that is wrong. O(length).
Result<Selection> parse_selection_text(std::string_view text, std::size_t max_items = kMaxSelectionIndices);

// "A:B" (inclusive), "A:" (A to the model's max band), "B" (0..B); 0 <= A <= B <=
// kMaxSupportedBand. kInvalidArgument otherwise.
struct BandRange {
  int first = 0;
  int last = -1;  // -1: the model's max_band
};
Result<BandRange> parse_band_range(std::string_view text);

// ---------------------------------------------------------------------------------------------
// Model information

// ModelInfo (chihat.proto) in core types, validated: finite numbers, period > 0,
// max_band <= kMaxSupportedBand, bands_available <= max_band + 1 (wire::summary_from_proto).
using ModelSummary = wire::ModelSummary;

// GET /v1/models/{id} (protobuf body) with a timeout covering resolve, connect and the answer.
// kNotFound for an unknown model (404), kIo for an unreachable server or a timeout, kParse for
// a body that does not decode. Blocking; may run on any thread. O(answer).
Result<ModelSummary> fetch_model_info(const ServerUrl& url, std::string_view model_id,
                                      std::chrono::milliseconds timeout = std::chrono::seconds(5));

// ---------------------------------------------------------------------------------------------
// The stream client

struct ClientOptions {
  ServerUrl url;
  std::chrono::milliseconds connect_timeout{5000};  // resolve + TCP connect + WebSocket handshake
  // No frame at all for this long while a stream is open: the stream is broken. Must exceed the
  // server's compute time for one band (a cold band 64 of a large mesh takes minutes).
  std::chrono::milliseconds read_timeout{120000};
  // Broken connections (not server Errors) are retried up to this many times per request, each
  // resuming at the first band not yet complete, after a backoff that starts at
  // reconnect_backoff and doubles up to reconnect_backoff_max. 0: fail at once.
  int reconnect_attempts = 0;
  std::chrono::milliseconds reconnect_backoff{200};
  std::chrono::milliseconds reconnect_backoff_max{5000};
  std::size_t max_message_bytes = std::size_t{256} << 20;  // larger frames are a protocol error
};

struct StreamRequestOptions {
  std::string model_id;                         // [A-Za-z0-9_-]{1,64}
  BandRange bands{};                            // last -1: the model's max_band
  BandEncoding encoding = kDefaultBandEncoding;
  Selection selection{};                        // all: the whole model
  std::uint64_t max_bytes_per_second = 0;       // payload bytes; 0: no client limit
  double tolerance = 0;                         // of full-spectrum bands, relative to V/L³; 0: the server's own
  // The exact geometry after the last band (StreamRequest.final_mesh): nullopt none; 0 lossless
  // (float64 positions, bit for bit); 1..30 bits per coordinate. See final_mesh().
  std::optional<int> final_mesh_bits{};
};

// The final mesh as received (StreamSnapshot::final_mesh); the mesh itself is final_mesh().
struct FinalMeshInfo {
  std::size_t triangles = 0;
  std::size_t vertices = 0;
  std::uint64_t draco_bytes = 0;
  int position_bits = 0;          // 0: lossless
  double decode_seconds = 0;      // decode_draco on the network thread
};

enum class StreamState : std::uint8_t {
  kIdle,          // no request yet, or after cancel() once the server confirmed
  kConnecting,    // resolving, connecting, handshaking, asking for the model info
  kStreaming,     // the stream is open; bands arrive
  kReconnecting,  // the connection broke; waiting for the backoff or reconnecting
  kComplete,      // every requested band arrived (EndOfStream)
  kCancelled,     // cancel() or a newer request() ended it
  kFailed,        // see FailureKind and message
  kStopped,       // stop() was called
};
const char* to_string(StreamState state) noexcept;

enum class FailureKind : std::uint8_t {
  kNone,
  kUnreachable,      // resolve/connect/handshake failed or timed out (after the retries)
  kNotFound,         // the server does not know the model
  kRefused,          // another server Error (limit, invalid argument, overloaded, ...)
  kBroken,           // the connection broke or stalled mid-stream (after the retries)
  kProtocol,         // the server sent something invalid (see the header comment)
  kInvalidArgument,  // the request itself (e.g. a band above the model's max_band)
};
const char* to_string(FailureKind kind) noexcept;

// A consistent copy of the client's state, cheap to take (no coefficients: see bands_through).
struct StreamSnapshot {
  std::uint64_t version = 0;     // increases with every change; for wait_for_update
  std::uint64_t generation = 0;  // the request() this describes (0: none yet)
  StreamState state = StreamState::kIdle;
  FailureKind failure = FailureKind::kNone;
  std::string message;           // one line for people: the state or the error

  std::optional<ModelSummary> model;  // once the server sent it
  BandRange bands{};             // the requested range, last resolved against max_band
  BandEncoding encoding = kDefaultBandEncoding;
  std::string selection_hash;    // the server's (empty: whole model)
  // Bands 0..complete_band are held (bands below bands.first are zero: see bands_through).
  // -1 before bands.first has arrived.
  int complete_band = -1;
  std::size_t coefficients = 0;   // values received in this request (all bands, resumes included)
  std::uint64_t bytes_received = 0;    // WebSocket message bytes of this request
  std::uint64_t payload_bytes = 0;     // Band payload bytes of this request
  double seconds_since_connect = 0;    // since request() began connecting
  std::optional<double> first_band_seconds;  // from request() to the first band
  int reconnects = 0;                  // successful resumes in this request
  std::optional<FinalMeshInfo> final_mesh;  // once the asked-for final mesh arrived (before kComplete)
};

// What a Listener is told; the snapshot is already updated when it runs.
struct ClientEvent {
  enum class Kind : std::uint8_t { kState, kModelInfo, kBand, kFinalMesh };
  Kind kind = Kind::kState;
  std::uint64_t generation = 0;
  int band = -1;           // kBand: the band that completed
  StreamState state = StreamState::kIdle;
};
// Runs on the network thread: keep it short (post to a queue, wake a GUI loop), do not block and
// do not call stop() from it. snapshot() and bands_through() are safe to call.
using Listener = std::function<void(const ClientEvent&)>;

class StreamClient {
 public:
  explicit StreamClient(ClientOptions options, Listener listener = {});
  ~StreamClient();  // stop()
  StreamClient(const StreamClient&) = delete;
  StreamClient& operator=(const StreamClient&) = delete;

  // Ends the current stream, if any (CancelStream on the open connection; its late bands are
  // ignored), and starts a new one on the same connection when it is open, else on a new one.
  // Returns the new generation. kInvalidArgument, without touching the current stream, for a
  // bad model id, range, selection (validate()) or final_mesh_bits (outside 0..30);
  // kInvalidArgument after stop(). Does not
  // block on the network.
  Result<std::uint64_t> request(StreamRequestOptions request);
  // Cancels the current stream (state kCancelled at once; the connection stays open). No-op
  // when none is open.
  void cancel();
  // Closes the connection (WebSocket close 1000) and joins the network thread; afterwards the
  // state is kStopped unless the stream had already finished. Idempotent; bounded by about
  // one second even against a server that does not answer the close.
  void stop();

  StreamSnapshot snapshot() const;
  // Returns as soon as snapshot().version != seen_version, or after `timeout`.
  StreamSnapshot wait_for_update(std::uint64_t seen_version, std::chrono::milliseconds timeout) const;

  // A copy of bands 0..band of the current generation, usable by chihat::reconstruct (frame
  // from the model info; bands below the requested first band are zero-filled). nullopt when
  // band > complete_band or band < 0. O(cumulative_size(band)) copy under the lock.
  std::optional<ModelBands> bands_through(int band) const;
  // The final mesh of the current generation (the model's triangles, or the selection's; in mesh
  // units, Draco's vertex and triangle order), once snapshot().final_mesh is set; else null.
  // Shared, immutable: O(1).
  std::shared_ptr<const TriangleMesh> final_mesh() const;

  const ClientOptions& options() const { return options_; }

 private:
  struct Impl;
  ClientOptions options_;
  std::shared_ptr<Impl> impl_;
};

// ---------------------------------------------------------------------------------------------
// Level-of-detail schedule

// Which bands to reconstruct, and when, so that reconstruction keeps up with the stream:
// levels are planned at bands first_level·growth^i (rounded, strictly increasing) below
// last_band, plus last_band itself. A reconstruction costs O(n³ log n) with n ∝ band, so levels
// spaced geometrically cost a bounded multiple of the last one. When a frontend is free it asks
// next(): the newest planned level that is complete and newer than the last one done; levels
// overtaken while a reconstruction ran are skipped (never queued), so the work never lags the
// stream by more than one level, and the final level (last_band) is always built once the stream
// completes. docs/client.md states the schedule and its measured costs.
// Thread safety: none (one frontend thread owns it). Complexity: O(levels) per call.
struct LodScheduleOptions {
  // Bands below it are rarely worth a mesh: band 0 is a constant, and χ_2 of a thin solid
  // (knight-1k) stays below 1/2 everywhere.
  int first_level = 4;
  double growth = 2.0;   // ratio between consecutive planned levels, >= 1.1
  // Non-empty: exactly these bands (sorted, deduplicated, clamped to the range), each built in
  // turn once held — never skipped, since they were asked for by name.
  std::vector<int> levels;
};

class LodScheduler {
 public:
  // kInvalidArgument for a bad growth or first_level, or levels outside 0..kMaxSupportedBand.
  static Result<LodScheduler> create(int first_band, int last_band, const LodScheduleOptions& options = {});

  const std::vector<int>& planned_levels() const { return planned_; }
  // The band to reconstruct now, given that bands 0..complete_band are held and whether the
  // stream has finished (then complete_band itself is due when it is newer than the last level
  // done, even if it is not a planned level: a stream that ended early or was cancelled);
  // nullopt: nothing to do yet.
  std::optional<int> next(int complete_band, bool stream_finished) const;
  // Records that `band` was reconstructed (levels <= band are not proposed again).
  void mark_done(int band);
  int last_done() const { return last_done_; }
  // True when the final level has been done.
  bool finished() const;

 private:
  LodScheduler() = default;
  std::vector<int> planned_;
  int last_done_ = -1;
  bool explicit_levels_ = false;
};

}  // namespace chihat::client
