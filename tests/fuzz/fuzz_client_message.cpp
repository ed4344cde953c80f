// libFuzzer harness for the WebSocket protocol (server/core/stream_protocol.hpp), driven the way
// net/websocket_session.cpp drives it: the input is a script (FuzzedDataProvider) of events —
// client frames of arbitrary bytes (binary or text), band jobs run or refused, rate timers fired
// (current or stale), frames written, stalls, shutdown, transport loss — after which the harness
// settles (runs every job, writes every frame, fires every timer). A raw serialized
// ClientMessage (the seed corpus) is a valid script too.
//
// Properties, on every action: a Send is a ServerMessage with its kind set; after a Drop or the
// transport's loss only CancelTimer follows, after a Close only that and a Drop (a stalled write);
// the protocol's queued bytes are what was sent and not written; bands of a stream id leave in
// increasing order and decode to their count; a FinalMesh comes once, after its stream's bands
// and before its end, and decodes to its counts; an EndOfStream counts the bands its stream sent; a
// stream holds at most one job or timer at a time; the stream slots are all released when the
// protocol goes; a band the store lane's pass sends is byte for byte the computation's. And, for
// each StreamRequest frame, a selection that validates prints a canonical text that parses back
// to itself (the query form of the same selection).
#include <fuzzer/FuzzedDataProvider.h>

#include <algorithm>
#include <chrono>
#include <cstddef>
#include <cstdint>
#include <deque>
#include <iterator>
#include <map>
#include <optional>
#include <set>
#include <string>
#include <variant>

#include "chihat/bands/band_codec.hpp"
#include "chihat/mesh/selection.hpp"
#include "chihat/v1/chihat.pb.h"
#include "core/stream_protocol.hpp"
#include "chihat/wire/wire.hpp"
#include "fuzz_support.hpp"

using namespace chihat;
using namespace chihat::server;

namespace {

void check_selection(const ServerLimits& limits, const v1::StreamRequest& request) {
  auto selection = wire::selection_from_proto(request.selection());
  if (!selection) {
    fuzz::require(!selection.error().message.empty(), "selection_from_proto: empty error");
    return;
  }
  SelectionOptions options;
  options.max_indices = limits.max_selection_items;
  if (!validate(*selection, options)) return;
  const std::string text = canonical_text(*selection);
  auto reparsed = parse_selection_text(text, limits.max_selection_items);
  fuzz::require(reparsed.ok(), "canonical text does not parse: '" + text.substr(0, 200) + "': " +
                                   (reparsed ? "" : reparsed.error().message));
  fuzz::require(canonical_text(*reparsed) == text, "canonical text changes on reparse: '" + text.substr(0, 200) + "'");
  fuzz::require(selection_hash(*reparsed) == selection_hash(*selection), "selection hash changes on reparse");
}

// Plays the session and checks every action the protocol returns.
class Harness {
 public:
  explicit Harness(Service& service) : service_(service), protocol_(service, "fuzz", [this] { return now_; }) {}

  void frame(const std::string& bytes, bool binary) {
    if (binary) {
      v1::ClientMessage message;
      if (message.ParseFromString(bytes) && message.has_stream_request()) {
        check_selection(service_.limits(), message.stream_request());
      }
    }
    perform(protocol_.frame_received(bytes, binary));
  }
  void run_job(std::size_t pick, bool refuse) {
    if (jobs_.empty()) return;
    const auto it = jobs_.begin() + static_cast<std::ptrdiff_t>(pick % jobs_.size());
    const BandJob job = *it;
    jobs_.erase(it);
    busy_.erase(job.stream.serial);
    if (refuse) return perform(protocol_.job_refused(job));
    // As the session does: the store lane's pass first, the computation only when it declines.
    // A band it sends is the one the computation would have sent, byte for byte.
    auto stored = job.run_if_stored();
    auto result = stored ? std::move(stored) : job.run();
    if (result && result->ok()) {
      // nullopt: the stream ended meanwhile (cancelled), nothing to compare.
      if (auto computed = job.run()) {
        fuzz::require(computed->ok() && *(*computed)->message == *(*result)->message,
                      "the store lane's band differs from the computation's");
      }
    }
    if (result) perform(protocol_.band_computed(job, std::move(*result)));
  }
  void fire_timer(std::size_t pick, bool stale) {
    if (timers_.empty()) return;
    auto it = std::next(timers_.begin(), static_cast<std::ptrdiff_t>(pick % timers_.size()));
    StreamRef ref = it->second.stream;
    now_ = std::max(now_, it->second.deadline);
    if (stale) {
      ref.serial = 0;  // serials start at 1: a timer of no stream
    } else {
      busy_.erase(ref.serial);
      timers_.erase(it);
    }
    perform(protocol_.timer_fired(ref));
  }
  void write_one() {
    if (unwritten_.empty()) return;
    const std::size_t bytes = unwritten_.front();
    unwritten_.pop_front();
    perform(protocol_.frame_written(bytes));
  }
  void discard_queued() {
    std::size_t bytes = 0;
    while (unwritten_.size() > 1) {
      bytes += unwritten_.back();
      unwritten_.pop_back();
    }
    protocol_.frames_discarded(bytes);
    check_accounting();
  }
  void stall() { perform(protocol_.send_stalled()); }
  void shutdown() { perform(protocol_.shutdown()); }
  void transport_closed() {
    protocol_.transport_closed();
    ended_ = true;
    cut_ = true;
  }
  void advance(std::chrono::milliseconds by) { now_ += by; }

