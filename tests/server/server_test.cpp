// The real server on 127.0.0.1, port 0, with Beast WebSocket and HTTP clients: streams, limits,
// malformed input, back-pressure, shutdown (in process) and SIGTERM (a child chihat-server).
#include <gtest/gtest.h>

#include <poll.h>
#include <signal.h>
#include <spawn.h>
#include <sys/wait.h>
#include <unistd.h>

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
#include <google/protobuf/io/coded_stream.h>

#include "chihat/bands/band_codec.hpp"
#include "chihat/mesh/mesh_io.hpp"
#include "chihat/v1/chihat.pb.h"
#include "chihat/wire/codes.hpp"
#include "net/server.hpp"
#include "net_test_client.hpp"
#include "support/server_child.hpp"
#include "server_test_support.hpp"

extern char** environ;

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
using test::WsClient;

using test::stream_request;

struct StreamLog {
  std::optional<v1::ModelInfo> info;
  std::vector<v1::Band> bands;
  std::optional<v1::EndOfStream> end;
  std::optional<v1::Error> error;
  bool finished() const { return end.has_value() || error.has_value(); }
};

// Reads messages until every stream of `ids` has ended (EndOfStream or an Error carrying its
// id). ModelInfo messages are attributed to the stream opened next in `ids` order.
std::map<std::uint32_t, StreamLog> collect(WsClient& client, std::vector<std::uint32_t> ids,
                                           std::vector<v1::Error>* stray_errors = nullptr) {
  std::map<std::uint32_t, StreamLog> logs;
  std::size_t infos = 0;
  auto all_done = [&] {
    return std::all_of(ids.begin(), ids.end(), [&](std::uint32_t id) { return logs[id].finished(); });
  };
  while (!all_done()) {
    auto message = client.receive();
    if (!message) {
      ADD_FAILURE() << "connection ended: " << client.last_error.message();
      break;
    }
    switch (message->kind_case()) {
      case v1::ServerMessage::kModelInfo:
        if (infos < ids.size()) logs[ids[infos++]].info = message->model_info();
        break;
      case v1::ServerMessage::kBand:
        logs[message->band().stream_id()].bands.push_back(message->band());
        break;
      case v1::ServerMessage::kEndOfStream:
        logs[message->end_of_stream().stream_id()].end = message->end_of_stream();
        break;
      case v1::ServerMessage::kError:
        if (message->error().has_stream_id()) {
          logs[message->error().stream_id()].error = message->error();
        } else if (stray_errors) {
          stray_errors->push_back(message->error());
        } else {
          ADD_FAILURE() << "error without stream id: " << message->error().message();
        }
        break;
      default:
        ADD_FAILURE() << "unexpected message";
    }
  }
  return logs;
}

// The server computes whole-model bands with the vectorised surface engine, equal to the fan of
// fourier_coefficients to rounding: within 1e-13 of c_0 = V/L³ (exact_frame_engine.hpp).
void expect_library_values(const std::vector<std::complex<double>>& got,
                           const std::vector<std::complex<double>>& expected, double scale, int band) {
  ASSERT_EQ(got.size(), expected.size()) << "band " << band;
  for (std::size_t j = 0; j < got.size(); ++j) {
    EXPECT_LE(std::abs(got[j] - expected[j]), 1e-13 * scale) << "band " << band << " #" << j;
  }
}

std::vector<std::complex<double>> decoded(const v1::Band& band) {
  auto encoding = wire::encoding_from_proto(band.encoding());
  EXPECT_TRUE(encoding.ok());
  auto values = decode_band(band.payload(), *encoding, static_cast<int>(band.band()));
  EXPECT_TRUE(values.ok()) << (values ? "" : values.error().message);
  return values ? *values : std::vector<std::complex<double>>{};
}

class LiveServer {
 public:
  explicit LiveServer(ServiceOptions options = test::test_options()) {
    service_ = test::make_service(dir_, std::move(options));
    ListenOptions listen;
    listen.address = "127.0.0.1";
    listen.port = 0;
    listen.io_threads = 2;
    listen.handle_signals = false;
    server_ = std::make_unique<Server>(*service_, listen);
    auto started = server_->start();
    EXPECT_TRUE(started.ok()) << (started ? "" : started.error().message);
    thread_ = std::thread([this] { server_->run(); });
  }
  ~LiveServer() { stop(); }

  // Requests the shutdown and waits for run() to return; the time it took.
  std::chrono::milliseconds stop() {
    if (!thread_.joinable()) return {};
    const auto start = Clock::now();
    server_->request_shutdown();
    thread_.join();
    return std::chrono::duration_cast<std::chrono::milliseconds>(Clock::now() - start);
  }
  std::uint16_t port() const { return server_->port(); }
  Service& service() { return *service_; }

 private:
  test::ModelDirectory dir_;
  std::unique_ptr<Service> service_;
  std::unique_ptr<Server> server_;
  std::thread thread_;
};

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
    for (std::size_t j = 0; j < got.size(); ++j) EXPECT_EQ(got[j], expected[j]);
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

