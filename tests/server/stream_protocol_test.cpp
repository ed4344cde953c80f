// StreamProtocol without sockets: a Driver plays the session (jobs run inline when asked,
// frames are "written" when asked, a hand-moved clock) and records every action, so each rule
// of docs/server.md "WebSocket" is checked on the actions themselves.
#include <cmath>
#include <gtest/gtest.h>

#include <chrono>
#include <deque>
#include <optional>
#include <string>
#include <variant>
#include <vector>

#include "chihat/bands/bands.hpp"
#include "chihat/v1/chihat.pb.h"
#include "core/stream_protocol.hpp"
#include "chihat/wire/final_mesh.hpp"
#include "support/client_messages.hpp"
#include "support/mesh_compare.hpp"
#include "server_test_support.hpp"

namespace chihat::server {
namespace {

using Clock = StreamProtocol::Clock;
namespace action = stream_action;

constexpr const char* kModel = "tetrahedron";
constexpr const char* kPeer = "192.0.2.7";

// The tests' stream requests: model kModel unless named, encoding left unset (float32).
v1::ClientMessage stream_request(std::uint32_t id, std::uint32_t first, std::uint32_t last, const char* model = kModel) {
  return chihat::test::stream_request(id, model, first, last, v1::ENCODING_UNSPECIFIED);
}

v1::ClientMessage cancel(std::uint32_t id) {
  v1::ClientMessage m;
  m.mutable_cancel_stream()->set_stream_id(id);
  return m;
}

v1::ClientMessage update(std::uint32_t id, std::uint32_t last, std::optional<std::uint64_t> rate = std::nullopt) {
  v1::ClientMessage m;
  auto* u = m.mutable_update_stream_range();
  u->set_stream_id(id);
  u->set_last_band(last);
  if (rate) u->set_max_bytes_per_second(*rate);
  return m;
}

v1::ClientMessage model_info(const char* model) {
  v1::ClientMessage m;
  m.mutable_get_model_info()->set_model_id(model);
  return m;
}

// Plays the network layer: records what the protocol asks for and checks, on every action,
// the invariants the session relies on (no action after a Close or a Drop but CancelTimer).
class Driver {
 public:
  explicit Driver(Service& service, const char* peer = kPeer) : protocol(service, peer, [this] { return now; }) {}

  void client(const v1::ClientMessage& message) { perform(protocol.frame_received(message.SerializeAsString(), true)); }
  void frame(std::string_view bytes, bool binary) { perform(protocol.frame_received(bytes, binary)); }

  // Runs the first queued job and reports its result.
  void run_one() {
    ASSERT_FALSE(jobs.empty());
    BandJob job = jobs.front();
    jobs.pop_front();
    auto result = job.run();
    if (result) perform(protocol.band_computed(job, std::move(*result)));
  }
  // Runs the queued jobs (and the ones their results lead to) in order.
  void run_jobs() {
    while (!jobs.empty()) run_one();
  }
  // Writes every queued frame.
  void write_all() {
    while (!unwritten.empty()) {
      const std::size_t bytes = unwritten.front();
      unwritten.pop_front();
      perform(protocol.frame_written(bytes));
    }
  }
  void fire_timer() {
    ASSERT_TRUE(timer.has_value());
    const StreamRef ref = timer->stream;
    timer.reset();
    perform(protocol.timer_fired(ref));
  }

  void perform(StreamActions actions) {
    for (StreamAction& a : actions) {
      if (close || drop) {
        EXPECT_TRUE(std::holds_alternative<action::CancelTimer>(a)) << "an action after the end";
      }
      if (auto* send = std::get_if<action::Send>(&a)) {
        ASSERT_TRUE(send->bytes);
        v1::ServerMessage message;
        ASSERT_TRUE(message.ParseFromString(*send->bytes));
        ASSERT_NE(message.kind_case(), v1::ServerMessage::KIND_NOT_SET);
        received.push_back(message);
        unwritten.push_back(send->bytes->size());
      } else if (auto* submit = std::get_if<action::Submit>(&a)) {
        jobs.push_back(submit->job);
        ++submits;
      } else if (auto* arm = std::get_if<action::ArmTimer>(&a)) {
        timer = *arm;
      } else if (auto* cancelled = std::get_if<action::CancelTimer>(&a)) {
        cancelled_timers.push_back(cancelled->stream_id);
        if (timer && timer->stream.id == cancelled->stream_id) timer.reset();
      } else if (auto* c = std::get_if<action::Close>(&a)) {
        close = *c;
      } else if (auto* d = std::get_if<action::Drop>(&a)) {
        drop = *d;
      }
    }
  }

  // The messages received so far, then forgotten.
  std::vector<v1::ServerMessage> take() { return std::exchange(received, {}); }

