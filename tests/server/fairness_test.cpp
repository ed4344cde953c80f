// Cancellation and fairness under hostile clients (issue 21; docs/RELIABILITY.md, "Cancellation
// and fairness"): HTTP computations whose clients left are dropped unrun, a request for stored
// bands is answered however busy the computation threads are, and one address gets a share — of
// queued computations, of connections — not the whole server. A second client address is
// 127.0.0.2 (Linux routes all of 127/8 to the loopback).
//
// The computation threads are made busy with real jobs of the real pool that wait on a gate, so
// what "waits behind the computations" is observed (queue lengths, counters), never timed.
#include <gtest/gtest.h>

#include <chrono>
#include <future>
#include <memory>
#include <string>
#include <thread>
#include <vector>

#include "hostile_server.hpp"

namespace chihat::server {
namespace {

using namespace test::net_test_names;
using test::HostileServer;
using test::RawTcp;

// Occupies every computation thread of `pool` until release() (or destruction).
class BusyWorkers {
 public:
  explicit BusyWorkers(ComputePool& pool) : pool_(pool), gate_(release_.get_future().share()) {
    for (int i = 0; i < pool.workers(); ++i) {
      EXPECT_TRUE(pool.submit([gate = gate_] { gate.wait(); }, "test"));
    }
    wait_for([&] { return pool_.running() == static_cast<std::size_t>(pool_.workers()); });
  }
  ~BusyWorkers() { release(); }
  void release() {
    if (!released_) release_.set_value();
    released_ = true;
  }
  // Polls `done` until it holds or 20 s pass; false then.
  template <class F>
  static bool wait_for(F done) {
    const auto deadline = Clock::now() + 20s;
    while (!done()) {
      if (Clock::now() > deadline) return false;
      std::this_thread::sleep_for(5ms);
    }
    return true;
  }

