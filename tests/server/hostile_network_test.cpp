// The network half of the bad-input catalogue (docs/RELIABILITY.md, "Bad input catalogue"): a real
// chihat server in process on 127.0.0.1:0, attacked row by row with what a hostile or broken
// client sends — oversize and fragmented frames, frame-length bombs, text frames, unknown oneofs,
// band ranges out of every bound, selections with millions of items, model ids that try to leave
// the catalogue, missing and wrong tokens, slow-loris headers, a client that never reads, and a
// flood of connections past the limit. Each row states the exact answer it gets, and after EACH
// row the server still answers /healthz and streams bands 0..3 of unit-cube that equal the
// library's values (after_row).
//
// The WebSocket rows are here; tokens, slow clients, floods and HTTP queries are in
// hostile_http_test.cpp.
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

#include "chihat/bands/bands.hpp"
#include "hostile_server.hpp"

namespace chihat::server {
namespace {

using namespace test::net_test_names;
using Ws = test::WsClient;
using test::frame_header;
using test::HostileServer;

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
  {
    // 2^40 on the wire (a 64-bit client, or a hostile one): refused whole, not truncated to band 0.
    v1::ClientMessage huge = stream_request(7, "unit-cube", 0, 1);
    huge.mutable_stream_request()->set_last_band(std::uint64_t{1} << 40);
    rows.push_back({"last_band 2^40", huge, v1::ERROR_CODE_LIMIT, "last_band 1099511627776 above this server's max_band 24"});
  }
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

}  // namespace
}  // namespace chihat::server
