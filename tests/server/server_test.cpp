// The real server on 127.0.0.1, port 0, with Beast WebSocket clients: streams in order and
// equal to the library, interleaved, cancelled and re-ranged, selections, malformed frames,
// stream limits, oversized frames and the subprotocol. HTTP: server_http_test.cpp; stuck
// clients, shutdown and SIGTERM: server_lifecycle_test.cpp.
#include <gtest/gtest.h>

#include <atomic>
#include <chrono>
#include <future>
#include <map>
#include <optional>
#include <set>
#include <thread>

#include <boost/asio/connect.hpp>
#include <boost/asio/io_context.hpp>
#include <boost/asio/ip/tcp.hpp>
#include <boost/beast/core.hpp>
#include <boost/beast/http.hpp>
#include <boost/beast/websocket.hpp>

#include "live_server.hpp"

namespace chihat::server {
namespace {

using namespace test::net_test_names;
using test::collect;
using test::decoded;
using test::expect_library_values;
using test::LiveServer;
using test::StreamLog;

TEST(LiveServer, StreamedBandsArriveInOrderAndEqualTheLibrary) {
  LiveServer server;
  WsClient client(server.port());
  ASSERT_TRUE(client.open()) << client.handshake_error.message();
  EXPECT_EQ(client.response[http::field::sec_websocket_protocol], "chihat.v1");
  ASSERT_FALSE(client.send(stream_request(7, "knight-1k", 0, 6)));
  auto logs = collect(client, {7});
  const StreamLog& log = logs[7];
  ASSERT_TRUE(log.info.has_value());
  EXPECT_EQ(log.info->id(), "knight-1k");
  EXPECT_EQ(log.info->triangles(), 1000u);
  ASSERT_TRUE(log.end.has_value());
  EXPECT_EQ(log.end->bands_sent(), 7u);
  EXPECT_FALSE(log.end->cancelled());
  ASSERT_EQ(log.bands.size(), 7u);
  const SolidMesh knight = test::load_reference("knight-1k.ply");
  const auto frame = ModelFrame::from({log.info->frame_centre().x(), log.info->frame_centre().y(),
                                       log.info->frame_centre().z()},
                                      log.info->frame_period());
  ASSERT_TRUE(frame.ok());
  std::uint64_t payload = 0;
  for (std::size_t i = 0; i < log.bands.size(); ++i) {
    const v1::Band& band = log.bands[i];
    EXPECT_EQ(band.band(), i) << "increasing band order";
    EXPECT_EQ(band.stream_id(), 7u);
    EXPECT_EQ(band.encoding(), v1::ENCODING_FLOAT64);
    EXPECT_TRUE(band.selection_hash().empty());
    EXPECT_EQ(band.count(), band_size(static_cast<int>(i)));
    const double scale = knight.report.volume / std::pow(frame->period(), 3);
    expect_library_values(decoded(band), test::library_band(knight.mesh, *frame, static_cast<int>(i)), scale,
                          static_cast<int>(i));
    payload += band.payload().size();
  }
  EXPECT_EQ(log.end->bytes_sent(), payload);
  // Served again from the cache, now in float32 and quantized16.
  ASSERT_FALSE(client.send(stream_request(8, "knight-1k", 2, 4, v1::ENCODING_UNSPECIFIED)));
  ASSERT_FALSE(client.send(stream_request(9, "knight-1k", 2, 4, v1::ENCODING_QUANTIZED16)));
  auto again = collect(client, {8, 9});
  ASSERT_EQ(again[8].bands.size(), 3u);
  ASSERT_EQ(again[9].bands.size(), 3u);
  EXPECT_EQ(again[8].info->bands_available(), 7u) << "bands 0..6 are cached";
  for (std::size_t i = 0; i < 3; ++i) {
    EXPECT_EQ(again[8].bands[i].encoding(), v1::ENCODING_FLOAT32) << "unspecified means float32";
    EXPECT_EQ(again[9].bands[i].encoding(), v1::ENCODING_QUANTIZED16);
    EXPECT_GT(again[9].bands[i].scale(), 0);
    const auto exact = decoded(log.bands[i + 2]);
    const auto f32 = decoded(again[8].bands[i]);
    const auto q16 = decoded(again[9].bands[i]);
    const double s = again[9].bands[i].scale();
    for (std::size_t j = 0; j < exact.size(); ++j) {
      EXPECT_LE(std::abs(f32[j].real() - exact[j].real()), 0x1p-24 * std::abs(exact[j].real()) + 1e-300);
      EXPECT_LE(std::abs(q16[j].real() - exact[j].real()), quantized16_error_bound(s) * 1.001);
    }
  }
}

TEST(LiveServer, FirstBandLeavesBeforeTheRangeIsComputed) {
  // Band 3's computation waits until the client holds bands 0..2: a server that sent only
  // after computing the whole range would make it time out.
  auto bands_received = std::make_shared<std::promise<void>>();
  auto received = bands_received->get_future().share();
  auto released = std::make_shared<std::atomic<int>>(-1);
  ServiceOptions options = test::test_options();
  options.cache.on_compute = [received, released](const ModelKey&, int band) {
    if (band == 3) released->store(received.wait_for(5s) == std::future_status::ready ? 1 : 0);
  };
  LiveServer server(std::move(options));
  WsClient client(server.port());
  ASSERT_TRUE(client.open());
  ASSERT_FALSE(client.send(stream_request(1, "icosphere2", 0, 5)));
  int got = 0;
  while (got < 3) {
    auto m = client.receive();
    ASSERT_TRUE(m.has_value());
    if (m->has_band()) {
      EXPECT_EQ(m->band().band(), static_cast<std::uint32_t>(got));
      ++got;
    }
  }
  bands_received->set_value();
  auto rest = collect(client, {1});
  EXPECT_EQ(rest[1].bands.size(), 3u);
  ASSERT_TRUE(rest[1].end.has_value());
  EXPECT_EQ(released->load(), 1) << "band 3 was computed before bands 0..2 reached the client";
}

TEST(LiveServer, StreamsInterleaveOnOneConnectionAndCancel) {
  LiveServer server;
  WsClient client(server.port());
  ASSERT_TRUE(client.open());
  ASSERT_FALSE(client.send(stream_request(1, "unit-cube", 0, 6)));
  ASSERT_FALSE(client.send(stream_request(2, "tetrahedron", 1, 4)));
  auto logs = collect(client, {1, 2});
  EXPECT_EQ(logs[1].info->id(), "unit-cube");
  EXPECT_EQ(logs[2].info->id(), "tetrahedron");
  ASSERT_EQ(logs[1].bands.size(), 7u);
  ASSERT_EQ(logs[2].bands.size(), 4u);
  for (std::size_t i = 0; i < logs[2].bands.size(); ++i) EXPECT_EQ(logs[2].bands[i].band(), i + 1);
  // A slow stream (rate-limited) cancelled after its first band.
  ASSERT_FALSE(client.send(stream_request(3, "icosphere2", 0, 20, v1::ENCODING_FLOAT64, 2000)));
  std::optional<v1::EndOfStream> end;
  int bands = 0;
  for (int i = 0; i < 100 && !end; ++i) {
    auto m = client.receive();
    ASSERT_TRUE(m.has_value());
    if (m->has_band()) {
      if (++bands == 1) {
        v1::ClientMessage cancel;
        cancel.mutable_cancel_stream()->set_stream_id(3);
        ASSERT_FALSE(client.send(cancel));
      }
    }
    if (m->has_end_of_stream()) end = m->end_of_stream();
  }
  ASSERT_TRUE(end.has_value());
  EXPECT_TRUE(end->cancelled());
  EXPECT_EQ(end->stream_id(), 3u);
  EXPECT_LT(end->bands_sent(), 21u);
  EXPECT_EQ(end->bands_sent(), static_cast<std::uint32_t>(bands));
  // The id is free again; cancelling it now is an error without a stream id.
  v1::ClientMessage cancel;
  cancel.mutable_cancel_stream()->set_stream_id(3);
  ASSERT_FALSE(client.send(cancel));
  auto m = client.receive();
  ASSERT_TRUE(m && m->has_error());
  EXPECT_EQ(m->error().code(), v1::ERROR_CODE_NOT_FOUND);
  EXPECT_FALSE(m->error().has_stream_id());
  EXPECT_EQ(server.service().metrics().streams_open.load(), 0);
}

TEST(LiveServer, UpdateStreamRangeLowersAndRaisesTheLastBand) {
  LiveServer server;
  WsClient client(server.port());
  ASSERT_TRUE(client.open());
  // Raise: 0..1 at 100 bytes/s holds band 1 back ~160 ms after band 0, time enough to extend
  // the range to 3 and lift the rate.
  ASSERT_FALSE(client.send(stream_request(1, "tetrahedron", 0, 1, v1::ENCODING_FLOAT64, 100)));
  auto first = client.receive();
  ASSERT_TRUE(first && first->has_model_info());
  auto band0 = client.receive();
  ASSERT_TRUE(band0 && band0->has_band());
  v1::ClientMessage raise;
  raise.mutable_update_stream_range()->set_stream_id(1);
  raise.mutable_update_stream_range()->set_last_band(3);
  raise.mutable_update_stream_range()->set_max_bytes_per_second(0);
  ASSERT_FALSE(client.send(raise));
  auto raised = collect(client, {1});
  ASSERT_TRUE(raised[1].end.has_value());
  EXPECT_EQ(raised[1].end->bands_sent(), 4u);
  ASSERT_EQ(raised[1].bands.size(), 3u);
  EXPECT_EQ(raised[1].bands.back().band(), 3u);
  // Lower: 0..20 slowly, lowered to 2 after band 1 arrives.
  ASSERT_FALSE(client.send(stream_request(2, "tetrahedron", 0, 20, v1::ENCODING_FLOAT64, 2000)));
  std::vector<std::uint32_t> seen;
  std::optional<v1::EndOfStream> end;
  while (!end) {
    auto m = client.receive();
    ASSERT_TRUE(m.has_value());
    if (m->has_band()) {
      seen.push_back(m->band().band());
      if (m->band().band() == 1) {
        v1::ClientMessage lower;
        lower.mutable_update_stream_range()->set_stream_id(2);
        lower.mutable_update_stream_range()->set_last_band(2);
        ASSERT_FALSE(client.send(lower));
      }
    }
    if (m->has_end_of_stream()) end = m->end_of_stream();
  }
  EXPECT_FALSE(end->cancelled());
  EXPECT_LE(seen.size(), 3u);
  EXPECT_EQ(end->bands_sent(), seen.size());
  // Above max_band: refused, the stream untouched (no stream id in the error).
  ASSERT_FALSE(client.send(stream_request(3, "tetrahedron", 0, 5, v1::ENCODING_FLOAT64, 20000)));
  v1::ClientMessage too_far;
  too_far.mutable_update_stream_range()->set_stream_id(3);
  too_far.mutable_update_stream_range()->set_last_band(1000);
  ASSERT_FALSE(client.send(too_far));
  std::vector<v1::Error> stray;
  auto still = collect(client, {3}, &stray);
  ASSERT_EQ(stray.size(), 1u);
  EXPECT_EQ(stray[0].code(), v1::ERROR_CODE_LIMIT);
  ASSERT_TRUE(still[3].end.has_value());
  EXPECT_EQ(still[3].end->bands_sent(), 6u);
}

TEST(LiveServer, SelectionStreamsTheFanOfItsTriangles) {
  LiveServer server;
  WsClient client(server.port());
  ASSERT_TRUE(client.open());
  v1::ClientMessage m = stream_request(4, "knight-1k", 0, 3);
  auto* box = m.mutable_stream_request()->mutable_selection()->mutable_box();
  box->mutable_min()->set_x(0);
  box->mutable_min()->set_y(0);
  box->mutable_min()->set_z(0);
  box->mutable_max()->set_x(1);
  box->mutable_max()->set_y(0.5);
  box->mutable_max()->set_z(1);
  ASSERT_FALSE(client.send(m));
  auto logs = collect(client, {4});
  ASSERT_EQ(logs[4].bands.size(), 4u);
  const SolidMesh knight = test::load_reference("knight-1k.ply");
  auto picked = select_triangles(knight.mesh, Selection::box({0, 0, 0}, {1, 0.5, 1}));
  ASSERT_TRUE(picked.ok());
  ASSERT_GT(picked->size(), 0u);
  ASSERT_LT(picked->size(), 1000u);
  const ModelFrame frame = *ModelFrame::around(knight.report.bbox);
  for (int b = 0; b <= 3; ++b) {
    const v1::Band& band = logs[4].bands[static_cast<std::size_t>(b)];
    EXPECT_EQ(band.selection_hash(), selection_hash(Selection::indices(*picked)));
    const auto expected = test::library_band(knight.mesh, frame, b, *picked);
    const auto got = decoded(band);
    // The selection closed by cone triangles through the frame engine: the fan to rounding.
    const double l = frame.period();
    ASSERT_EQ(got.size(), expected.size());
    for (std::size_t j = 0; j < got.size(); ++j) {
      EXPECT_LE(std::abs(got[j] - expected[j]), 1e-13 * knight.report.volume / (l * l * l)) << b << " " << j;
    }
  }
}

TEST(LiveServer, MalformedFramesGetErrorsAndTheSessionGoesOn) {
  LiveServer server;
  WsClient client(server.port());
  ASSERT_TRUE(client.open());
  ASSERT_FALSE(client.send_raw(std::string("\xff\xff\xff\xff garbage", 13)));
  auto e1 = client.receive();
  ASSERT_TRUE(e1 && e1->has_error());
  EXPECT_EQ(e1->error().code(), v1::ERROR_CODE_PROTOCOL);
  ASSERT_FALSE(client.send_raw("hello", /*binary=*/false));
  auto e2 = client.receive();
  ASSERT_TRUE(e2 && e2->has_error());
  EXPECT_EQ(e2->error().code(), v1::ERROR_CODE_PROTOCOL);
  ASSERT_FALSE(client.send_raw(""));
  auto e3 = client.receive();
  ASSERT_TRUE(e3 && e3->has_error()) << "an empty ClientMessage";
  // Requests the server refuses, each with an Error naming the stream.
  struct Case {
    v1::ClientMessage message;
    v1::ErrorCode code;
  };
  std::vector<Case> cases;
  cases.push_back({stream_request(10, "no-such-model", 0, 1), v1::ERROR_CODE_NOT_FOUND});
  cases.push_back({stream_request(11, "tetrahedron", 0, 25), v1::ERROR_CODE_LIMIT});
  cases.push_back({stream_request(12, "tetrahedron", 3, 1), v1::ERROR_CODE_INVALID_ARGUMENT});
  cases.push_back({stream_request(13, "tetrahedron", 0, 1, static_cast<v1::Encoding>(42)), v1::ERROR_CODE_INVALID_ARGUMENT});
  v1::ClientMessage bad_sphere = stream_request(14, "tetrahedron", 0, 1);
  bad_sphere.mutable_stream_request()->mutable_selection()->mutable_sphere()->set_radius(-1);
  cases.push_back({bad_sphere, v1::ERROR_CODE_INVALID_ARGUMENT});
  v1::ClientMessage bad_index = stream_request(15, "tetrahedron", 0, 1);
  bad_index.mutable_stream_request()->mutable_selection()->mutable_triangles()->add_indices(99);
  cases.push_back({bad_index, v1::ERROR_CODE_INVALID_ARGUMENT});
  for (const Case& c : cases) {
    ASSERT_FALSE(client.send(c.message));
    const std::uint32_t id = c.message.stream_request().stream_id();
    auto logs = collect(client, {id});
    if (id == 15) {
      // Indices are checked against the mesh when the stream starts: ModelInfo, then the Error.
      EXPECT_TRUE(logs[id].info.has_value());
    }
    ASSERT_TRUE(logs[id].error.has_value()) << id;
    EXPECT_EQ(logs[id].error->code(), c.code) << id << ": " << logs[id].error->message();
    EXPECT_TRUE(logs[id].bands.empty());
  }
  // Still serving on the same connection.
  ASSERT_FALSE(client.send(stream_request(20, "tetrahedron", 0, 2)));
  auto ok = collect(client, {20});
  ASSERT_TRUE(ok[20].end.has_value());
  EXPECT_EQ(ok[20].bands.size(), 3u);
  v1::ClientMessage info;
  info.mutable_get_model_info()->set_model_id("unit-cube");
  ASSERT_FALSE(client.send(info));
  auto reply = client.receive();
  ASSERT_TRUE(reply && reply->has_model_info());
  EXPECT_EQ(reply->model_info().triangles(), 12u);
}

TEST(LiveServer, StreamLimitsAndReusedIds) {
  ServerLimits limits = test::test_limits();
  limits.max_streams_per_connection = 2;
  limits.max_streams = 3;
  LiveServer server(test::test_options(limits));
  WsClient a(server.port()), b(server.port());
  ASSERT_TRUE(a.open());
  ASSERT_TRUE(b.open());
  // Slow streams stay open.
  for (std::uint32_t id : {1u, 2u}) ASSERT_FALSE(a.send(stream_request(id, "icosphere2", 0, 20, v1::ENCODING_FLOAT64, 200)));
  ASSERT_FALSE(a.send(stream_request(3, "icosphere2", 0, 20)));
  auto next_error = [](WsClient& c) -> std::optional<v1::Error> {
    for (int i = 0; i < 50; ++i) {
      auto m = c.receive();
      if (!m) return std::nullopt;
      if (m->has_error()) return m->error();
    }
    return std::nullopt;
  };
  auto per_connection = next_error(a);
  ASSERT_TRUE(per_connection.has_value());
  EXPECT_EQ(per_connection->code(), v1::ERROR_CODE_OVERLOADED);
  EXPECT_EQ(per_connection->stream_id(), 3u);
  // Sent only now, so that a's streams are the first two of the server's three.
  ASSERT_FALSE(b.send(stream_request(1, "icosphere2", 0, 20, v1::ENCODING_FLOAT64, 200)));
  ASSERT_FALSE(b.send(stream_request(2, "icosphere2", 0, 20)));
  auto global = next_error(b);
  ASSERT_TRUE(global.has_value());
  EXPECT_EQ(global->code(), v1::ERROR_CODE_OVERLOADED);
  EXPECT_EQ(global->stream_id(), 2u);
  // Reusing an open id ends that stream with an Error carrying the id.
  ASSERT_FALSE(a.send(stream_request(1, "icosphere2", 0, 1)));
  auto reused = next_error(a);
  ASSERT_TRUE(reused.has_value());
  EXPECT_EQ(reused->code(), v1::ERROR_CODE_INVALID_ARGUMENT);
  EXPECT_EQ(reused->stream_id(), 1u);
}

TEST(LiveServer, OversizedFrameClosesWith1009AndTheServerKeepsServing) {
  LiveServer server;
  {
    WsClient client(server.port());
    ASSERT_TRUE(client.open());
    // The server stops reading at the frame header and closes with 1009; a client still busy
    // writing the rest of the frame may see the connection reset before it reads the close frame.
    const beast::error_code sent = client.send_raw(std::string(kDefaultMaxClientMessageBytes + 1, 'x'));
    const int code = sent ? 0 : client.read_until_closed();
    if (code != static_cast<int>(websocket::close_code::too_big)) {
      const beast::error_code ec = sent ? sent : client.last_error;
      EXPECT_TRUE(ec == net::error::connection_reset || ec == net::error::broken_pipe || ec == net::error::eof ||
                  ec == net::error::not_connected || ec == beast::http::error::end_of_stream)
          << ec.message();
    }
  }
  WsClient again(server.port());
  ASSERT_TRUE(again.open());
  ASSERT_FALSE(again.send(stream_request(1, "unit-cube", 0, 1)));
  EXPECT_TRUE(collect(again, {1})[1].end.has_value());
  EXPECT_GE(server.service().metrics().websocket_protocol_errors.load(), 1u);
}

TEST(LiveServer, UpgradeNeedsTheSubprotocol) {
  LiveServer server;
  WsClient client(server.port(), "");
  EXPECT_FALSE(client.open());
  const HttpResult health = http_request(server.port(), http::verb::get, "/healthz");
  EXPECT_EQ(health.response.result(), http::status::ok);
}

}  // namespace
}  // namespace chihat::server