  // Everything pending, to the end (bounded: a stream has at most max_band + 1 bands).
  void settle() {
    for (int step = 0; step < 10'000 && (!jobs_.empty() || !timers_.empty() || !unwritten_.empty()); ++step) {
      if (!jobs_.empty()) {
        run_job(0, false);
      } else if (!unwritten_.empty()) {
        write_one();
      } else {
        fire_timer(0, false);
      }
    }
  }

 private:
  void perform(StreamActions actions) {
    for (StreamAction& action : actions) {
      // A stalled write may still drop a connection whose close frame waits behind it.
      if (cut_ || (ended_ && !std::holds_alternative<stream_action::Drop>(action))) {
        fuzz::require(std::holds_alternative<stream_action::CancelTimer>(action),
                      "an action after the end (kind " + std::to_string(action.index()) + ")");
      }
      if (auto* send = std::get_if<stream_action::Send>(&action)) {
        fuzz::require(send->bytes != nullptr, "Send without bytes");
        on_send(*send->bytes);
      } else if (auto* submit = std::get_if<stream_action::Submit>(&action)) {
        fuzz::require(submit->job.work && submit->job.service == &service_, "Submit of an incomplete job");
        fuzz::require(busy_.insert(submit->job.stream.serial).second, "two jobs or timers for one stream");
        fuzz::require(submit->job.band >= 0 && submit->job.band <= service_.limits().max_band, "job band out of range");
        jobs_.push_back(submit->job);
      } else if (auto* arm = std::get_if<stream_action::ArmTimer>(&action)) {
        fuzz::require(busy_.insert(arm->stream.serial).second, "two jobs or timers for one stream");
        fuzz::require(arm->deadline > now_, "a timer armed for a deadline already passed");
        timers_[arm->stream.id] = *arm;
      } else if (auto* cancel = std::get_if<stream_action::CancelTimer>(&action)) {
        if (auto it = timers_.find(cancel->stream_id); it != timers_.end()) {
          busy_.erase(it->second.stream.serial);
          timers_.erase(it);
        }
      } else if (auto* close = std::get_if<stream_action::Close>(&action)) {
        fuzz::require(close->reason && (close->code == CloseCode::kGoingAway || close->code == CloseCode::kPolicyViolation),
                      "a Close without a known code and a reason");
        ended_ = true;
      } else if (std::holds_alternative<stream_action::Drop>(action)) {
        ended_ = true;
        cut_ = true;
      }
    }
    fuzz::require(protocol_.finished() == ended_, "finished() disagrees with the actions");
    fuzz::require(protocol_.open_streams() <= service_.limits().max_streams_per_connection, "too many open streams");
    check_accounting();
  }