  Clock::time_point now = Clock::time_point{} + std::chrono::hours(1);
  StreamProtocol protocol;
  std::vector<v1::ServerMessage> received;
  std::deque<std::size_t> unwritten;
  std::deque<BandJob> jobs;
  int submits = 0;
  std::optional<action::ArmTimer> timer;
  std::vector<std::uint32_t> cancelled_timers;
  std::optional<action::Close> close;
  std::optional<action::Drop> drop;
};

void expect_error(const v1::ServerMessage& m, v1::ErrorCode code, std::optional<std::uint32_t> stream_id) {
  ASSERT_EQ(m.kind_case(), v1::ServerMessage::kError) << m.ShortDebugString();
  EXPECT_EQ(m.error().code(), code) << m.error().message();
  EXPECT_FALSE(m.error().message().empty());
  EXPECT_EQ(m.error().has_stream_id(), stream_id.has_value()) << m.error().message();
  if (stream_id && m.error().has_stream_id()) {
    EXPECT_EQ(m.error().stream_id(), *stream_id);
  }
}

class StreamProtocolTest : public ::testing::Test {
 protected:
  void SetUp() override { restart([](ServerLimits&) {}); }
  // A fresh Service (the test limits, then `change`) and Driver.
  template <class Change>
  Driver& restart(Change change) {
    ServerLimits limits = test::test_limits();
    change(limits);
    driver_.reset();  // before the Service it references
    service_ = test::make_service(dir_, test::test_options(limits));
    driver_ = std::make_unique<Driver>(*service_);
    return *driver_;
  }
  std::int64_t open_slots() const { return service_->metrics().streams_open.load(); }
  // A single refusal of `message`: one Error with the stream id, no job, no stream more open.
  void expect_refusal(const v1::ClientMessage& message, v1::ErrorCode code) {
    const auto refused = service_->metrics().streams_refused.load();
    const int submits = driver_->submits;
    const std::size_t open = driver_->protocol.open_streams();
    driver_->client(message);
    const auto got = driver_->take();
    ASSERT_EQ(got.size(), 1u);
    expect_error(got[0], code, message.stream_request().stream_id());
    EXPECT_EQ(driver_->submits, submits);
    EXPECT_EQ(driver_->protocol.open_streams(), open);
    EXPECT_EQ(service_->metrics().streams_refused.load(), refused + 1);
  }