TEST(LiveServer, HttpAgreesWithTheStreamAndRevalidates) {
  LiveServer server;
  WsClient client(server.port());
  ASSERT_TRUE(client.open());
  ASSERT_FALSE(client.send(stream_request(1, "knight-1k", 0, 3, v1::ENCODING_FLOAT32)));
  auto logs = collect(client, {1});
  ASSERT_EQ(logs[1].bands.size(), 4u);
  const std::string target = "/v1/models/knight-1k/bands?from=0&to=3";
  const HttpResult proto =
      http_request(server.port(), http::verb::get, target, {}, {{http::field::accept, "application/protobuf"}});
  ASSERT_FALSE(proto.ec) << proto.ec.message();
  ASSERT_EQ(proto.response.result(), http::status::ok);
  google::protobuf::io::CodedInputStream in(reinterpret_cast<const std::uint8_t*>(proto.response.body().data()),
                                            static_cast<int>(proto.response.body().size()));
  for (std::size_t i = 0; i < 4; ++i) {
    ASSERT_EQ(in.ReadTag(), (1u << 3) | 2u);
    std::uint32_t length = 0;
    ASSERT_TRUE(in.ReadVarint32(&length));
    const auto limit = in.PushLimit(static_cast<int>(length));
    v1::Band band;
    ASSERT_TRUE(band.ParseFromCodedStream(&in));
    in.PopLimit(limit);
    EXPECT_EQ(band.payload(), logs[1].bands[i].payload()) << "band " << i;
  }
  const std::string etag(proto.response[http::field::etag]);
  const HttpResult revalidated = http_request(server.port(), http::verb::get, target, {},
                                              {{http::field::accept, "application/protobuf"},
                                               {http::field::if_none_match, etag}});
  EXPECT_EQ(revalidated.response.result(), http::status::not_modified);
  EXPECT_TRUE(revalidated.response.body().empty());
  const HttpResult metrics = http_request(server.port(), http::verb::get, "/metrics");
  EXPECT_NE(metrics.response.body().find("chihat_http_requests_total{code=\"304\"} 1"), std::string::npos);
  EXPECT_NE(metrics.response.body().find("chihat_bands_sent_total 4"), std::string::npos);
}

TEST(LiveServer, UploadOverTheNetworkNeedsTheTokenAndIsSizeLimited) {
  ServerLimits limits = test::test_limits();
  limits.max_upload_bytes = 4096;
  LiveServer server(test::test_options(limits));
  std::ifstream in(test::data_dir() / "reference" / "unit-cube.off", std::ios::binary);
  const std::string cube((std::istreambuf_iterator<char>(in)), std::istreambuf_iterator<char>());
  const auto auth = std::make_pair(http::field::authorization, std::string("Bearer ") + test::kTestToken);
  EXPECT_EQ(http_request(server.port(), http::verb::put, "/v1/models/cube2", cube).response.result(),
            http::status::unauthorized);
  const HttpResult created = http_request(server.port(), http::verb::put, "/v1/models/cube2", cube, {auth});
  ASSERT_EQ(created.response.result(), http::status::created) << created.response.body();
  WsClient client(server.port());
  ASSERT_TRUE(client.open());
  ASSERT_FALSE(client.send(stream_request(1, "cube2", 0, 2)));
  EXPECT_EQ(collect(client, {1})[1].bands.size(), 3u);
  const HttpResult too_big = http_request(server.port(), http::verb::put, "/v1/models/big", std::string(5000, ' '), {auth});
  EXPECT_EQ(too_big.response.result(), http::status::payload_too_large);
  EXPECT_EQ(http_request(server.port(), http::verb::delete_, "/v1/models/cube2", {}, {auth}).response.result(),
            http::status::no_content);
  EXPECT_EQ(http_request(server.port(), http::verb::get, "/v1/models/cube2").response.result(), http::status::not_found);
}

// Uploads over Beast's own 1 MB body default are accepted up to the configured limit (they were
// once refused with a 400 while the header was parsed).
TEST(LiveServer, UploadOverOneMegabyteIsAccepted) {
  ServerLimits limits = test::test_limits();
  limits.max_upload_bytes = std::size_t{16} << 20;
  LiveServer server(test::test_options(limits));
  TriangleMesh fine = chihat::test::make_box({0, 0, 0}, {1, 1, 1});
  for (int i = 0; i < 6; ++i) fine = chihat::test::subdivide4(fine);  // 49 152 triangles
  auto ply = encode_mesh(fine, MeshFormat::kPly);
  ASSERT_TRUE(ply.ok());
  ASSERT_GT(ply->size(), std::size_t{1} << 20);
  const auto auth = std::make_pair(http::field::authorization, std::string("Bearer ") + test::kTestToken);
  const HttpResult created = http_request(server.port(), http::verb::put, "/v1/models/fine-box", *ply, {auth});
  ASSERT_EQ(created.response.result(), http::status::created) << created.response.body();
  EXPECT_NE(created.response.body().find("\"triangles\":49152"), std::string::npos) << created.response.body();
}

TEST(LiveServer, RateLimitedClientsGet429AndOverloaded) {
  ServerLimits limits = test::test_limits();
  limits.requests_per_second = 0.5;
  limits.request_burst = 3;
  LiveServer server(test::test_options(limits));
  EXPECT_EQ(http_request(server.port(), http::verb::get, "/healthz").response.result(), http::status::ok);
  EXPECT_EQ(http_request(server.port(), http::verb::get, "/healthz").response.result(), http::status::ok);
  WsClient client(server.port());  // the upgrade request takes the third token
  ASSERT_TRUE(client.open());
  const HttpResult limited = http_request(server.port(), http::verb::get, "/healthz");
  EXPECT_EQ(limited.response.result(), http::status::too_many_requests);
  ASSERT_FALSE(client.send(stream_request(1, "unit-cube", 0, 1)));
  auto logs = collect(client, {1});
  ASSERT_TRUE(logs[1].error.has_value());
  EXPECT_EQ(logs[1].error->code(), v1::ERROR_CODE_OVERLOADED);
}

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
  chihat::test::ServerChild server(CHIHAT_SERVER_PATH, {"--models", dir.path().string(), "--port", "0", "--listen", "127.0.0.1",
                                                        "--log-level", "warn", "--shutdown-timeout", "3", "--workers", "2"});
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
