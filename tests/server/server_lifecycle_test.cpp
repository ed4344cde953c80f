// The real server's back-pressure and end of life: a stuck client dropped while others are
// served, shutdown closing open streams (in process), and SIGTERM on a child chihat-server.
#include <gtest/gtest.h>

#include <signal.h>

#include <atomic>
#include <chrono>
#include <future>
#include <map>
#include <optional>
#include <thread>

#include <boost/asio/connect.hpp>
#include <boost/asio/io_context.hpp>
#include <boost/asio/ip/tcp.hpp>
#include <boost/beast/core.hpp>
#include <boost/beast/http.hpp>
#include <boost/beast/websocket.hpp>

#include "live_server.hpp"
#include "support/child_process.hpp"

namespace chihat::server {
namespace {

using namespace test::net_test_names;
using test::collect;
using test::LiveServer;

TEST(LiveServer, StuckClientIsDroppedAndOthersAreServed) {
  ServerLimits limits = test::test_limits();
  limits.send_queue_bytes = 16 << 10;
  limits.send_stall_timeout = 1s;
  LiveServer server(test::test_options(limits));
  // A client that never reads, with a small receive window: the server's writes stop making
  // progress once the socket buffers are full.
  WsClient stuck(server.port(), "chihat.v1", 4096);
  ASSERT_TRUE(stuck.open());
  for (std::uint32_t id = 1; id <= 16; ++id) ASSERT_FALSE(stuck.send(stream_request(id, "icosphere2", 0, 24)));
  WsClient healthy(server.port());
  ASSERT_TRUE(healthy.open());
  ASSERT_FALSE(healthy.send(stream_request(1, "tetrahedron", 0, 3)));
  EXPECT_TRUE(collect(healthy, {1})[1].end.has_value());
  const auto deadline = Clock::now() + 20s;
  while (server.service().metrics().clients_dropped.load() == 0 && Clock::now() < deadline) std::this_thread::sleep_for(50ms);
  EXPECT_EQ(server.service().metrics().clients_dropped.load(), 1u);
  EXPECT_LT(server.service().metrics().bands_sent.load(), 16u * 25u) << "back-pressure stopped production";
  const auto wait_closed = Clock::now() + 5s;
  while (server.service().metrics().streams_open.load() != 0 && Clock::now() < wait_closed) std::this_thread::sleep_for(20ms);
  EXPECT_EQ(server.service().metrics().streams_open.load(), 0);
}

TEST(LiveServer, ShutdownClosesOpenStreamsWithGoingAway) {
  LiveServer server;
  WsClient a(server.port()), b(server.port());
  ASSERT_TRUE(a.open());
  ASSERT_TRUE(b.open());
  ASSERT_FALSE(a.send(stream_request(1, "icosphere2", 0, 24, v1::ENCODING_FLOAT64, 500)));
  ASSERT_FALSE(b.send(stream_request(1, "knight-1k", 0, 24, v1::ENCODING_FLOAT64, 500)));
  ASSERT_TRUE(a.receive().has_value());
  ASSERT_TRUE(b.receive().has_value());
  std::future<std::chrono::milliseconds> stopped = std::async(std::launch::async, [&] { return server.stop(); });
  EXPECT_EQ(a.read_until_closed(), static_cast<int>(websocket::close_code::going_away));
  EXPECT_EQ(b.read_until_closed(), static_cast<int>(websocket::close_code::going_away));
  ASSERT_EQ(stopped.wait_for(10s), std::future_status::ready);
  EXPECT_LT(stopped.get(), test::test_limits().shutdown_timeout * 2);
  EXPECT_FALSE(server.service().ready());
  EXPECT_EQ(server.service().metrics().streams_open.load(), 0);
  EXPECT_TRUE(http_request(server.port(), http::verb::get, "/healthz").ec) << "no longer accepting";
}

// chihat-server as a child process: the printed port, a stream, SIGTERM, exit status 0.
TEST(ServerProcess, SigtermWithAnOpenStreamExitsCleanly) {
  test::ModelDirectory dir;
  chihat::test::ChildProcess server(chihat::test::command_line(
      CHIHAT_SERVER_PATH, {"--models", dir.path().string(), "--port", "0", "--listen", "127.0.0.1", "--log-level", "warn",
                           "--shutdown-timeout", "3", "--workers", "2"}));
  const std::uint16_t port = server.wait_listening();
  ASSERT_NE(port, 0) << "chihat-server did not print its listening line";
  {
    WsClient client(static_cast<std::uint16_t>(port));
    ASSERT_TRUE(client.open());
    ASSERT_FALSE(client.send(stream_request(1, "knight-1k", 0, 20, v1::ENCODING_FLOAT64, 1000)));
    auto info = client.receive();
    ASSERT_TRUE(info && info->has_model_info());
    ASSERT_EQ(kill(server.pid(), SIGTERM), 0);
    EXPECT_EQ(client.read_until_closed(), static_cast<int>(websocket::close_code::going_away));
  }
  EXPECT_EQ(server.wait_exit(10s), 0) << "chihat-server did not exit cleanly after SIGTERM";
}

}  // namespace
}  // namespace chihat::server