  test::ModelDirectory dir_;
  std::unique_ptr<Service> service_;
  std::unique_ptr<Driver> driver_;
};

TEST_F(StreamProtocolTest, StreamIsModelInfoThenBandsInOrderOneJobAtATimeThenEndOfStream) {
  Driver& d = *driver_;
  d.client(stream_request(7, 1, 4));
  auto got = d.take();
  ASSERT_EQ(got.size(), 1u);
  ASSERT_EQ(got[0].kind_case(), v1::ServerMessage::kModelInfo);
  EXPECT_EQ(got[0].model_info().id(), kModel);
  EXPECT_EQ(open_slots(), 1);
  std::uint64_t payload = 0;
  for (std::uint32_t b = 1; b <= 4; ++b) {
    ASSERT_EQ(d.jobs.size(), 1u) << "one band in preparation per stream";
    EXPECT_EQ(d.jobs.front().band, static_cast<int>(b));
    BandJob job = d.jobs.front();
    d.jobs.pop_front();
    auto result = job.run();
    ASSERT_TRUE(result.has_value());
    d.perform(d.protocol.band_computed(job, std::move(*result)));
    got = d.take();
    ASSERT_GE(got.size(), 1u);
    ASSERT_EQ(got[0].kind_case(), v1::ServerMessage::kBand);
    EXPECT_EQ(got[0].band().band(), b);
    EXPECT_EQ(got[0].band().stream_id(), 7u);
    EXPECT_EQ(got[0].band().count(), band_size(static_cast<int>(b)));
    payload += got[0].band().payload().size();
    if (b == 4) {
      ASSERT_EQ(got.size(), 2u);
      ASSERT_EQ(got[1].kind_case(), v1::ServerMessage::kEndOfStream);
      EXPECT_EQ(got[1].end_of_stream().stream_id(), 7u);
      EXPECT_EQ(got[1].end_of_stream().bands_sent(), 4u);
      EXPECT_EQ(got[1].end_of_stream().bytes_sent(), payload);
      EXPECT_FALSE(got[1].end_of_stream().cancelled());
    }
  }
  EXPECT_TRUE(d.jobs.empty());
  EXPECT_EQ(d.protocol.open_streams(), 0u);
  EXPECT_EQ(open_slots(), 0);
  EXPECT_EQ(service_->metrics().bands_sent.load(), 4u);
  EXPECT_EQ(service_->metrics().band_payload_bytes.load(), payload);
}

TEST_F(StreamProtocolTest, EveryRefusalCarriesTheStreamIdAndItsCode) {
  expect_refusal(stream_request(1, 0, 2, "no-such-model"), v1::ERROR_CODE_NOT_FOUND);
  expect_refusal(stream_request(2, 3, 2), v1::ERROR_CODE_INVALID_ARGUMENT);
  expect_refusal(stream_request(3, 0, 25), v1::ERROR_CODE_LIMIT);  // test max_band 24
  auto bad_encoding = stream_request(4, 0, 1);
  bad_encoding.mutable_stream_request()->set_encoding(static_cast<v1::Encoding>(77));
  expect_refusal(bad_encoding, v1::ERROR_CODE_INVALID_ARGUMENT);
  auto bad_range = stream_request(5, 0, 1);
  auto* range = bad_range.mutable_stream_request()->mutable_selection()->mutable_triangles()->add_ranges();
  range->set_begin(3);
  range->set_end(1);
  expect_refusal(bad_range, v1::ERROR_CODE_INVALID_ARGUMENT);
  auto too_many = stream_request(6, 0, 1);
  auto* list = too_many.mutable_stream_request()->mutable_selection()->mutable_triangles();
  for (std::size_t i = 0; i <= service_->limits().max_selection_items; ++i) list->add_indices(0);
  expect_refusal(too_many, v1::ERROR_CODE_LIMIT);
  for (double tolerance : {1e-13, 1e-3, -1e-8, std::nan("")}) {
    auto bad_tolerance = stream_request(8, 0, 1);
    bad_tolerance.mutable_stream_request()->set_tolerance(tolerance);
    expect_refusal(bad_tolerance, v1::ERROR_CODE_INVALID_ARGUMENT);
  }
  service_->begin_draining();
  expect_refusal(stream_request(7, 0, 1), v1::ERROR_CODE_OVERLOADED);
  EXPECT_EQ(open_slots(), 0);
}

TEST_F(StreamProtocolTest, StreamLimitsPerConnectionAndPerServer) {
  restart([](ServerLimits& limits) {
    limits.max_streams_per_connection = 2;
    limits.max_streams = 3;
  });
  driver_->client(stream_request(1, 0, 1));
  driver_->client(stream_request(2, 0, 1));
  driver_->take();
  expect_refusal(stream_request(3, 0, 1), v1::ERROR_CODE_OVERLOADED);
  Driver other(*service_);
  other.client(stream_request(1, 0, 1));
  ASSERT_EQ(other.take().at(0).kind_case(), v1::ServerMessage::kModelInfo);
  other.client(stream_request(2, 0, 1));
  auto got = other.take();
  ASSERT_EQ(got.size(), 1u);
  expect_error(got[0], v1::ERROR_CODE_OVERLOADED, 2);
  EXPECT_NE(got[0].error().message().find("server at its limit of 3"), std::string::npos) << got[0].error().message();
  EXPECT_EQ(open_slots(), 3);
}

// One address cannot take every stream slot (issue 21: 1024 slow streams from one address locked
// everyone out): its share is max_streams_per_address; another address still opens streams.
TEST_F(StreamProtocolTest, StreamsArePerAddressShares) {
  restart([](ServerLimits& limits) {
    limits.max_streams_per_address = 3;
    limits.max_streams = 8;
  });
  Driver second_connection(*service_);  // the same address as driver_
  driver_->client(stream_request(1, 0, 1));
  driver_->client(stream_request(2, 0, 1));
  second_connection.client(stream_request(1, 0, 1));
  driver_->take();
  second_connection.take();
  second_connection.client(stream_request(2, 0, 1));
  auto got = second_connection.take();
  ASSERT_EQ(got.size(), 1u);
  expect_error(got[0], v1::ERROR_CODE_OVERLOADED, 2);
  EXPECT_EQ(got[0].error().message(), "at most 3 open streams per client address");
  Driver other_address(*service_, "198.51.100.4");
  other_address.client(stream_request(1, 0, 1));
  ASSERT_EQ(other_address.take().at(0).kind_case(), v1::ServerMessage::kModelInfo);
  EXPECT_EQ(open_slots(), 4);
  // A stream that ends gives its slot back to its address.
  driver_->client(cancel(1));
  driver_->take();
  second_connection.client(stream_request(3, 0, 1));
  ASSERT_EQ(second_connection.take().at(0).kind_case(), v1::ServerMessage::kModelInfo);
}

TEST_F(StreamProtocolTest, StreamOpensTakeRateLimiterTokens) {
  restart([](ServerLimits& limits) {
    limits.requests_per_second = 0.001;
    limits.request_burst = 1;
  });
  driver_->client(stream_request(1, 0, 0));
  ASSERT_EQ(driver_->take().at(0).kind_case(), v1::ServerMessage::kModelInfo);
  expect_refusal(stream_request(2, 0, 0), v1::ERROR_CODE_OVERLOADED);
  EXPECT_EQ(service_->metrics().rate_limited.load(), 1u);
}

TEST_F(StreamProtocolTest, ReusingAnOpenIdEndsThatStreamAndDropsItsLateBand) {
  Driver& d = *driver_;
  d.client(stream_request(5, 0, 3));
  d.take();
  ASSERT_EQ(d.jobs.size(), 1u);
  const BandJob old_job = d.jobs.front();
  d.jobs.clear();
  d.client(stream_request(5, 0, 3));
  auto got = d.take();
  ASSERT_EQ(got.size(), 1u);
  expect_error(got[0], v1::ERROR_CODE_INVALID_ARGUMENT, 5);
  EXPECT_EQ(d.protocol.open_streams(), 0u);
  EXPECT_FALSE(old_job.run().has_value()) << "a job of an ended stream must not compute";
  d.client(stream_request(5, 0, 0));  // a new stream under the same id
  d.take();
  ASSERT_EQ(d.jobs.size(), 1u);
  const BandJob new_job = d.jobs.front();
  EXPECT_NE(new_job.stream.serial, old_job.stream.serial);
  // The old stream's band, arriving late, must not reach the new stream.
  v1::ServerMessage late;
  late.mutable_band()->set_stream_id(5);
  d.perform(d.protocol.band_computed(old_job, BandReady{std::make_shared<const std::string>(late.SerializeAsString()), 1}));
  EXPECT_TRUE(d.take().empty());
  d.run_jobs();
  got = d.take();
  ASSERT_EQ(got.size(), 2u);
  EXPECT_EQ(got[0].kind_case(), v1::ServerMessage::kBand);
  EXPECT_EQ(got[1].kind_case(), v1::ServerMessage::kEndOfStream);
}

TEST_F(StreamProtocolTest, CancelEndsWithCancelledEndOfStreamAndUnknownIdsAreNotFoundWithoutId) {
  Driver& d = *driver_;
  d.client(stream_request(3, 0, 10));
  d.take();
  d.run_one();  // bands 0 and 1, then the cancel
  d.run_one();
  EXPECT_EQ(d.take().size(), 2u);
  d.client(cancel(3));
  auto got = d.take();
  ASSERT_EQ(got.size(), 1u);
  ASSERT_EQ(got[0].kind_case(), v1::ServerMessage::kEndOfStream);
  EXPECT_TRUE(got[0].end_of_stream().cancelled());
  EXPECT_EQ(got[0].end_of_stream().bands_sent(), 2u);
  d.run_jobs();  // band 2's job, submitted before the cancel, sends nothing
  EXPECT_TRUE(d.take().empty());
  EXPECT_EQ(service_->metrics().streams_cancelled.load(), 1u);
  d.client(cancel(3));
  got = d.take();
  ASSERT_EQ(got.size(), 1u);
  expect_error(got[0], v1::ERROR_CODE_NOT_FOUND, std::nullopt);
  d.client(update(9, 2));
  got = d.take();
  ASSERT_EQ(got.size(), 1u);
  expect_error(got[0], v1::ERROR_CODE_NOT_FOUND, std::nullopt);
}

TEST_F(StreamProtocolTest, CancelWhileABandIsComputingDropsThatBand) {
  Driver& d = *driver_;
  d.client(stream_request(3, 0, 10));
  d.take();
  ASSERT_EQ(d.jobs.size(), 1u);
  const BandJob job = d.jobs.front();
  d.jobs.clear();
  d.client(cancel(3));
  auto got = d.take();
  ASSERT_EQ(got.size(), 1u);
  EXPECT_EQ(got[0].end_of_stream().bands_sent(), 0u);
  EXPECT_FALSE(job.run().has_value());
  EXPECT_EQ(d.cancelled_timers, std::vector<std::uint32_t>{3});
}

TEST_F(StreamProtocolTest, UpdateRaisesOrLowersTheLastBandAndRefusesAboveMaxBandLeavingTheStream) {
  Driver& d = *driver_;
  d.client(stream_request(4, 0, 1));
  d.take();
  d.client(update(4, 30));
  auto got = d.take();
  ASSERT_EQ(got.size(), 1u);
  expect_error(got[0], v1::ERROR_CODE_LIMIT, std::nullopt);
  EXPECT_EQ(d.protocol.open_streams(), 1u);
  d.client(update(4, 3));
  d.run_jobs();
  got = d.take();
  ASSERT_EQ(got.size(), 5u);
  for (std::uint32_t b = 0; b < 4; ++b) EXPECT_EQ(got[b].band().band(), b);
  EXPECT_EQ(got[4].end_of_stream().bands_sent(), 4u);

  d.client(stream_request(6, 2, 9));
  d.take();
  d.run_jobs();  // all of 2..9
  d.take();
  d.client(stream_request(8, 2, 9));
  d.take();
  BandJob pending = d.jobs.front();
  d.jobs.clear();
  d.client(update(8, 1));  // below the next band (2): the stream ends at once
  got = d.take();
  ASSERT_EQ(got.size(), 1u);
  ASSERT_EQ(got[0].kind_case(), v1::ServerMessage::kEndOfStream);
  EXPECT_FALSE(got[0].end_of_stream().cancelled());
  EXPECT_EQ(got[0].end_of_stream().bands_sent(), 0u);
  EXPECT_FALSE(pending.run().has_value());
}

TEST_F(StreamProtocolTest, GetModelInfoAnswersOrIsNotFoundWithoutId) {
  driver_->client(model_info(kModel));
  auto got = driver_->take();
  ASSERT_EQ(got.size(), 1u);
  EXPECT_EQ(got[0].model_info().id(), kModel);
  EXPECT_EQ(got[0].model_info().max_band(), 24u);
  driver_->client(model_info("nope"));
  got = driver_->take();
  ASSERT_EQ(got.size(), 1u);
  expect_error(got[0], v1::ERROR_CODE_NOT_FOUND, std::nullopt);
}

TEST_F(StreamProtocolTest, MalformedFramesAreProtocolErrorsUntilTheSixteenthCloses1008) {
  Driver& d = *driver_;
  d.client(stream_request(1, 0, 3));
  d.take();
  d.frame("hello", false);
  d.frame(std::string("\xff\xff\xff", 3), true);
  d.frame("", true);  // an empty ClientMessage
  auto got = d.take();
  ASSERT_EQ(got.size(), 3u);
  for (const auto& m : got) expect_error(m, v1::ERROR_CODE_PROTOCOL, std::nullopt);
  for (int i = 3; i < kMaxProtocolErrors - 1; ++i) d.frame("x", false);
  EXPECT_FALSE(d.close.has_value());
  EXPECT_EQ(d.protocol.open_streams(), 1u);
  d.frame("x", false);
  ASSERT_TRUE(d.close.has_value());
  EXPECT_EQ(d.close->code, CloseCode::kPolicyViolation);
  EXPECT_STREQ(d.close->reason, "too many malformed frames");
  EXPECT_TRUE(d.protocol.finished());
  EXPECT_EQ(d.protocol.open_streams(), 0u);
  EXPECT_EQ(open_slots(), 0);
  EXPECT_EQ(d.take().size(), static_cast<std::size_t>(kMaxProtocolErrors - 3));
  d.client(stream_request(2, 0, 1));  // after the close: nothing more
  d.run_jobs();
  EXPECT_TRUE(d.take().empty());
  EXPECT_EQ(service_->metrics().websocket_protocol_errors.load(), static_cast<std::uint64_t>(kMaxProtocolErrors));
  EXPECT_EQ(service_->metrics().websocket_messages_received.load(), static_cast<std::uint64_t>(kMaxProtocolErrors + 2));
}

TEST_F(StreamProtocolTest, NextBandWaitsForRoomInTheSendQueue) {
  Driver& d = restart([](ServerLimits& limits) { limits.send_queue_bytes = 1024; });
  auto request = stream_request(1, 6, 8);
  request.mutable_stream_request()->set_encoding(v1::ENCODING_FLOAT64);  // band 6: > 1 KiB
  d.client(request);
  d.run_jobs();
  auto got = d.take();
  ASSERT_EQ(got.size(), 2u);  // ModelInfo, band 6
  EXPECT_GT(d.protocol.queued_bytes(), service_->limits().send_queue_bytes);
  EXPECT_TRUE(d.jobs.empty()) << "no band prepared while the queue is over its bound";
  d.write_all();
  ASSERT_EQ(d.jobs.size(), 1u);
  EXPECT_EQ(d.jobs.front().band, 7);
  EXPECT_EQ(d.protocol.queued_bytes(), 0u);
}

TEST_F(StreamProtocolTest, ControlRepliesPastTwiceTheQueueBoundDropTheClient) {
  Driver& d = restart([](ServerLimits& limits) { limits.send_queue_bytes = 1024; });
  d.client(stream_request(1, 0, 0));
  for (int i = 0; i < 200 && !d.drop; ++i) d.client(model_info(kModel));
  ASSERT_TRUE(d.drop.has_value());
  EXPECT_STREQ(d.drop->reason, "send queue over its bound");
  EXPECT_LE(d.protocol.queued_bytes(), 2 * service_->limits().send_queue_bytes);
  EXPECT_TRUE(d.protocol.finished());
  EXPECT_EQ(open_slots(), 0);
  EXPECT_EQ(service_->metrics().clients_dropped.load(), 1u);
}

TEST_F(StreamProtocolTest, RateSpacesBandsByPayloadOverTheSmallerOfClientAndServerRates) {
  Driver& d = restart([](ServerLimits& limits) { limits.max_stream_bytes_per_second = 10'000; });
  auto request = stream_request(2, 3, 5);
  request.mutable_stream_request()->set_max_bytes_per_second(50'000);  // the server's 10 kB/s wins
  d.client(request);
  const Clock::time_point opened = d.now;
  d.run_jobs();  // band 3 goes at once
  auto got = d.take();
  ASSERT_EQ(got.size(), 2u);
  const std::size_t payload = got[1].band().payload().size();
  EXPECT_TRUE(d.jobs.empty());
  ASSERT_TRUE(d.timer.has_value());
  EXPECT_EQ(d.timer->stream.id, 2u);
  const auto spacing = std::chrono::duration_cast<Clock::duration>(
      std::chrono::duration<double>(static_cast<double>(payload) / 10'000.0));
  EXPECT_EQ(d.timer->deadline, opened + spacing);
  // A stale timer (another serial) is ignored; the real one lets band 4 go.
  d.perform(d.protocol.timer_fired(StreamRef{2, d.timer->stream.serial + 1}));
  EXPECT_TRUE(d.jobs.empty());
  d.now = d.timer->deadline;
  d.fire_timer();
  ASSERT_EQ(d.jobs.size(), 1u);
  EXPECT_EQ(d.jobs.front().band, 4);
  // An update to 0 (no client limit) leaves the server's cap in force.
  d.client(update(2, 5, 0));
  d.run_jobs();
  EXPECT_EQ(d.take().size(), 1u);  // band 4
  ASSERT_TRUE(d.timer.has_value());
  EXPECT_GT(d.timer->deadline, d.now);
}

TEST_F(StreamProtocolTest, ClientRateAloneSpacesBandsUntilAnUpdateLiftsIt) {
  Driver& d = *driver_;  // no server cap in the test limits
  auto request = stream_request(2, 3, 5);
  request.mutable_stream_request()->set_max_bytes_per_second(1'000);
  d.client(request);
  d.now += std::chrono::seconds(1000);  // band 3 is found late: spacing counts from its sending
  d.run_jobs();
  auto got = d.take();
  ASSERT_EQ(got.size(), 2u);  // ModelInfo, band 3
  ASSERT_TRUE(d.timer.has_value());
  const auto spacing = std::chrono::duration_cast<Clock::duration>(
      std::chrono::duration<double>(static_cast<double>(got[1].band().payload().size()) / 1'000.0));
  EXPECT_EQ(d.timer->deadline, d.now + spacing);
  d.client(update(2, 5, 0));  // 0: no client limit, and no server cap either
  d.fire_timer();
  d.run_jobs();
  got = d.take();
  ASSERT_EQ(got.size(), 3u);  // bands 4 and 5 without waiting, EndOfStream
  EXPECT_EQ(got[1].band().band(), 5u);
  EXPECT_FALSE(d.timer.has_value());
}

TEST_F(StreamProtocolTest, ShutdownAbandonsStreamsAndCloses1001) {
  Driver& d = *driver_;
  d.client(stream_request(1, 0, 5));
  d.client(stream_request(2, 0, 5));
  d.take();
  EXPECT_EQ(open_slots(), 2);
  d.perform(d.protocol.shutdown());
  ASSERT_TRUE(d.close.has_value());
  EXPECT_EQ(d.close->code, CloseCode::kGoingAway);
  EXPECT_STREQ(d.close->reason, "server shutting down");
  EXPECT_TRUE(d.take().empty()) << "abandoned streams get no EndOfStream";
  EXPECT_EQ(open_slots(), 0);
  d.run_jobs();  // their queued jobs do not compute
  EXPECT_TRUE(d.take().empty());
  EXPECT_TRUE(d.protocol.shutdown().empty());
}

TEST_F(StreamProtocolTest, RefusedJobFailsTheStreamAndStallOrTransportLossEndIt) {
  Driver& d = *driver_;
  d.client(stream_request(1, 0, 5));
  d.take();
  const BandJob job = d.jobs.front();
  d.jobs.clear();
  d.perform(d.protocol.job_refused(job));
  auto got = d.take();
  ASSERT_EQ(got.size(), 1u);
  expect_error(got[0], v1::ERROR_CODE_OVERLOADED, 1);
  EXPECT_EQ(open_slots(), 0);

  d.client(stream_request(2, 0, 5));
  d.perform(d.protocol.send_stalled());
  ASSERT_TRUE(d.drop.has_value());
  EXPECT_STREQ(d.drop->reason, "no write progress within send_stall_timeout");
  EXPECT_EQ(open_slots(), 0);

  Driver other(*service_);
  other.client(stream_request(1, 0, 5));
  EXPECT_EQ(open_slots(), 1);
  other.protocol.transport_closed();
  EXPECT_TRUE(other.protocol.finished());
  EXPECT_EQ(open_slots(), 0);
  EXPECT_TRUE(other.protocol.send_stalled().empty()) << "a cut transport is not dropped twice";
}

// ---- the final mesh (StreamRequest.final_mesh) ----

v1::ClientMessage final_mesh_request(std::uint32_t id, std::uint32_t first, std::uint32_t last, int bits = 0,
                                     const char* model = kModel) {
  v1::ClientMessage m = stream_request(id, first, last, model);
  wire::set_final_mesh_request(bits, *m.mutable_stream_request());
  return m;
}

TriangleMesh decoded(const v1::ServerMessage& m, int bits) {
  EXPECT_EQ(m.kind_case(), v1::ServerMessage::kFinalMesh) << m.ShortDebugString().substr(0, 200);
  auto mesh = wire::final_mesh_from_proto(m.final_mesh(), bits, MeshLimits{});
  EXPECT_TRUE(mesh.ok()) << (mesh ? "" : mesh.error().message);
  return mesh ? *mesh : TriangleMesh{};
}

TEST_F(StreamProtocolTest, FinalMeshComesAfterTheLastBandBeforeEndOfStreamAndIsKeptForTheNextViewer) {
  Driver& d = *driver_;
  d.client(final_mesh_request(3, 0, 3));
  d.run_jobs();
  auto got = d.take();
  ASSERT_EQ(got.size(), 7u);  // ModelInfo, bands 0..3, FinalMesh, EndOfStream
  std::uint64_t payload = 0;
  for (std::size_t i = 1; i <= 4; ++i) {
    ASSERT_EQ(got[i].kind_case(), v1::ServerMessage::kBand);
    payload += got[i].band().payload().size();
  }
  const v1::FinalMesh final = got[5].final_mesh();  // a copy: `got` is taken again below
  EXPECT_EQ(final.stream_id(), 3u);
  EXPECT_EQ(final.model_id(), kModel);
  EXPECT_EQ(final.selection_hash(), "");
  EXPECT_EQ(final.position_bits(), 0u);
  const ModelPtr model = service_->catalog().find(kModel);
  EXPECT_EQ(chihat::test::canonical_faces(decoded(got[5], 0)), chihat::test::canonical_faces(*model->mesh)) << "lossless: exact";
  ASSERT_EQ(got[6].kind_case(), v1::ServerMessage::kEndOfStream);
  EXPECT_EQ(got[6].end_of_stream().bands_sent(), 4u);
  EXPECT_EQ(got[6].end_of_stream().bytes_sent(), payload) << "band payloads only, as in protocol 1.0";
  EXPECT_EQ(service_->metrics().final_meshes_sent.load(), 1u);
  EXPECT_EQ(service_->metrics().final_mesh_bytes.load(), final.draco().size());
  EXPECT_EQ(service_->metrics().final_mesh_encodes.load(), 1u);

  // The next viewer's job finds the encoding kept: the store lane answers, nothing is encoded.
  d.client(final_mesh_request(4, 3, 3));
  d.run_one();  // band 3
  ASSERT_EQ(d.jobs.size(), 1u);
  EXPECT_TRUE(d.jobs.front().final_mesh);
  auto kept = d.jobs.front().run_if_stored();
  ASSERT_TRUE(kept && kept->ok());
  d.run_jobs();
  got = d.take();
  ASSERT_EQ(got.size(), 4u);
  EXPECT_EQ(got[2].final_mesh().draco(), final.draco());
  EXPECT_EQ(service_->metrics().final_mesh_encodes.load(), 1u);
  EXPECT_EQ(service_->final_mesh_stats().entries, 1u);

  // Another bit count is another encoding: quantized, within its step of the exact corners.
  d.client(final_mesh_request(5, 0, 0, 12));
  d.run_jobs();
  got = d.take();
  ASSERT_EQ(got.size(), 4u);
  EXPECT_EQ(got[2].final_mesh().position_bits(), 12u);
  EXPECT_EQ(decoded(got[2], 12).triangles.size(), model->mesh->triangles.size());
  EXPECT_EQ(service_->metrics().final_mesh_encodes.load(), 2u);
}

TEST_F(StreamProtocolTest, FinalMeshOfASelectionIsExactlyItsTriangles) {
  Driver& d = *driver_;
  v1::ClientMessage request = final_mesh_request(2, 0, 2, 0, "knight-1k");
  auto* list = request.mutable_stream_request()->mutable_selection()->mutable_triangles();
  for (std::uint32_t t : {7u, 3u, 500u, 501u}) list->add_indices(t);
  auto* range = list->add_ranges();
  range->set_begin(100);
  range->set_end(300);
  d.client(request);
  d.run_jobs();
  auto got = d.take();
  ASSERT_EQ(got.size(), 6u);  // ModelInfo, bands 0..2, FinalMesh, EndOfStream
  const v1::FinalMesh& final = got[4].final_mesh();
  EXPECT_FALSE(final.selection_hash().empty());
  EXPECT_EQ(final.selection_hash(), got[1].band().selection_hash());
  std::vector<std::uint32_t> selected = {3, 7, 500, 501};
  for (std::uint32_t t = 100; t < 300; ++t) selected.push_back(t);
  const TriangleMesh mesh = decoded(got[4], 0);
  EXPECT_EQ(final.triangle_count(), selected.size());
  const ModelPtr model = service_->catalog().find("knight-1k");
  EXPECT_EQ(chihat::test::canonical_faces(mesh), chihat::test::canonical_faces(*model->mesh, selected));
  EXPECT_LT(mesh.vertices.size(), model->mesh->vertices.size()) << "only the vertices the selection uses";
}

TEST_F(StreamProtocolTest, NoFinalMeshAfterACancelOrAnEarlyEnd) {
  Driver& d = *driver_;
  // Cancelled while the final mesh's job is out: its result is dropped.
  d.client(final_mesh_request(1, 0, 1));
  d.run_one();
  d.run_one();
  ASSERT_EQ(d.jobs.size(), 1u);
  const BandJob final_job = d.jobs.front();
  EXPECT_TRUE(final_job.final_mesh);
  EXPECT_EQ(final_job.band, 1) << "it carries the band it follows";
  d.jobs.clear();
  d.take();
  d.client(cancel(1));
  auto got = d.take();
  ASSERT_EQ(got.size(), 1u);
  EXPECT_TRUE(got[0].end_of_stream().cancelled());
  EXPECT_FALSE(final_job.run().has_value());

  // Lowered below the next band: ends at once, no final mesh.
  d.client(final_mesh_request(2, 0, 6));
  d.run_one();  // band 0
  d.jobs.clear();
  d.take();
  d.client(update(2, 0));
  got = d.take();
  ASSERT_EQ(got.size(), 1u);
  ASSERT_EQ(got[0].kind_case(), v1::ServerMessage::kEndOfStream);
  EXPECT_EQ(got[0].end_of_stream().bands_sent(), 1u);

  // Raised while the final mesh is being encoded: the new bands, then the mesh. An unchanged
  // last band once every band is sent lowers nothing: the mesh still comes.
  d.client(final_mesh_request(3, 0, 1));
  d.run_one();
  d.run_one();
  ASSERT_TRUE(d.jobs.front().final_mesh);
  d.client(update(3, 2));
  d.run_one();  // the final mesh, held
  ASSERT_EQ(d.jobs.size(), 1u);
  EXPECT_FALSE(d.jobs.front().final_mesh);
  EXPECT_EQ(d.jobs.front().band, 2);
  d.run_one();  // band 2, then the held mesh
  got = d.take();
  ASSERT_EQ(got.size(), 6u);
  EXPECT_EQ(got[3].band().band(), 2u);
  EXPECT_EQ(got[4].kind_case(), v1::ServerMessage::kFinalMesh);
  EXPECT_EQ(got[5].end_of_stream().bands_sent(), 3u);
  d.client(final_mesh_request(4, 0, 0));
  d.run_one();
  d.client(update(4, 0));
  d.run_jobs();
  got = d.take();
  ASSERT_EQ(got.size(), 4u);
  EXPECT_EQ(got[2].kind_case(), v1::ServerMessage::kFinalMesh);
  EXPECT_EQ(service_->metrics().final_meshes_sent.load(), 2u);
}

TEST_F(StreamProtocolTest, FinalMeshLimitsAndBadBitsAreErrors) {
  auto bad_bits = final_mesh_request(1, 0, 1);
  bad_bits.mutable_stream_request()->set_final_mesh_position_bits(31);
  expect_refusal(bad_bits, v1::ERROR_CODE_INVALID_ARGUMENT);
  // Bits without final_mesh ask for nothing and are not checked.
  auto bits_only = stream_request(2, 0, 0);
  bits_only.mutable_stream_request()->set_final_mesh_position_bits(99);
  driver_->client(bits_only);
  driver_->run_jobs();
  auto got = driver_->take();
  ASSERT_EQ(got.size(), 3u);
  EXPECT_EQ(got[2].kind_case(), v1::ServerMessage::kEndOfStream);

  restart([](ServerLimits& limits) { limits.max_final_mesh_triangles = 3; });
  expect_refusal(final_mesh_request(1, 0, 1), v1::ERROR_CODE_LIMIT);  // the tetrahedron has 4

  Driver& d = restart([](ServerLimits& limits) { limits.max_final_mesh_bytes = 16; });
  d.client(final_mesh_request(5, 0, 1));
  d.run_jobs();
  got = d.take();
  ASSERT_EQ(got.size(), 4u);  // ModelInfo, bands 0 and 1, the Error that ends the stream
  expect_error(got[3], v1::ERROR_CODE_LIMIT, 5u);
  EXPECT_NE(got[3].error().message().find("max_final_mesh_bytes 16"), std::string::npos) << got[3].error().message();
  EXPECT_EQ(d.protocol.open_streams(), 0u);
  EXPECT_EQ(open_slots(), 0);
}

TEST_F(StreamProtocolTest, FinalMeshWaitsForItsOwnBytesAtTheStreamRate) {
  Driver& d = *driver_;
  auto request = final_mesh_request(6, 2, 2);
  request.mutable_stream_request()->set_max_bytes_per_second(1'000);
  d.client(request);
  d.run_one();  // band 2 at once; its spacing holds the final mesh's job
  auto got = d.take();
  ASSERT_EQ(got.size(), 2u);
  const auto per_byte = [](std::size_t bytes) {
    return std::chrono::duration_cast<Clock::duration>(std::chrono::duration<double>(static_cast<double>(bytes) / 1'000.0));
  };
  const Clock::time_point band_sent = d.now;
  ASSERT_TRUE(d.timer.has_value());
  EXPECT_EQ(d.timer->deadline, band_sent + per_byte(got[1].band().payload().size()));
  d.now = d.timer->deadline;
  d.fire_timer();
  ASSERT_EQ(d.jobs.size(), 1u);
  d.run_one();  // encoded: it leaves once its own bytes are paid for
  EXPECT_TRUE(d.take().empty());
  ASSERT_TRUE(d.timer.has_value());
  const std::size_t draco = service_->final_mesh_stats().bytes;
  EXPECT_EQ(d.timer->deadline, d.now + per_byte(draco));
  d.now = d.timer->deadline;
  d.fire_timer();
  got = d.take();
  ASSERT_EQ(got.size(), 2u);
  EXPECT_EQ(got[0].final_mesh().draco().size(), draco);
  EXPECT_EQ(got[1].kind_case(), v1::ServerMessage::kEndOfStream);
}

}  // namespace
}  // namespace chihat::server
