// The network half of the bad-input catalogue (docs/RELIABILITY.md, "Bad input catalogue"): a real
// chihat server in process on 127.0.0.1:0, attacked row by row with what a hostile or broken
// client sends — oversize and fragmented frames, frame-length bombs, text frames, unknown oneofs,
// band ranges out of every bound, selections with millions of items, model ids that try to leave
// the catalogue, missing and wrong tokens, slow-loris headers, a client that never reads, and a
// flood of connections past the limit. Each row states the exact answer it gets, and after EACH
// row the server still answers /healthz and streams bands 0..3 of unit-cube that equal the
// library's values (after_row).
//
// Complements server_test.cpp (malformed frames, stream limits, the stuck client): the rows here
// are the hostile variants, each followed by the correctness check.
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

#include "chihat/bands/band_codec.hpp"
#include "chihat/bands/bands.hpp"
#include "chihat/v1/chihat.pb.h"
#include "chihat/wire/wire.hpp"
#include "net/server.hpp"
#include "net_test_client.hpp"
#include "server_test_support.hpp"

namespace chihat::server {
namespace {

namespace beast = boost::beast;
namespace http = beast::http;
namespace websocket = beast::websocket;
namespace net = boost::asio;
using tcp = net::ip::tcp;
using Clock = std::chrono::steady_clock;
using namespace std::chrono_literals;

constexpr std::chrono::milliseconds kTimeout = test::kNetTimeout;
using test::http_request;
using test::HttpResult;
using test::run_for;
using Ws = test::WsClient;

// A blocking TCP connection for hand-made HTTP (slow-loris, floods, oversize headers).
class RawTcp {
 public:
  explicit RawTcp(std::uint16_t port) : socket_(ioc_) { socket_.connect({net::ip::make_address("127.0.0.1"), port}, error); }
  bool send(const std::string& bytes) {
    return ::send(socket_.native_handle(), bytes.data(), bytes.size(), MSG_NOSIGNAL) == static_cast<ssize_t>(bytes.size());
  }
  // Waits up to `timeout` for data or the end of the connection; what was read ("" at the end).
  // nullopt when nothing happened in time.
  std::optional<std::string> read_some(std::chrono::milliseconds timeout) {
    pollfd p{socket_.native_handle(), POLLIN, 0};
    if (::poll(&p, 1, static_cast<int>(timeout.count())) <= 0) return std::nullopt;
    char buf[4096];
    const ssize_t n = ::recv(socket_.native_handle(), buf, sizeof buf, 0);
    return n <= 0 ? std::string() : std::string(buf, static_cast<std::size_t>(n));
  }
  // Everything until the server closes (or `timeout`).
  std::string read_all(std::chrono::milliseconds timeout = kTimeout) {
    std::string out;
    const auto deadline = Clock::now() + timeout;
    while (Clock::now() < deadline) {
      auto some = read_some(std::chrono::duration_cast<std::chrono::milliseconds>(deadline - Clock::now()));
      if (!some || some->empty()) break;
      out += *some;
    }
    return out;
  }
  void close() {
    beast::error_code ignored;
    socket_.close(ignored);
  }
  beast::error_code error;

 private:
  net::io_context ioc_;
  tcp::socket socket_;
};

using test::stream_request;

// A masked client frame header (RFC 6455 §5.2) with a zero mask key, claiming `length` bytes.
std::string frame_header(std::uint8_t opcode, bool fin, std::uint64_t length) {
  std::string h;
  h += static_cast<char>((fin ? 0x80 : 0) | opcode);
  if (length < 126) {
    h += static_cast<char>(0x80 | length);
  } else if (length <= 0xFFFF) {
    h += static_cast<char>(0x80 | 126);
    h += static_cast<char>(length >> 8);
    h += static_cast<char>(length & 0xFF);
  } else {
    h += static_cast<char>(0x80 | 127);
    for (int shift = 56; shift >= 0; shift -= 8) h += static_cast<char>((length >> shift) & 0xFF);
  }
  return h + std::string(4, '\0');  // mask key 0: the payload goes as is
}

std::size_t resident_bytes() {
  std::ifstream in("/proc/self/statm");
  std::size_t pages = 0, resident = 0;
  in >> pages >> resident;
  return resident * static_cast<std::size_t>(sysconf(_SC_PAGESIZE));
}

class HostileServer {
 public:
  explicit HostileServer(ServerLimits limits = test::test_limits()) {
    service_ = test::make_service(dir_, test::test_options(limits));
    ListenOptions listen;
    listen.address = "127.0.0.1";
    listen.port = 0;
    listen.io_threads = 2;
    listen.handle_signals = false;
    server_ = std::make_unique<Server>(*service_, listen);
    auto started = server_->start();
    EXPECT_TRUE(started.ok()) << (started ? "" : started.error().message);
    thread_ = std::thread([this] { server_->run(); });
    auto cube = service_->catalog().find("unit-cube");
    for (int b = 0; b <= 3; ++b) expected_.push_back(test::library_band(*cube->mesh, cube->source.frame, b));
    scale_ = std::abs(expected_[0][0]);
  }
  ~HostileServer() {
    server_->request_shutdown();
    thread_.join();
  }
  std::uint16_t port() const { return server_->port(); }
  Service& service() { return *service_; }
  const test::ModelDirectory& dir() const { return dir_; }