  void on_send(const std::string& bytes) {
    unwritten_.push_back(bytes.size());
    v1::ServerMessage message;
    fuzz::require(message.ParseFromString(bytes), "a Send that is not a ServerMessage");
    switch (message.kind_case()) {
      case v1::ServerMessage::kBand: {
        const v1::Band& band = message.band();
        auto& sent = bands_[band.stream_id()];
        fuzz::require(!sent.final_mesh, "a Band after its stream's FinalMesh");
        fuzz::require(!sent.last || band.band() > *sent.last, "bands of a stream out of order");
        sent.last = band.band();
        ++sent.count;
        auto encoding = wire::encoding_from_proto(band.encoding());
        fuzz::require(encoding.ok(), "a Band with an unknown encoding");
        auto decoded = decode_band(band.payload(), *encoding, static_cast<int>(band.band()));
        fuzz::require(decoded.ok(), "a Band that does not decode: " + (decoded ? "" : decoded.error().message));
        fuzz::require(decoded->size() == band.count(), "a Band whose values are not its count");
        break;
      }
      case v1::ServerMessage::kEndOfStream: {
        const auto& end = message.end_of_stream();
        fuzz::require(end.bands_sent() == bands_[end.stream_id()].count, "EndOfStream miscounts its bands");
        bands_.erase(end.stream_id());
        break;
      }
      case v1::ServerMessage::kError:
        fuzz::require(!message.error().message().empty(), "an Error without a message");
        if (message.error().has_stream_id()) bands_.erase(message.error().stream_id());
        break;
      case v1::ServerMessage::kModelInfo:
        break;
      case v1::ServerMessage::kFinalMesh: {
        // After the stream's bands, once, decoding to its stated counts.
        const v1::FinalMesh& final = message.final_mesh();
        auto& sent = bands_[final.stream_id()];
        fuzz::require(sent.last.has_value() && !sent.final_mesh, "a FinalMesh before any band or twice");
        sent.final_mesh = true;
        auto mesh = wire::final_mesh_from_proto(final, static_cast<int>(final.position_bits()), MeshLimits{});
        fuzz::require(mesh.ok(), "a FinalMesh that does not decode: " + (mesh ? "" : mesh.error().message));
        break;
      }
      case v1::ServerMessage::KIND_NOT_SET:
        fuzz::broken("a ServerMessage without a kind");
    }
  }

  void check_accounting() const {
    if (ended_) return;  // the session stops counting once the connection ends
    std::size_t queued = 0;
    for (std::size_t bytes : unwritten_) queued += bytes;
    fuzz::require(protocol_.queued_bytes() == queued, "queued bytes differ from what was sent and not written");
  }

  struct StreamBands {
    std::optional<std::uint32_t> last;
    std::uint32_t count = 0;
    bool final_mesh = false;
  };

  Service& service_;
  StreamProtocol::Clock::time_point now_{};
  StreamProtocol protocol_;
  std::deque<BandJob> jobs_;
  std::map<std::uint32_t, stream_action::ArmTimer> timers_;  // by stream id, as the session keeps them
  std::set<std::uint64_t> busy_;                              // serials with a job or timer out
  std::deque<std::size_t> unwritten_;
  std::map<std::uint32_t, StreamBands> bands_;  // per stream id since its last end
  bool ended_ = false;  // a Close, a Drop or the transport's loss
  bool cut_ = false;    // a Drop or the transport's loss
};

}  // namespace

extern "C" int LLVMFuzzerTestOneInput(const std::uint8_t* data, std::size_t size) {
  Service& service = fuzz::fuzz_service();
  {
    FuzzedDataProvider input(data, size);
    Harness harness(service);
    for (int step = 0; step < 256 && input.remaining_bytes() > 0; ++step) {
      switch (input.ConsumeIntegralInRange<int>(0, 11)) {
        case 0: case 1: case 2: case 3:  // frames most often
          harness.frame(input.ConsumeRandomLengthString(4096), true);
          break;
        case 4:
          harness.frame(input.ConsumeRandomLengthString(64), false);
          break;
        case 5:
          harness.run_job(input.ConsumeIntegral<std::uint8_t>(), input.ConsumeIntegralInRange<int>(0, 15) == 0);
          break;
        case 6:
          harness.fire_timer(input.ConsumeIntegral<std::uint8_t>(), input.ConsumeBool());
          break;
        case 7:
          harness.write_one();
          break;
        case 8:
          harness.advance(std::chrono::milliseconds(input.ConsumeIntegral<std::uint16_t>()));
          break;
        case 9:
          harness.discard_queued();
          break;
        case 10:
          switch (input.ConsumeIntegralInRange<int>(0, 2)) {
            case 0: harness.stall(); break;
            case 1: harness.shutdown(); break;
            default: harness.transport_closed(); break;
          }
          break;
        default:
          harness.settle();
          break;
      }
    }
    harness.settle();
  }
  fuzz::require(service.metrics().streams_open.load() == 0, "stream slots left taken after the protocol went");
  return 0;
}