 private:
  ComputePool& pool_;
  std::promise<void> release_;
  std::shared_future<void> gate_;
  bool released_ = false;
};

std::string get(const std::string& target) { return "GET " + target + " HTTP/1.1\r\nHost: 127.0.0.1\r\n\r\n"; }

// A new connection (from `source`, or 127.0.0.1) that has sent GET `target`.
std::unique_ptr<RawTcp> sent_get(std::uint16_t port, const std::string& target, const char* source = nullptr) {
  auto connection = std::make_unique<RawTcp>(port, source);
  EXPECT_FALSE(connection->error) << connection->error.message();
  EXPECT_TRUE(connection->send(get(target)));
  return connection;
}

// The start of the reply on `connection` (its status line first).
std::string reply(RawTcp& connection) { return connection.read_some(kTimeout).value_or("").substr(0, 400); }

// `answer` starts with `status` ("HTTP/1.1 200") and holds `message`.
void expect_answer(const std::string& answer, const char* status, const std::string& message = {}) {
  EXPECT_EQ(answer.rfind(status, 0), 0u) << answer.substr(0, 400);
  EXPECT_NE(answer.find(message), std::string::npos) << answer.substr(0, 400);
}

// A server whose limits are the tests' with one changed by `change`.
template <class F>
std::unique_ptr<HostileServer> server_with(F change) {
  ServerLimits limits = test::test_limits();
  change(limits);
  return std::make_unique<HostileServer>(limits);
}

// A banded GET with a selection of its own: each one is a new computation.
std::string selection_target(int i) {
  return "/v1/models/knight-1k/bands?from=5&to=6&selection=indices:0.." + std::to_string(400 - i);
}

// The repro, observed instead of timed: 20 banded GETs whose clients close at once fill
// the queue behind two busy workers; a request for stored bands is answered meanwhile, and the 20
// are dropped unrun as their sockets close.
TEST(Fairness, AbandonedHttpComputationsAreDroppedAndStoredAnswersDoNotWait) {
  // All 20 from one address are queued: a share above them.
  auto owned = server_with([](ServerLimits& l) { l.max_queued_computations_per_address = 32; });
  HostileServer& server = *owned;
  Service& service = server.service();
  ComputePool& pool = service.pool();
  const std::string stored = "/v1/models/unit-cube/bands?from=0&to=3";
  const HttpResult first = http_request(server.port(), http::verb::get, stored);
  ASSERT_EQ(first.status(), 200u) << first.response.body();
  const std::uint64_t computed_before = service.metrics().bands_computed.load();
  BusyWorkers busy(pool);
  std::vector<std::unique_ptr<RawTcp>> abandoned;
  for (int i = 0; i < 20; ++i) abandoned.push_back(sent_get(server.port(), selection_target(i)));
  ASSERT_TRUE(BusyWorkers::wait_for([&] { return pool.queued() == 20; })) << pool.queued();
  // Both workers blocked, 20 computations queued: the stored bands come back anyway.
  const HttpResult again = http_request(server.port(), http::verb::get, stored);
  ASSERT_EQ(again.status(), 200u) << again.response.body();
  EXPECT_EQ(again.response.body(), first.response.body());
  EXPECT_EQ(pool.running(), 2u);
  EXPECT_EQ(pool.queued(), 20u);
  EXPECT_GE(service.metrics().http_store_answers.load(), 1u);
  // A WebSocket stream of stored bands too: after_row streams bands 0..3 of unit-cube, stored by
  // the first request, while both workers are still blocked.
  server.after_row("stored bands streamed while the workers are busy");
  EXPECT_EQ(pool.running(), 2u);
  // The 20 clients leave: their computations are dropped while the workers are still blocked.
  abandoned.clear();
  EXPECT_TRUE(BusyWorkers::wait_for([&] { return pool.queued() == 0; })) << pool.queued();
  EXPECT_EQ(pool.cancelled_jobs(), 20u);
  EXPECT_EQ(service.metrics().http_abandoned.load(), 20u);
  busy.release();
  server.after_row("20 abandoned banded GETs behind busy workers");
  EXPECT_EQ(service.metrics().bands_computed.load(), computed_before) << "a dropped computation ran";
  const std::string text = service.metrics_text();
  EXPECT_NE(text.find("chihat_compute_cancelled_total 20"), std::string::npos);
}

// Two requesters of the same computation (single flight in the cache): one leaving drops only its
// own job; the other still gets the bands.
TEST(Fairness, ASharedComputationGoesOnWhileOneRequesterRemains) {
  HostileServer server;
  ComputePool& pool = server.service().pool();
  BusyWorkers busy(pool);
  auto leaving = sent_get(server.port(), selection_target(0));
  auto staying = sent_get(server.port(), selection_target(0), "127.0.0.2");
  ASSERT_TRUE(BusyWorkers::wait_for([&] { return pool.queued() == 2; }));
  leaving->close();
  ASSERT_TRUE(BusyWorkers::wait_for([&] { return pool.cancelled_jobs() == 1; }));
  EXPECT_EQ(pool.queued(), 1u);
  busy.release();
  expect_answer(reply(*staying), "HTTP/1.1 200");
  server.after_row("shared computation, one requester gone");
}

// One address queues at most max_queued_computations_per_address computations; another address
// is still queued (and then served).
TEST(Fairness, OneAddressCannotQueueMoreThanItsShare) {
  auto owned = server_with([](ServerLimits& l) { l.max_queued_computations_per_address = 3; });
  HostileServer& server = *owned;
  ComputePool& pool = server.service().pool();
  BusyWorkers busy(pool);
  std::vector<std::unique_ptr<RawTcp>> queued;
  for (int i = 0; i < 3; ++i) queued.push_back(sent_get(server.port(), selection_target(i)));
  ASSERT_TRUE(BusyWorkers::wait_for([&] { return pool.queued_for("127.0.0.1") == 3; }));
  expect_answer(sent_get(server.port(), selection_target(3))->read_all(kTimeout), "HTTP/1.1 503",
                "too many computations queued from this address (at most 3); retry later");
  EXPECT_EQ(server.service().metrics().http_compute_refused.load(), 1u);
  auto other = sent_get(server.port(), selection_target(4), "127.0.0.2");
  ASSERT_TRUE(BusyWorkers::wait_for([&] { return pool.queued_for("127.0.0.2") == 1; }));
  busy.release();
  expect_answer(reply(*other), "HTTP/1.1 200");
  server.after_row("one address over its queue share");
}

// Idle connections of one address take at most max_connections_per_address slots (issue 21: 1030
// idle connections locked everyone out); another address is served.
TEST(Fairness, OneAddressCannotHoldEveryConnection) {
  auto owned = server_with([](ServerLimits& l) { l.max_connections_per_address = 4; });
  HostileServer& server = *owned;
  std::vector<std::unique_ptr<RawTcp>> idle;
  for (int i = 0; i < 4; ++i) idle.push_back(std::make_unique<RawTcp>(server.port()));
  ASSERT_TRUE(BusyWorkers::wait_for([&] { return server.service().connection_shares().held("127.0.0.1") == 4; }));
  expect_answer(sent_get(server.port(), "/healthz")->read_all(kTimeout), "HTTP/1.1 503",
                "too many connections from this address (at most 4); retry later");
  EXPECT_GE(server.service().metrics().connections_refused_address.load(), 1u);
  expect_answer(reply(*sent_get(server.port(), "/healthz", "127.0.0.2")), "HTTP/1.1 200");
  // A refused connection holds no slot; closing the idle ones frees theirs.
  EXPECT_EQ(server.service().connection_shares().held("127.0.0.1"), 4u);
  idle.clear();
  ASSERT_TRUE(BusyWorkers::wait_for([&] { return server.service().connection_shares().held("127.0.0.1") == 0; }));
  server.after_row("one address holding its share of connections");
}

}  // namespace
}  // namespace chihat::server