  // The check after every row: /healthz answers 200 and a fresh connection streams bands 0..3
  // of unit-cube, in order, equal to the library's values within 1e-13 · c_0.
  void after_row(const std::string& row) {
    SCOPED_TRACE("after row: " + row);
    ++rows_;
    const HttpResult health = http_request(port(), http::verb::get, "/healthz");
    ASSERT_FALSE(health.ec) << health.ec.message();
    EXPECT_EQ(health.status(), 200u);
    Ws ws(port());
    ASSERT_TRUE(ws.open()) << ws.handshake_error.message();
    ASSERT_FALSE(ws.send(stream_request(77, "unit-cube", 0, 3)));
    int next = 0;
    for (;;) {
      auto m = ws.receive();
      ASSERT_TRUE(m.has_value()) << ws.last_error.message();
      if (m->has_model_info()) continue;
      if (m->has_end_of_stream()) break;
      ASSERT_TRUE(m->has_band()) << (m->has_error() ? m->error().message() : "unexpected message");
      const v1::Band& band = m->band();
      ASSERT_EQ(band.band(), static_cast<std::uint32_t>(next));
      auto values = decode_band(band.payload(), BandEncoding::kFloat64, next);
      ASSERT_TRUE(values.ok()) << values.error().message;
      ASSERT_EQ(values->size(), expected_[next].size());
      for (std::size_t j = 0; j < values->size(); ++j) {
        EXPECT_LE(std::abs((*values)[j] - expected_[next][j]), 1e-13 * scale_) << "band " << next << " #" << j;
      }
      ++next;
    }
    EXPECT_EQ(next, 4);
  }
  int rows() const { return rows_; }

