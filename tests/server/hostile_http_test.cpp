// The HTTP and connection half of the network bad-input catalogue (docs/RELIABILITY.md, "Bad
// input catalogue"; the WebSocket rows are in hostile_network_test.cpp): missing and wrong
// tokens, slow-loris headers, a client that never reads, a flood of connections past the limit
// and hostile query strings and headers. After EACH row the server still answers /healthz and
// streams bands 0..3 of unit-cube equal to the library's values (HostileServer::after_row).
#include <gtest/gtest.h>

#include <poll.h>
#include <sys/socket.h>
#include <unistd.h>

#include <atomic>
#include <chrono>
#include <cmath>
#include <filesystem>
#include <fstream>
#include <future>
#include <optional>
#include <string>
#include <thread>
#include <vector>

#include <boost/asio/connect.hpp>
#include <boost/asio/io_context.hpp>
#include <boost/asio/ip/tcp.hpp>
#include <boost/asio/write.hpp>
#include <boost/beast/core.hpp>
#include <boost/beast/http.hpp>
#include <boost/beast/websocket.hpp>
#include <nlohmann/json.hpp>

#include "chihat/bands/bands.hpp"
#include "hostile_server.hpp"

namespace chihat::server {
namespace {

using namespace test::net_test_names;
using Ws = test::WsClient;
using test::HostileServer;
using test::RawTcp;
using test::resident_bytes;

// --- Tokens -----------------------------------------------------------------------------------------

TEST(HostileNetwork, WritesWithoutTheRightTokenAreRefusedAndChangeNothing) {
  HostileServer server;
  std::ifstream in(test::data_dir() / "reference" / "tetrahedron.off", std::ios::binary);
  const std::string tet((std::istreambuf_iterator<char>(in)), std::istreambuf_iterator<char>());
  const std::string before = server.service().catalog().find("unit-cube")->source.content_hash;
  const std::string token = test::kTestToken;
  struct Row {
    const char* name;
    std::optional<std::string> authorization;
    unsigned status = 401;
    std::string code = "unauthorized";
    std::string message = "missing or wrong bearer token";
  };
  const std::vector<Row> tokens = {
      {"no Authorization header", std::nullopt},
      {"empty Authorization", std::string()},
      {"wrong token", "Bearer wrong-token"},
      {"token plus a suffix", "Bearer " + token + "x"},
      {"token minus its last character", "Bearer " + token.substr(0, token.size() - 1)},
      {"token without the Bearer scheme", token},
      {"Basic scheme", "Basic " + token},
      // Beast's parser refuses the NUL before the API sees the header.
      {"token with a NUL appended", "Bearer " + token + std::string(1, '\0'), 400, "bad_request",
       "malformed HTTP request: bad value"},
  };
  for (http::verb method : {http::verb::put, http::verb::patch, http::verb::delete_}) {
    for (const Row& row : tokens) {
      const std::string name = std::string(http::to_string(method)) + ", " + row.name;
      SCOPED_TRACE(name);
      std::vector<std::pair<http::field, std::string>> headers;
      if (row.authorization) headers.emplace_back(http::field::authorization, *row.authorization);
      const std::string body = method == http::verb::put ? tet : method == http::verb::patch ? "{}" : "";
      const HttpResult r = http_request(server.port(), method, "/v1/models/unit-cube", body, headers);
      ASSERT_FALSE(r.ec) << r.ec.message();
      EXPECT_EQ(r.status(), row.status) << r.response.body();
      EXPECT_EQ(r.code(), row.code);
      EXPECT_EQ(r.message(), row.message);
      if (row.status == 401) {
        EXPECT_EQ(r.response[http::field::www_authenticate], "Bearer realm=\"chihat\"");
      }
      auto model = server.service().catalog().find("unit-cube");
      ASSERT_TRUE(model) << "deleted without the token";
      EXPECT_EQ(model->source.content_hash, before) << "replaced without the token";
      server.after_row(name);
    }
  }
}

// --- Slow clients -----------------------------------------------------------------------------------

TEST(HostileNetwork, SlowLorisHeaderIsDroppedWithinTheHeaderTimeoutWhileOthersAreServed) {
  ServerLimits limits = test::test_limits();
  limits.header_timeout = 2s;
  HostileServer server(limits);
  RawTcp loris(server.port());
  ASSERT_FALSE(loris.error);
  const std::string request = "GET /healthz HTTP/1.1\r\nHost: 127.0.0.1\r\nX-Slow: " + std::string(100, 'a');
  const auto start = Clock::now();
  std::atomic<bool> dropped{false};
  auto dripping = std::async(std::launch::async, [&] {
    // One byte per second; the drip ends when the server closes the connection.
    for (char c : request) {
      if (!loris.send(std::string(1, c))) break;
      auto reply = loris.read_some(1000ms);
      if (reply && reply->empty()) break;
    }
    dropped = true;
    return Clock::now() - start;
  });
  // Meanwhile other clients are served.
  std::this_thread::sleep_for(300ms);
  server.after_row("slow-loris header, while it drips");
  ASSERT_EQ(dripping.wait_for(10s), std::future_status::ready);
  const auto took = dripping.get();
  EXPECT_TRUE(dropped.load());
  EXPECT_GE(took, 1500ms);
  EXPECT_LT(took, limits.header_timeout + 2s) << "dropped after "
                                               << std::chrono::duration_cast<std::chrono::milliseconds>(took).count()
                                               << " ms";
  server.after_row("slow-loris header, dropped");
}

TEST(HostileNetwork, ClientThatNeverReadsIsDroppedWithBoundedMemory) {
  ServerLimits limits = test::test_limits();
  limits.send_queue_bytes = 64 << 10;
  limits.send_stall_timeout = 1s;
  HostileServer server(limits);
  const std::size_t resident_before = resident_bytes();
  {
    Ws stuck(server.port(), "chihat.v1", 4096);
    ASSERT_TRUE(stuck.open());
    for (std::uint32_t id = 1; id <= 32; ++id) ASSERT_FALSE(stuck.send(stream_request(id, "knight-1k", 0, 24)));
    server.after_row("client that never reads, while stuck");
    const auto deadline = Clock::now() + 20s;
    while (server.service().metrics().clients_dropped.load() == 0 && Clock::now() < deadline) {
      std::this_thread::sleep_for(50ms);
    }
    EXPECT_EQ(server.service().metrics().clients_dropped.load(), 1u);
  }
  // 32 streams of bands 0..24 of knight-1k are 32 × 0.5 MB of float64 payload; the server queues
  // 64 KiB per connection and stops producing when the queue is full. The cached coefficients
  // (one copy, 0.5 MB) and allocator slack stay far below 32 MiB.
  // Under AddressSanitizer freed blocks stay resident in its quarantine (and every block carries
  // redzones), so resident memory is not the server's own: measured 33.2 MiB there. The bound is
  // the release one (32 MiB) in normal builds.
#if defined(__SANITIZE_ADDRESS__)
  constexpr std::size_t kGrowthBound = std::size_t{96} << 20;
#else
  constexpr std::size_t kGrowthBound = std::size_t{32} << 20;
#endif
  const std::size_t growth = resident_bytes() > resident_before ? resident_bytes() - resident_before : 0;
  EXPECT_LT(growth, kGrowthBound) << "resident grew by " << (growth >> 20) << " MiB";
  const std::uint64_t requested = 32 * encoded_size(BandEncoding::kFloat64, cumulative_size(24));
  EXPECT_LT(server.service().metrics().band_payload_bytes.load(), requested / 2) << "back-pressure stopped production";
  server.after_row("client that never reads, dropped");
}

TEST(HostileNetwork, ConnectionFloodPastTheLimitIsRefusedCleanly) {
  ServerLimits limits = test::test_limits();
  limits.max_connections = 8;
  HostileServer server(limits);
  // 8 idle connections hold every slot (accepted sessions count once the server has seen them).
  std::vector<std::unique_ptr<RawTcp>> idle;
  for (int i = 0; i < 8; ++i) {
    idle.push_back(std::make_unique<RawTcp>(server.port()));
    ASSERT_FALSE(idle.back()->error);
  }
  const auto deadline = Clock::now() + 5s;
  while (server.service().metrics().connections_open.load() < 8 && Clock::now() < deadline) std::this_thread::sleep_for(10ms);
  ASSERT_EQ(server.service().metrics().connections_open.load(), 8);
  // 40 more: each gets a 503 naming the limit, then is closed.
  int refused = 0;
  for (int i = 0; i < 40; ++i) {
    RawTcp extra(server.port());
    ASSERT_FALSE(extra.error);
    ASSERT_TRUE(extra.send("GET /healthz HTTP/1.1\r\nHost: 127.0.0.1\r\n\r\n"));
    const std::string reply = extra.read_all(5s);
    if (reply.rfind("HTTP/1.1 503", 0) == 0 &&
        reply.find("server at its connection limit; retry later") != std::string::npos) {
      ++refused;
    }
  }
  EXPECT_EQ(refused, 40);
  EXPECT_GE(server.service().metrics().connections_refused.load(), 40u);
  // Freeing the slots lets everybody in again.
  idle.clear();
  const auto freed = Clock::now() + 5s;
  while (server.service().metrics().connections_open.load() > 0 && Clock::now() < freed) std::this_thread::sleep_for(10ms);
  server.after_row("48 connections against a limit of 8");
}

// --- HTTP query strings and headers -----------------------------------------------------------------

TEST(HostileNetwork, HostileQueriesAndHeadersGetPreciseErrors) {
  HostileServer server;
  struct Row {
    std::string target;
    unsigned status;
    std::string code;
  };
  const std::vector<Row> rows = {
      {"/v1/models/unit-cube/bands?from=-1&to=2", 400, "invalid_argument"},
      {"/v1/models/unit-cube/bands?from=0&to=99999999999999999999", 400, "invalid_argument"},
      {"/v1/models/unit-cube/bands?from=0&to=4294967296", 400, "invalid_argument"},
      {"/v1/models/unit-cube/bands?from=3&to=1", 400, "invalid_argument"},
      {"/v1/models/unit-cube/bands?from=0&to=25", 400, "limit_exceeded"},
      {"/v1/models/unit-cube/bands?from=0&to=1&from=2", 400, "bad_request"},
      {"/v1/models/unit-cube/bands?from=%zz", 400, "bad_request"},
      {"/v1/models/unit-cube/bands?from=0&to=1&encoding=float128", 400, "invalid_argument"},
      {"/v1/models/unit-cube/bands?from=0&to=1&selection=indices:4294967295..0", 400, "invalid_argument"},
      {"/v1/models/unit-cube/bands?from=0&to=1&selection=box:nan,0,0,1,1,1", 400, "invalid_argument"},
      {"/v1/models/unit-cube/coefficient?k=1e308,0,0", 400, "invalid_argument"},
      {"/v1/models/unit-cube/coefficient?k=1000001,0,0", 400, "invalid_argument"},
      {"/v1/models/unit-cube/filtered?cutoff=-5", 400, "invalid_argument"},
      {"/v1/models/unit-cube/bands?" + std::string(100, '&') + "from=0&to=1&x=1", 400, "invalid_argument"},
  };
  for (const Row& row : rows) {
    SCOPED_TRACE(row.target);
    const HttpResult r = http_request(server.port(), http::verb::get, row.target);
    ASSERT_FALSE(r.ec) << r.ec.message();
    EXPECT_EQ(r.status(), row.status) << r.response.body();
    EXPECT_EQ(r.code(), row.code) << r.response.body();
    EXPECT_NE(r.message(), "<none>");
    server.after_row("GET " + row.target.substr(0, 80));
  }
  // A header block over 8 KiB.
  const HttpResult big = http_request(server.port(), http::verb::get, "/healthz", {},
                                      {{http::field::user_agent, std::string(9000, 'u')}});
  EXPECT_EQ(big.status(), 431u);
  EXPECT_EQ(big.message(), "request header over 8 KiB");
  server.after_row("9000-byte User-Agent");
  // A body announced at 2 GB on a GET, and on an upload: refused with 413 from the header alone,
  // before any of it is read. (Beast's own 1 MB default used to answer 400 here and refuse every
  // upload over 1 MB; the session lifts it so the configured limits apply.)
  for (const auto& [method, target] : {std::pair{"GET", "/healthz"}, std::pair{"PUT", "/v1/models/big"}}) {
    RawTcp raw(server.port());
    ASSERT_TRUE(raw.send(std::string(method) + " " + target + " HTTP/1.1\r\nHost: x\r\nContent-Length: 2000000000\r\n\r\n"));
    const std::string reply = raw.read_all(5s);
    EXPECT_EQ(reply.rfind("HTTP/1.1 413", 0), 0u) << reply.substr(0, 200);
    EXPECT_NE(reply.find("bytes exceeds the limit of"), std::string::npos) << reply;
    server.after_row(std::string(method) + " announcing a 2 GB body");
  }
  // Body framing (RFC 9112 §6.3): anything but a final chunked is refused and the connection
  // closed, so the bytes after it are never parsed as a second request (request smuggling).
  struct Framing {
    std::string headers;
    std::string status;
    std::string message;
  };
  const std::vector<Framing> framings = {
      {"Transfer-Encoding: chunked, identity\r\n", "400", "must end with chunked"},
      {"Transfer-Encoding: xyz\r\n", "400", "must end with chunked"},
      {"Transfer-Encoding: gzip, chunked\r\n", "501", "not supported"},
      // These two Beast's parser refuses itself, before the header is complete.
      {"Transfer-Encoding: chunked\r\nTransfer-Encoding: chunked\r\n", "400", "bad Transfer-Encoding"},
      {"Transfer-Encoding: chunked\r\nContent-Length: 5\r\n", "400", "bad Content-Length"},
  };
  for (const Framing& f : framings) {
    SCOPED_TRACE(f.headers);
    RawTcp raw(server.port());
    // A smuggled second request after an empty chunked body: it must not be answered.
    ASSERT_TRUE(raw.send("POST /healthz HTTP/1.1\r\nHost: x\r\n" + f.headers +
                         "\r\n0\r\n\r\nGET /v1/models HTTP/1.1\r\nHost: x\r\n\r\n"));
    const std::string reply = raw.read_all(5s);
    EXPECT_EQ(reply.rfind("HTTP/1.1 " + f.status, 0), 0u) << reply.substr(0, 300);
    EXPECT_NE(reply.find(f.message), std::string::npos) << reply;
    EXPECT_EQ(reply.find("HTTP/1.1", 5), std::string::npos) << "a second response: the smuggled request was read";
    server.after_row("framing " + f.headers.substr(0, 40));
  }
  {
    RawTcp raw(server.port());
    ASSERT_TRUE(raw.send("POST /healthz HTTP/1.1\r\nHost: x\r\nTransfer-Encoding: chunked\r\n\r\n"
                         "fffffffffffffffffffff\r\n"));
    const std::string reply = raw.read_all(5s);
    EXPECT_EQ(reply.rfind("HTTP/1.1 400", 0), 0u) << reply.substr(0, 300);
    EXPECT_NE(reply.find("malformed HTTP body"), std::string::npos) << reply;
    server.after_row("overflowing chunk size");
  }
  // Bytes that are not UTF-8 in an echoed query parameter, and in an upload's display name:
  // found by fuzz_http (nlohmann::json::dump threw type_error 316, a 500 for that request and, for
  // the name, for every later GET /v1/models). Invalid bytes are now replaced by U+FFFD.
  // Raw, such bytes are outside RFC 3986's grammar and refused with their offset; escaped, they
  // reach the parameter check and are echoed.
  {
    RawTcp raw(server.port());
    ASSERT_TRUE(raw.send("GET /v1/models/unit-cube/filtered?cutof" + std::string(40, '\x9e') +
                         " HTTP/1.1\r\nHost: x\r\n\r\n"));
    const std::string reply = raw.read_all(5s);
    EXPECT_EQ(reply.rfind("HTTP/1.1 400", 0), 0u) << reply.substr(0, 200);
    EXPECT_NE(reply.find("\"message\":\"request target: byte 0x9e at offset 35 must be percent-encoded (RFC 3986)\""),
              std::string::npos)
        << reply;
    server.after_row("query parameter name of raw 0x9e bytes");
  }
  {
    RawTcp raw(server.port());
    std::string escaped;
    for (int i = 0; i < 40; ++i) escaped += "%9E";
    ASSERT_TRUE(raw.send("GET /v1/models/unit-cube/filtered?cutof" + escaped + " HTTP/1.1\r\nHost: x\r\n\r\n"));
    const std::string reply = raw.read_all(5s);
    EXPECT_EQ(reply.rfind("HTTP/1.1 400", 0), 0u) << reply.substr(0, 200);
    EXPECT_NE(reply.find("{\"code\":\"invalid_argument\",\"message\":\"unknown query parameter 'cutof\xef\xbf\xbd"),
              std::string::npos)
        << reply;
    server.after_row("query parameter name of %9E bytes (fuzz_http finding)");
  }
  {
    std::ifstream in(test::data_dir() / "reference" / "tetrahedron.off", std::ios::binary);
    const std::string tet((std::istreambuf_iterator<char>(in)), std::istreambuf_iterator<char>());
    const HttpResult put = http_request(server.port(), http::verb::put, "/v1/models/latin1?name=caf%E9", tet,
                                        {{http::field::authorization, std::string("Bearer ") + test::kTestToken}});
    ASSERT_EQ(put.status(), 201u) << put.response.body();
    const HttpResult list = http_request(server.port(), http::verb::get, "/v1/models");
    EXPECT_EQ(list.status(), 200u) << list.response.body();
    EXPECT_NE(list.response.body().find("caf\xef\xbf\xbd"), std::string::npos) << list.response.body();
    server.after_row("upload named with a Latin-1 byte, then GET /v1/models");
  }
  // Not HTTP at all.
  {
    RawTcp raw(server.port());
    ASSERT_TRUE(raw.send(std::string("\x16\x03\x01\x02\x00\x01\x00\x01\xfc\x03\x03", 11) + std::string(200, '\0') + "\r\n\r\n"));
    const std::string reply = raw.read_all(5s);
    EXPECT_EQ(reply.rfind("HTTP/1.1 400", 0), 0u) << reply.substr(0, 200);
    server.after_row("a TLS ClientHello on the plain port");
  }
}

}  // namespace
}  // namespace chihat::server