 private:
  test::ModelDirectory dir_;
  std::unique_ptr<Service> service_;
  std::unique_ptr<Server> server_;
  std::thread thread_;
  std::vector<std::vector<std::complex<double>>> expected_;
  double scale_ = 1;
  int rows_ = 0;
};

// --- WebSocket frames ---------------------------------------------------------------------------

TEST(HostileNetwork, OversizeAndBombFramesCloseWith1009) {
  HostileServer server;
  const int too_big = static_cast<int>(websocket::close_code::too_big);
  {
    // One frame of max_client_message_bytes + 1.
    Ws ws(server.port());
    ASSERT_TRUE(ws.open());
    const auto sent = ws.send_raw(std::string(kDefaultMaxClientMessageBytes + 1, 'x'));
    const int code = sent ? 0 : ws.read_until_closed();
    EXPECT_TRUE(code == too_big || code == 0) << code;
  }
  server.after_row("frame of 64 KiB + 1");
  {
    // A frame header claiming 2^62 bytes, followed by nothing: refused at the header.
    Ws ws(server.port());
    ASSERT_TRUE(ws.open());
    ASSERT_FALSE(ws.send_wire(frame_header(0x2, true, std::uint64_t{1} << 62)));
    EXPECT_EQ(ws.read_until_closed(), too_big);
  }
  server.after_row("frame header claiming 2^62 bytes");
  {
    // A header claiming 2^63 (the RFC forbids the top bit): a protocol error, not an allocation.
    Ws ws(server.port());
    ASSERT_TRUE(ws.open());
    ASSERT_FALSE(ws.send_wire(frame_header(0x2, true, std::uint64_t{1} << 63)));
    const int code = ws.read_until_closed();
    EXPECT_TRUE(code == static_cast<int>(websocket::close_code::protocol_error) || code == too_big) << code;
  }
  server.after_row("frame header claiming 2^63 bytes");
  {
    // Fragments of 40 KiB each: the message, not the frame, is what the limit bounds.
    Ws ws(server.port());
    ASSERT_TRUE(ws.open());
    const std::string fragment(40 << 10, '\x08');
    ASSERT_FALSE(ws.send_wire(frame_header(0x2, false, fragment.size()) + fragment));
    const auto second = ws.send_wire(frame_header(0x0, false, fragment.size()) + fragment);
    const int code = second ? 0 : ws.read_until_closed();
    EXPECT_TRUE(code == too_big || code == 0) << code;
  }
  server.after_row("fragmented message of 80 KiB");
  EXPECT_GE(server.service().metrics().websocket_sessions_total.load(), 4u);
}

TEST(HostileNetwork, TextFramesUnknownOneofsAndGarbageGetProtocolErrors) {
  HostileServer server;
  Ws ws(server.port());
  ASSERT_TRUE(ws.open());
  auto expect_protocol_error = [&](const std::string& bytes, bool binary, const std::string& message) {
    ASSERT_FALSE(ws.send_raw(bytes, binary));
    auto error = ws.next_error();
    ASSERT_TRUE(error.has_value()) << message;
    EXPECT_EQ(error->code(), v1::ERROR_CODE_PROTOCOL);
    EXPECT_EQ(error->message(), message);
    EXPECT_FALSE(error->has_stream_id());
  };
  expect_protocol_error(stream_request(1, "unit-cube", 0, 1).SerializeAsString(), /*binary=*/false,
                        "text frame: chihat.v1 frames are binary ClientMessages");
  server.after_row("text frame holding a valid StreamRequest");
  // Field 99 of ClientMessage: a message type from a future version (kept as an unknown field).
  expect_protocol_error(std::string("\x9a\x06\x02\x08\x01", 5), true, "empty ClientMessage");
  server.after_row("ClientMessage with an unknown oneof member (field 99)");
  // Field 1 (stream_request) with the wire type of a varint: protobuf keeps it as an unknown
  // field, so the envelope parses and holds nothing.
  expect_protocol_error(std::string("\x08\x01", 2), true, "empty ClientMessage");
  server.after_row("stream_request field with a varint wire type");
  // A length-delimited field claiming 2^31 bytes.
  expect_protocol_error(std::string("\x0a\x80\x80\x80\x80\x08", 6), true, "frame is not a ClientMessage");
  server.after_row("submessage length claiming 2 GiB");
  expect_protocol_error(std::string(1000, '\xff'), true, "frame is not a ClientMessage");
  server.after_row("1000 bytes of 0xff");
  // The session is still usable after all that.
  ASSERT_FALSE(ws.send(stream_request(5, "tetrahedron", 0, 1)));
  bool ended = false;
  while (!ended) {
    auto m = ws.receive();
    ASSERT_TRUE(m.has_value());
    ended = m->has_end_of_stream();
    ASSERT_FALSE(m->has_error()) << m->error().message();
  }
}

TEST(HostileNetwork, SixteenMalformedFramesCloseWith1008) {
  HostileServer server;
  Ws ws(server.port());
  ASSERT_TRUE(ws.open());
  for (int i = 0; i < 16; ++i) ASSERT_FALSE(ws.send_raw("x", /*binary=*/false));
  EXPECT_EQ(ws.read_until_closed(), static_cast<int>(websocket::close_code::policy_error));
  server.after_row("16 malformed frames in a row");
}

// --- Band ranges and selections -------------------------------------------------------------------

TEST(HostileNetwork, BandRangesOutOfBoundsAreRefusedWithTheirStream) {
  HostileServer server;
  Ws ws(server.port());
  ASSERT_TRUE(ws.open());
  struct Row {
    const char* name;
    v1::ClientMessage message;
    v1::ErrorCode code;
    std::string text;
  };
  std::vector<Row> rows;
  // proto3 uint32: a client writing -1 as an int32 sends 2^32 - 1.
  rows.push_back({"first_band -1 (as uint32)", stream_request(1, "unit-cube", static_cast<std::uint32_t>(-1), 2),
                  v1::ERROR_CODE_INVALID_ARGUMENT, "first_band above last_band"});
  rows.push_back({"last_band -1 (as uint32)", stream_request(2, "unit-cube", 0, static_cast<std::uint32_t>(-1)),
                  v1::ERROR_CODE_LIMIT, "last_band 4294967295 above this server's max_band 24"});
  rows.push_back({"last_band 513 (above kMaxSupportedBand)", stream_request(3, "unit-cube", 0, 513), v1::ERROR_CODE_LIMIT,
                  "last_band 513 above this server's max_band 24"});
  rows.push_back({"first 25 last 25", stream_request(4, "unit-cube", 25, 25), v1::ERROR_CODE_LIMIT,
                  "last_band 25 above this server's max_band 24"});
  rows.push_back({"first above last", stream_request(5, "unit-cube", 9, 3), v1::ERROR_CODE_INVALID_ARGUMENT,
                  "first_band above last_band"});
  rows.push_back({"unknown encoding 7", stream_request(6, "unit-cube", 0, 1, static_cast<v1::Encoding>(7)),
                  v1::ERROR_CODE_INVALID_ARGUMENT, ""});
  for (const Row& row : rows) {
    SCOPED_TRACE(row.name);
    ASSERT_FALSE(ws.send(row.message));
    auto error = ws.next_error();
    ASSERT_TRUE(error.has_value());
    EXPECT_EQ(error->code(), row.code) << error->message();
    if (!row.text.empty()) {
      EXPECT_EQ(error->message(), row.text);
    }
    EXPECT_EQ(error->stream_id(), row.message.stream_request().stream_id());
    server.after_row(row.name);
  }
  // UpdateStreamRange of an open stream to a huge last band: refused, the stream goes on.
  v1::ClientMessage slow = stream_request(10, "icosphere2", 0, 6);
  slow.mutable_stream_request()->set_max_bytes_per_second(2000);
  ASSERT_FALSE(ws.send(slow));
  v1::ClientMessage update;
  update.mutable_update_stream_range()->set_stream_id(10);
  update.mutable_update_stream_range()->set_last_band(static_cast<std::uint32_t>(-1));
  ASSERT_FALSE(ws.send(update));
  auto error = ws.next_error();
  ASSERT_TRUE(error.has_value());
  EXPECT_EQ(error->code(), v1::ERROR_CODE_LIMIT);
  EXPECT_EQ(error->message(), "update of stream 10: last_band 4294967295 above max_band 24");
  server.after_row("UpdateStreamRange to last_band 2^32 - 1");
}

TEST(HostileNetwork, SelectionsWithMillionsOfItems) {
  {
    // Two million indices do not fit a 64 KiB frame: the frame limit stops them first.
    HostileServer server;
    Ws ws(server.port());
    ASSERT_TRUE(ws.open());
    v1::ClientMessage m = stream_request(1, "knight-1k", 0, 1);
    auto* list = m.mutable_stream_request()->mutable_selection()->mutable_triangles();
    for (std::uint32_t i = 0; i < 2'000'000; ++i) list->add_indices(i % 1000);
    const auto sent = ws.send(m);
    const int code = sent ? 0 : ws.read_until_closed();
    EXPECT_TRUE(code == static_cast<int>(websocket::close_code::too_big) || code == 0) << code;
    server.after_row("2 000 000 indices in one 2 MB frame");
  }
  // A server that accepts 32 MiB frames: the selection item limit answers.
  ServerLimits limits = test::test_limits();
  limits.max_client_message_bytes = 32 << 20;
  HostileServer server(limits);
  Ws ws(server.port());
  ASSERT_TRUE(ws.open());
  {
    v1::ClientMessage m = stream_request(2, "knight-1k", 0, 1);
    auto* list = m.mutable_stream_request()->mutable_selection()->mutable_triangles();
    for (std::uint32_t i = 0; i < 2'000'000; ++i) list->add_indices(i % 1000);
    ASSERT_FALSE(ws.send(m));
    const auto start = Clock::now();
    auto error = ws.next_error();
    ASSERT_TRUE(error.has_value());
    EXPECT_EQ(error->code(), v1::ERROR_CODE_LIMIT) << error->message();
    EXPECT_EQ(error->stream_id(), 2u);
    EXPECT_LT(Clock::now() - start, 5s);
    server.after_row("2 000 000 indices, frame limit raised");
  }
  {
    // One range over 4 billion triangles of a 1000-triangle model: refused without expanding it.
    v1::ClientMessage m = stream_request(3, "knight-1k", 0, 1);
    auto* range = m.mutable_stream_request()->mutable_selection()->mutable_triangles()->add_ranges();
    range->set_begin(0);
    range->set_end(0xFFFFFFFFu);
    ASSERT_FALSE(ws.send(m));
    const auto start = Clock::now();
    auto error = ws.next_error();
    ASSERT_TRUE(error.has_value());
    EXPECT_EQ(error->code(), v1::ERROR_CODE_INVALID_ARGUMENT) << error->message();
    EXPECT_EQ(error->stream_id(), 3u);
    EXPECT_LT(Clock::now() - start, 5s);
    server.after_row("range [0, 2^32 - 1) on 1000 triangles");
  }
  {
    // 200 000 ranges, each in bounds: over the item limit.
    v1::ClientMessage m = stream_request(4, "knight-1k", 0, 1);
    auto* list = m.mutable_stream_request()->mutable_selection()->mutable_triangles();
    for (std::uint32_t i = 0; i < 200'000; ++i) {
      auto* r = list->add_ranges();
      r->set_begin(i % 999);
      r->set_end(i % 999 + 1);
    }
    ASSERT_FALSE(ws.send(m));
    auto error = ws.next_error();
    ASSERT_TRUE(error.has_value());
    EXPECT_EQ(error->code(), v1::ERROR_CODE_LIMIT) << error->message();
    server.after_row("200 000 ranges");
  }
  {
    // A box with NaN corners and a sphere of infinite radius.
    v1::ClientMessage box = stream_request(5, "knight-1k", 0, 1);
    box.mutable_stream_request()->mutable_selection()->mutable_box()->mutable_min()->set_x(std::nan(""));
    ASSERT_FALSE(ws.send(box));
    auto error = ws.next_error();
    ASSERT_TRUE(error.has_value());
    EXPECT_EQ(error->code(), v1::ERROR_CODE_INVALID_ARGUMENT) << error->message();
    server.after_row("box with a NaN corner");
    v1::ClientMessage sphere = stream_request(6, "knight-1k", 0, 1);
    sphere.mutable_stream_request()->mutable_selection()->mutable_sphere()->set_radius(INFINITY);
    ASSERT_FALSE(ws.send(sphere));
    error = ws.next_error();
    ASSERT_TRUE(error.has_value());
    EXPECT_EQ(error->code(), v1::ERROR_CODE_INVALID_ARGUMENT) << error->message();
    server.after_row("sphere of infinite radius");
  }
  // The same over HTTP: a selection query longer than the 8 KiB header limit.
  std::string query = "/v1/models/knight-1k/bands?from=0&to=1&selection=indices:";
  for (int i = 0; i < 3000; ++i) query += std::to_string(i % 1000) + ",";
  query += "0";
  const HttpResult long_query = http_request(server.port(), http::verb::get, query);
  EXPECT_EQ(long_query.status(), 431u);
  EXPECT_EQ(long_query.message(), "request header over 8 KiB");
  server.after_row("HTTP selection of 3000 indices (13 KB target)");
}

// --- Model ids that try to leave the catalogue ------------------------------------------------------

TEST(HostileNetwork, ModelIdsWithDotsSlashesAndEscapesNeverResolve) {
  HostileServer server;
  const auto auth = std::make_pair(http::field::authorization, std::string("Bearer ") + test::kTestToken);
  std::ifstream in(test::data_dir() / "reference" / "unit-cube.off", std::ios::binary);
  const std::string cube((std::istreambuf_iterator<char>(in)), std::istreambuf_iterator<char>());
  const std::size_t models = server.service().catalog().size();
  const std::string invalid_id = "model ids are 1 to 64 characters of A-Z a-z 0-9 _ -";
  struct Row {
    http::verb method;
    std::string target;
    unsigned status;
    std::string code;
    std::string message;  // empty: not checked (the router's wording for unknown endpoints)
  };
  const std::vector<Row> rows = {
      {http::verb::get, "/v1/models/../unit-cube", 400, "invalid_argument", invalid_id},
      {http::verb::get, "/v1/models/%2e%2e/bands?from=0&to=1", 400, "invalid_argument", invalid_id},
      {http::verb::get, "/v1/models/%2E%2E%2Funit-cube", 400, "invalid_argument", invalid_id},
      {http::verb::get, "/v1/models/..%2f..%2fetc%2fpasswd", 400, "invalid_argument", invalid_id},
      {http::verb::get, "/v1/models/unit-cube%00", 400, "invalid_argument", invalid_id},
      {http::verb::get, "/v1/models//unit-cube", 400, "bad_request", "empty path segment"},
      {http::verb::get, "/v1/models/../../etc/passwd", 404, "not_found", "no such endpoint"},
      {http::verb::put, "/v1/models/..", 400, "invalid_argument", invalid_id},
      {http::verb::put, "/v1/models/%2e%2e", 400, "invalid_argument", invalid_id},
      {http::verb::put, "/v1/models/..%2fescaped", 400, "invalid_argument", invalid_id},
      {http::verb::put, "/v1/models/a/b", 405, "method_not_allowed", ""},
      {http::verb::put, "/v1/models/" + std::string(65, 'a'), 400, "invalid_argument", invalid_id},
      {http::verb::delete_, "/v1/models/%2e%2e", 400, "invalid_argument", invalid_id},
  };
  for (const Row& row : rows) {
    SCOPED_TRACE(std::string(http::to_string(row.method)) + " " + row.target);
    const bool write = row.method != http::verb::get;
    const HttpResult r = http_request(server.port(), row.method, row.target, write ? cube : std::string(),
                                      {auth});
    ASSERT_FALSE(r.ec) << r.ec.message();
    EXPECT_EQ(r.status(), row.status) << r.response.body();
    EXPECT_EQ(r.code(), row.code);
    if (!row.message.empty()) {
      EXPECT_EQ(r.message(), row.message);
    }
    EXPECT_EQ(server.service().catalog().size(), models);
    server.after_row(std::string(http::to_string(row.method)) + " " + row.target);
  }
  // Over the WebSocket: ids are looked up, never interpreted.
  Ws ws(server.port());
  ASSERT_TRUE(ws.open());
  for (const char* id : {"../unit-cube", "%2e%2e", "unit-cube/../unit-cube", "/etc/passwd"}) {
    ASSERT_FALSE(ws.send(stream_request(1, id, 0, 1)));
    auto error = ws.next_error();
    ASSERT_TRUE(error.has_value());
    EXPECT_EQ(error->code(), v1::ERROR_CODE_NOT_FOUND);
    EXPECT_EQ(error->message(), std::string("no model '") + id + "'");
    server.after_row(std::string("stream of model '") + id + "'");
  }
  // Nothing was written next to the model directory.
  for (const auto& entry : std::filesystem::directory_iterator(server.dir().path())) {
    const std::string name = entry.path().filename().string();
    EXPECT_TRUE(name != "escaped" && name.find("..") == std::string::npos) << name;
  }
}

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
  // Bytes that are not UTF-8 in an echoed query parameter, and in an upload's display name:
  // found by fuzz_http (nlohmann::json::dump threw type_error 316, a 500 for that request and, for
  // the name, for every later GET /v1/models). Invalid bytes are now replaced by U+FFFD.
  {
    RawTcp raw(server.port());
    ASSERT_TRUE(raw.send("GET /v1/models/unit-cube/filtered?cutof" + std::string(40, '\x9e') +
                         " HTTP/1.1\r\nHost: x\r\n\r\n"));
    const std::string reply = raw.read_all(5s);
    EXPECT_EQ(reply.rfind("HTTP/1.1 400", 0), 0u) << reply.substr(0, 200);
    EXPECT_NE(reply.find("{\"code\":\"invalid_argument\",\"message\":\"unknown query parameter 'cutof\xef\xbf\xbd"),
              std::string::npos)
        << reply;
    server.after_row("query parameter name of 0x9e bytes (fuzz_http finding)");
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
