// StreamClient against a real chihat-server (child process on an ephemeral port) and against a
// fake WebSocket server that sends what a hostile or broken server might.

#include <boost/asio/ip/tcp.hpp>
#include <boost/beast/core.hpp>
#include <boost/beast/websocket.hpp>

#include <atomic>
#include <cstring>
#include <limits>
#include <mutex>
#include <optional>
#include <cmath>
#include <functional>
#include <thread>

#include "chihat/client/stream_client.hpp"
#include "chihat/bands/band_codec.hpp"
#include "chihat/mesh/draco_codec.hpp"
#include "chihat/v1/chihat.pb.h"
#include "chihat/wire/final_mesh.hpp"
#include "client_test_support.hpp"

namespace chihat::client {
namespace {

using namespace std::chrono_literals;
namespace beast = boost::beast;
namespace websocket = beast::websocket;
namespace net = boost::asio;
using tcp = net::ip::tcp;

// Waits until the stream is over (or `timeout`); returns the last snapshot.
StreamSnapshot wait_done(StreamClient& client, std::chrono::milliseconds timeout = 60s) {
  const auto deadline = std::chrono::steady_clock::now() + timeout;
  StreamSnapshot s = client.snapshot();
  while (std::chrono::steady_clock::now() < deadline) {
    if (s.state == StreamState::kComplete || s.state == StreamState::kFailed || s.state == StreamState::kCancelled) break;
    s = client.wait_for_update(s.version, 200ms);
  }
  return s;
}

// |received - library| per component against the encoding's documented bound, plus the
// frame engine's own agreement with the fan (1e-13 V/L³ in the cache tests; 1e-12 here).
void expect_bands_match(const ModelBands& got, const TriangleMesh& mesh, BandEncoding encoding, int from, int to,
                        double volume) {
  const double l3 = std::pow(got.frame.period(), 3);
  const double engine = 1e-12 * volume / l3;
  for (int b = from; b <= to; ++b) {
    const auto want = test::library_band(mesh, got.frame, b);
    const auto& have = got.bands[static_cast<std::size_t>(b)];
    ASSERT_EQ(have.size(), want.size()) << "band " << b;
    double scale = 0;
    for (const auto& v : want) scale = std::max({scale, std::abs(v.real()), std::abs(v.imag())});
    for (std::size_t i = 0; i < want.size(); ++i) {
      for (int part = 0; part < 2; ++part) {
        const double w = part ? want[i].imag() : want[i].real();
        const double h = part ? have[i].imag() : have[i].real();
        double bound = engine;
        if (encoding == BandEncoding::kFloat32) bound += std::ldexp(std::abs(w), -24) * 1.01;
        if (encoding == BandEncoding::kQuantized16) bound += quantized16_error_bound(scale) * 1.01 + engine;
        ASSERT_LE(std::abs(h - w), bound) << "band " << b << " value " << i << " part " << part << " "
                                          << to_string(encoding);
      }
    }
  }
}

class StreamClientTest : public ::testing::Test {
 protected:
  void SetUp() override { ASSERT_TRUE(server_.start()); }
  ClientOptions options() {
    ClientOptions o;
    o.url = *parse_server_url(server_.url());
    o.connect_timeout = 5s;
    o.read_timeout = 30s;
    return o;
  }
  test::ServerProcess server_;
};

TEST_F(StreamClientTest, BandsEqualTheLibrarysInEveryEncoding) {
  const TriangleMesh mesh = test::knight();
  for (BandEncoding encoding : kBandEncodings) {
    std::vector<ClientEvent> events;
    std::mutex m;
    StreamClient client(options(), [&](const ClientEvent& e) {
      std::lock_guard lock(m);
      events.push_back(e);
    });
    auto gen = client.request({.model_id = "knight-1k", .bands = {0, 10}, .encoding = encoding, .selection = {},
                               .max_bytes_per_second = 0});
    ASSERT_TRUE(gen.ok());
    const auto s = wait_done(client);
    ASSERT_EQ(s.state, StreamState::kComplete) << s.message;
    ASSERT_TRUE(s.model);
    EXPECT_EQ(s.model->id, "knight-1k");
    EXPECT_EQ(s.model->triangles, mesh.triangles.size());
    EXPECT_EQ(s.complete_band, 10);
    EXPECT_EQ(s.coefficients, cumulative_size(10));
    std::size_t payload = 0;
    for (int b = 0; b <= 10; ++b) payload += encoded_size(encoding, band_size(b));
    EXPECT_EQ(s.payload_bytes, payload);
    EXPECT_GT(s.bytes_received, payload);
    ASSERT_TRUE(s.first_band_seconds);
    EXPECT_LE(*s.first_band_seconds, s.seconds_since_connect);
    auto bands = client.bands_through(10);
    ASSERT_TRUE(bands);
    EXPECT_EQ(bands->frame.period(), s.model->frame_period);
    expect_bands_match(*bands, mesh, encoding, 0, 10, s.model->volume);
    EXPECT_FALSE(client.bands_through(11));
    client.stop();
    std::lock_guard lock(m);
    int band_events = 0;
    for (const auto& e : events) band_events += e.kind == ClientEvent::Kind::kBand;
    EXPECT_EQ(band_events, 11);
  }
}

TEST_F(StreamClientTest, ARangeAboveZeroIsZeroFilledBelow) {
  const TriangleMesh mesh = test::knight();
  StreamClient client(options());
  ASSERT_TRUE(client.request({.model_id = "knight-1k", .bands = {4, 6}, .encoding = BandEncoding::kFloat64,
                              .selection = {}, .max_bytes_per_second = 0}).ok());
  const auto s = wait_done(client);
  ASSERT_EQ(s.state, StreamState::kComplete) << s.message;
  EXPECT_EQ(s.coefficients, cumulative_size(6) - cumulative_size(3));
  auto bands = client.bands_through(6);
  ASSERT_TRUE(bands);
  for (int b = 0; b < 4; ++b) {
    for (const auto& v : bands->bands[static_cast<std::size_t>(b)]) EXPECT_EQ(v, std::complex<double>(0, 0));
  }
  expect_bands_match(*bands, mesh, BandEncoding::kFloat64, 4, 6, s.model->volume);
}

TEST_F(StreamClientTest, ANewRequestCancelsTheOldOneOnTheSameConnection) {
  StreamClient client(options());
  // Slow first stream (a rate limit), replaced by a small one: only the second completes.
  auto first = client.request({.model_id = "knight-1k", .bands = {0, 20}, .encoding = BandEncoding::kFloat64,
                               .selection = {}, .max_bytes_per_second = 20000});
  ASSERT_TRUE(first.ok());
  auto s = client.snapshot();
  while (s.complete_band < 1 && s.state != StreamState::kFailed) s = client.wait_for_update(s.version, 200ms);
  ASSERT_NE(s.state, StreamState::kFailed) << s.message;
  auto second = client.request({.model_id = "unit-cube", .bands = {0, 3}, .encoding = BandEncoding::kFloat32,
                                .selection = *parse_selection_text("indices:0..12"), .max_bytes_per_second = 0});
  ASSERT_TRUE(second.ok());
  EXPECT_GT(*second, *first);
  s = wait_done(client);
  EXPECT_EQ(s.generation, *second);
  ASSERT_EQ(s.state, StreamState::kComplete) << s.message;
  EXPECT_EQ(s.model->id, "unit-cube");
  EXPECT_EQ(s.complete_band, 3);
  EXPECT_EQ(s.coefficients, cumulative_size(3));
  client.cancel();  // nothing open: no-op
  EXPECT_EQ(client.snapshot().state, StreamState::kComplete);
}

TEST_F(StreamClientTest, CancelAndStop) {
  StreamClient client(options());
  ASSERT_TRUE(client.request({.model_id = "knight-1k", .bands = {0, 20}, .encoding = BandEncoding::kFloat64,
                              .selection = {}, .max_bytes_per_second = 20000}).ok());
  auto s = client.snapshot();
  while (s.complete_band < 0 && s.state != StreamState::kFailed) s = client.wait_for_update(s.version, 200ms);
  client.cancel();
  s = client.snapshot();
  EXPECT_EQ(s.state, StreamState::kCancelled);
  const int held = s.complete_band;
  std::this_thread::sleep_for(300ms);
  EXPECT_EQ(client.snapshot().complete_band, held) << "no band is taken after cancel()";
  const auto t0 = std::chrono::steady_clock::now();
  client.stop();
  EXPECT_LT(std::chrono::steady_clock::now() - t0, 2s);
  EXPECT_FALSE(client.request({.model_id = "knight-1k", .bands = {0, 1}, .encoding = BandEncoding::kFloat32,
                               .selection = {}, .max_bytes_per_second = 0}).ok());
}

TEST_F(StreamClientTest, UnknownModelAndBandAboveMax) {
  StreamClient client(options());
  ASSERT_TRUE(client.request({.model_id = "no-such-model", .bands = {0, 4}, .encoding = BandEncoding::kFloat32,
                              .selection = {}, .max_bytes_per_second = 0}).ok());
  auto s = wait_done(client);
  EXPECT_EQ(s.state, StreamState::kFailed);
  EXPECT_EQ(s.failure, FailureKind::kNotFound);
  EXPECT_NE(s.message.find("no-such-model"), std::string::npos) << s.message;
  ASSERT_TRUE(client.request({.model_id = "knight-1k", .bands = {0, 30}, .encoding = BandEncoding::kFloat32,
                              .selection = {}, .max_bytes_per_second = 0}).ok());
  s = wait_done(client);
  EXPECT_EQ(s.failure, FailureKind::kInvalidArgument);
  EXPECT_NE(s.message.find("served up to band 24"), std::string::npos) << s.message;
  // Requests the library refuses before any I/O.
  EXPECT_FALSE(client.request({.model_id = "bad id!", .bands = {0, 1}, .encoding = BandEncoding::kFloat32,
                               .selection = {}, .max_bytes_per_second = 0}).ok());
  EXPECT_FALSE(client.request({.model_id = "knight-1k", .bands = {5, 2}, .encoding = BandEncoding::kFloat32,
                               .selection = {}, .max_bytes_per_second = 0}).ok());
}

TEST_F(StreamClientTest, ModelInfoOverHttp) {
  auto info = fetch_model_info(*parse_server_url(server_.url()), "knight-1k");
  ASSERT_TRUE(info.ok()) << info.error().message;
  EXPECT_EQ(info->triangles, 1000u);
  EXPECT_EQ(info->max_band, 24);
  EXPECT_GT(info->frame_period, 0);
  auto missing = fetch_model_info(*parse_server_url(server_.url()), "nope");
  ASSERT_FALSE(missing.ok());
  EXPECT_EQ(missing.error().code, ErrorCode::kNotFound);
}

TEST_F(StreamClientTest, BrokenStreamFailsWithoutReconnect) {
  StreamClient client(options());
  ASSERT_TRUE(client.request({.model_id = "knight-1k", .bands = {0, 20}, .encoding = BandEncoding::kFloat64,
                              .selection = {}, .max_bytes_per_second = 30000}).ok());
  auto s = client.snapshot();
  while (s.complete_band < 3 && s.state == StreamState::kConnecting) s = client.wait_for_update(s.version, 200ms);
  while (s.complete_band < 3 && s.state == StreamState::kStreaming) s = client.wait_for_update(s.version, 200ms);
  ASSERT_GE(s.complete_band, 3) << s.message;
  server_.kill();
  s = wait_done(client, 10s);
  EXPECT_EQ(s.state, StreamState::kFailed);
  EXPECT_EQ(s.failure, FailureKind::kBroken);
  EXPECT_NE(s.message.find("stream broken after band"), std::string::npos) << s.message;
  EXPECT_LT(s.complete_band, 20);
}

TEST_F(StreamClientTest, ReconnectResumesFromTheFirstIncompleteBand) {
  const TriangleMesh mesh = test::knight();
  ClientOptions o = options();
  o.reconnect_attempts = 10;
  o.reconnect_backoff = 100ms;
  o.reconnect_backoff_max = 1s;
  StreamClient client(o);
  ASSERT_TRUE(client.request({.model_id = "knight-1k", .bands = {0, 16}, .encoding = BandEncoding::kFloat64,
                              .selection = {}, .max_bytes_per_second = 40000}).ok());
  auto s = client.snapshot();
  while (s.complete_band < 4 && (s.state == StreamState::kConnecting || s.state == StreamState::kStreaming)) {
    s = client.wait_for_update(s.version, 200ms);
  }
  ASSERT_GE(s.complete_band, 4) << s.message;
  ASSERT_LT(s.complete_band, 16) << "the stream should still be running; lower the rate";
  const std::size_t before = s.coefficients;
  ASSERT_TRUE(server_.restart());
  s = wait_done(client, 60s);
  ASSERT_EQ(s.state, StreamState::kComplete) << s.message;
  EXPECT_GE(s.reconnects, 1);
  EXPECT_EQ(s.complete_band, 16);
  // Every band once: the resume asked only for the bands not yet complete.
  EXPECT_EQ(s.coefficients, cumulative_size(16));
  EXPECT_GT(s.coefficients, before);
  auto bands = client.bands_through(16);
  ASSERT_TRUE(bands);
  expect_bands_match(*bands, mesh, BandEncoding::kFloat64, 0, 16, s.model->volume);
}

TEST(StreamClientNoServer, UnreachableFailsWithTheAddress) {
  // A port nobody listens on: bind one, note it, close it.
  net::io_context ioc;
  tcp::acceptor a(ioc, {net::ip::make_address("127.0.0.1"), 0});
  const auto port = a.local_endpoint().port();
  a.close();
  ClientOptions o;
  o.url = *parse_server_url("ws://127.0.0.1:" + std::to_string(port));
  o.reconnect_attempts = 2;
  o.reconnect_backoff = 10ms;
  StreamClient client(o);
  ASSERT_TRUE(client.request({.model_id = "m", .bands = {0, 2}, .encoding = BandEncoding::kFloat32, .selection = {},
                              .max_bytes_per_second = 0}).ok());
  const auto s = wait_done(client, 10s);
  EXPECT_EQ(s.state, StreamState::kFailed);
  EXPECT_EQ(s.failure, FailureKind::kUnreachable);
  EXPECT_NE(s.message.find("127.0.0.1:" + std::to_string(port)), std::string::npos) << s.message;
  EXPECT_NE(s.message.find("after 2 reconnects"), std::string::npos) << s.message;
}

// ---------------------------------------------------------------------------------------------
// A fake server: accepts one WebSocket, answers GetModelInfo / StreamRequest by a script.

class FakeServer {
 public:
  using Script = std::function<void(websocket::stream<tcp::socket>&)>;
  explicit FakeServer(Script script, bool offer_subprotocol = true)
      : acceptor_(ioc_, {net::ip::make_address("127.0.0.1"), 0}) {
    port_ = acceptor_.local_endpoint().port();
    thread_ = std::thread([this, script = std::move(script), offer_subprotocol] {
      beast::error_code ec;
      tcp::socket socket(ioc_);
      acceptor_.accept(socket, ec);
      if (ec) return;
      websocket::stream<tcp::socket> ws(std::move(socket));
      ws.set_option(websocket::stream_base::decorator([offer_subprotocol](websocket::response_type& res) {
        if (offer_subprotocol) res.set(beast::http::field::sec_websocket_protocol, "chihat.v1");
      }));
      ws.accept(ec);
      if (ec) return;
      ws.binary(true);
      try {
        script(ws);
        // Then hold the connection until the client drops it.
        beast::flat_buffer buffer;
        for (;;) ws.read(buffer), buffer.clear();
      } catch (const std::exception&) {
      }
    });
  }
  ~FakeServer() {
    beast::error_code ec;
    acceptor_.close(ec);
    thread_.join();
  }
  std::string url() const { return "ws://127.0.0.1:" + std::to_string(port_); }

 private:
  net::io_context ioc_;
  tcp::acceptor acceptor_;
  std::uint16_t port_ = 0;
  std::thread thread_;
};

v1::ClientMessage read_client(websocket::stream<tcp::socket>& ws) {
  beast::flat_buffer buffer;
  ws.read(buffer);
  v1::ClientMessage msg;
  msg.ParseFromString(beast::buffers_to_string(buffer.data()));
  return msg;
}

void send(websocket::stream<tcp::socket>& ws, const v1::ServerMessage& msg) {
  ws.write(net::buffer(msg.SerializeAsString()));
}

v1::ServerMessage good_info() {
  v1::ServerMessage msg;
  auto* info = msg.mutable_model_info();
  info->set_id("m");
  info->set_triangles(12);
  info->set_volume(1);
  info->mutable_frame_centre()->set_x(0.5);
  info->set_frame_period(2);
  info->set_max_band(8);
  return msg;
}

v1::ServerMessage good_band(std::uint32_t stream_id, int b) {
  v1::ServerMessage msg;
  auto* band = msg.mutable_band();
  band->set_stream_id(stream_id);
  band->set_model_id("m");
  band->set_band(static_cast<std::uint32_t>(b));
  band->set_encoding(v1::ENCODING_FLOAT32);
  band->set_count(static_cast<std::uint32_t>(band_size(b)));
  std::vector<std::complex<double>> values(band_size(b), {0.25, -0.5});
  band->set_payload(*encode_band(values, BandEncoding::kFloat32));
  return msg;
}

// Info and StreamRequest exchanged properly, then `then` with the request's stream id.
FakeServer::Script after_request(std::function<void(websocket::stream<tcp::socket>&, std::uint32_t)> then) {
  return [then = std::move(then)](websocket::stream<tcp::socket>& ws) {
    read_client(ws);  // GetModelInfo
    send(ws, good_info());
    const auto req = read_client(ws);
    send(ws, good_info());
    then(ws, req.stream_request().stream_id());
  };
}

StreamSnapshot run_against(const FakeServer& fake, std::size_t max_message = std::size_t{256} << 20,
                           std::optional<int> final_mesh_bits = std::nullopt) {
  ClientOptions o;
  o.url = *parse_server_url(fake.url());
  o.max_message_bytes = max_message;
  o.reconnect_attempts = 3;  // protocol errors are not retried: the failure must say so at once
  StreamClient client(o);
  EXPECT_TRUE(client.request({.model_id = "m", .bands = {0, 4}, .encoding = BandEncoding::kFloat32, .selection = {},
                              .max_bytes_per_second = 0, .tolerance = 0, .final_mesh_bits = final_mesh_bits}).ok());
  auto s = wait_done(client, 10s);
  client.stop();
  return s;
}

void expect_protocol_error(const StreamSnapshot& s, const std::string& what) {
  EXPECT_EQ(s.state, StreamState::kFailed) << s.message;
  EXPECT_EQ(s.failure, FailureKind::kProtocol) << s.message;
  EXPECT_NE(s.message.find(what), std::string::npos) << s.message;
  EXPECT_EQ(s.reconnects, 0);
}

TEST(StreamClientHostileServer, GarbageFrame) {
  FakeServer fake([](websocket::stream<tcp::socket>& ws) {
    read_client(ws);
    ws.write(net::buffer(std::string("\xff\xff\xff\xff\x0f garbage", 13)));
  });
  expect_protocol_error(run_against(fake), "does not parse as chihat.v1.ServerMessage");
}

TEST(StreamClientHostileServer, TextFrame) {
  FakeServer fake([](websocket::stream<tcp::socket>& ws) {
    read_client(ws);
    ws.text(true);
    ws.write(net::buffer(std::string("hello")));
  });
  expect_protocol_error(run_against(fake), "text frame");
}

TEST(StreamClientHostileServer, BadModelInfo) {
  FakeServer fake([](websocket::stream<tcp::socket>& ws) {
    read_client(ws);
    auto msg = good_info();
    msg.mutable_model_info()->set_frame_period(std::nan(""));
    send(ws, msg);
  });
  expect_protocol_error(run_against(fake), "period");
}

TEST(StreamClientHostileServer, HugeMaxBand) {
  FakeServer fake([](websocket::stream<tcp::socket>& ws) {
    read_client(ws);
    auto msg = good_info();
    msg.mutable_model_info()->set_max_band(4000000000u);
    send(ws, msg);
  });
  expect_protocol_error(run_against(fake), "max_band");
}

TEST(StreamClientHostileServer, WrongCount) {
  FakeServer fake(after_request([](websocket::stream<tcp::socket>& ws, std::uint32_t id) {
    send(ws, good_band(id, 0));
    auto msg = good_band(id, 1);
    msg.mutable_band()->set_count(4000000000u);
    send(ws, msg);
  }));
  expect_protocol_error(run_against(fake), "band 1: count 4000000000, expected " + std::to_string(band_size(1)));
}

TEST(StreamClientHostileServer, ShortPayload) {
  FakeServer fake(after_request([](websocket::stream<tcp::socket>& ws, std::uint32_t id) {
    auto msg = good_band(id, 0);
    msg.mutable_band()->mutable_payload()->resize(3);
    send(ws, msg);
  }));
  expect_protocol_error(run_against(fake), "payload");
}

TEST(StreamClientHostileServer, NonFiniteValue) {
  FakeServer fake(after_request([](websocket::stream<tcp::socket>& ws, std::uint32_t id) {
    auto msg = good_band(id, 0);
    const float inf = std::numeric_limits<float>::infinity();
    std::memcpy(msg.mutable_band()->mutable_payload()->data(), &inf, sizeof inf);
    send(ws, msg);
  }));
  const auto s = run_against(fake);
  EXPECT_EQ(s.failure, FailureKind::kProtocol) << s.message;
  EXPECT_NE(s.message.find("band 0"), std::string::npos) << s.message;
}

TEST(StreamClientHostileServer, BandOutOfOrderAndBeyondTheRange) {
  FakeServer skip(after_request([](websocket::stream<tcp::socket>& ws, std::uint32_t id) {
    send(ws, good_band(id, 0));
    send(ws, good_band(id, 2));
  }));
  expect_protocol_error(run_against(skip), "band 2 out of order: expected band 1");
  FakeServer huge(after_request([](websocket::stream<tcp::socket>& ws, std::uint32_t id) {
    auto msg = good_band(id, 0);
    msg.mutable_band()->set_band(4000000000u);
    send(ws, msg);
  }));
  expect_protocol_error(run_against(huge), "out of order");
}

TEST(StreamClientHostileServer, UnknownStreamAndWrongEncoding) {
  FakeServer stranger(after_request([](websocket::stream<tcp::socket>& ws, std::uint32_t id) {
    send(ws, good_band(id + 7, 0));
  }));
  expect_protocol_error(run_against(stranger), "never opened");
  FakeServer encoding(after_request([](websocket::stream<tcp::socket>& ws, std::uint32_t id) {
    auto msg = good_band(id, 0);
    msg.mutable_band()->set_encoding(v1::ENCODING_FLOAT64);
    send(ws, msg);
  }));
  expect_protocol_error(run_against(encoding), "encoding float64, requested float32");
}

TEST(StreamClientHostileServer, EarlyEndOfStream) {
  FakeServer fake(after_request([](websocket::stream<tcp::socket>& ws, std::uint32_t id) {
    send(ws, good_band(id, 0));
    v1::ServerMessage end;
    end.mutable_end_of_stream()->set_stream_id(id);
    send(ws, end);
  }));
  expect_protocol_error(run_against(fake), "ended before band 1");
}

TEST(StreamClientHostileServer, OversizedMessage) {
  FakeServer fake([](websocket::stream<tcp::socket>& ws) {
    read_client(ws);
    ws.write(net::buffer(std::string(8192, '\x08')));
  });
  expect_protocol_error(run_against(fake, 1024), "over 1024 bytes");
}

TEST(StreamClientHostileServer, NoSubprotocol) {
  FakeServer fake([](websocket::stream<tcp::socket>&) {}, false);
  expect_protocol_error(run_against(fake), "subprotocol chihat.v1");
}

// The unit cube (12 triangles, as good_info says) as a FinalMesh of stream `id`, lossless.
v1::ServerMessage good_final_mesh(std::uint32_t id) {
  const TriangleMesh cube = chihat::test::reference_mesh("unit-cube.off");
  DracoCounts counts;
  v1::ServerMessage msg;
  wire::fill_final_mesh({*encode_draco(cube, {}, &counts), counts.vertices, counts.triangles, 0}, "m", "", id,
                        *msg.mutable_final_mesh());
  return msg;
}

void send_end(websocket::stream<tcp::socket>& ws, std::uint32_t id) {
  v1::ServerMessage end;
  end.mutable_end_of_stream()->set_stream_id(id);
  end.mutable_end_of_stream()->set_bands_sent(5);
  send(ws, end);
}

// A final mesh is checked like a band: asked for, once, after the last band, its counts and bits
// the decoded mesh's and the request's, the whole model's triangle count; and one asked for must come.
TEST(StreamClientHostileServer, FinalMeshIsCheckedBeforeUse) {
  auto bands_then = [](std::function<void(websocket::stream<tcp::socket>&, std::uint32_t)> tail) {
    return after_request([tail](websocket::stream<tcp::socket>& ws, std::uint32_t id) {
      for (int b = 0; b <= 4; ++b) send(ws, good_band(id, b));
      tail(ws, id);
    });
  };
  FakeServer unasked(bands_then([](auto& ws, std::uint32_t id) { send(ws, good_final_mesh(id)); }));
  expect_protocol_error(run_against(unasked), "did not ask for");
  FakeServer missing(bands_then([](auto& ws, std::uint32_t id) { send_end(ws, id); }));
  expect_protocol_error(run_against(missing, std::size_t{256} << 20, 0), "ended without the final mesh");
  FakeServer early(after_request([](websocket::stream<tcp::socket>& ws, std::uint32_t id) {
    send(ws, good_band(id, 0));
    send(ws, good_final_mesh(id));
  }));
  expect_protocol_error(run_against(early, std::size_t{256} << 20, 0), "the final mesh before band 1");
  FakeServer miscounted(bands_then([](auto& ws, std::uint32_t id) {
    auto msg = good_final_mesh(id);
    msg.mutable_final_mesh()->set_triangle_count(11);
    send(ws, msg);
  }));
  expect_protocol_error(run_against(miscounted, std::size_t{256} << 20, 0), "triangle_count 11, decoded 12");
  FakeServer garbage(bands_then([](auto& ws, std::uint32_t id) {
    auto msg = good_final_mesh(id);
    msg.mutable_final_mesh()->set_draco("not draco at all");
    send(ws, msg);
  }));
  expect_protocol_error(run_against(garbage, std::size_t{256} << 20, 0), "final mesh: not a Draco triangle mesh");
  FakeServer bits(bands_then([](auto& ws, std::uint32_t id) { send(ws, good_final_mesh(id)); }));
  expect_protocol_error(run_against(bits, std::size_t{256} << 20, 14), "position_bits 0, requested 14");
  FakeServer twice(bands_then([](auto& ws, std::uint32_t id) {
    send(ws, good_final_mesh(id));
    send(ws, good_final_mesh(id));
  }));
  expect_protocol_error(run_against(twice, std::size_t{256} << 20, 0), "a second final mesh");
  FakeServer good(bands_then([](auto& ws, std::uint32_t id) {
    send(ws, good_final_mesh(id));
    send_end(ws, id);
  }));
  const auto s = run_against(good, std::size_t{256} << 20, 0);
  EXPECT_EQ(s.state, StreamState::kComplete) << s.message;
  ASSERT_TRUE(s.final_mesh.has_value());
  EXPECT_EQ(s.final_mesh->triangles, 12u);
  EXPECT_EQ(s.final_mesh->position_bits, 0);
}

TEST(StreamClientHostileServer, AValidStreamFromTheFakeCompletes) {
  // The fake itself is right when it behaves: the failures above are the client's checks.
  FakeServer fake(after_request([](websocket::stream<tcp::socket>& ws, std::uint32_t id) {
    for (int b = 0; b <= 4; ++b) send(ws, good_band(id, b));
    v1::ServerMessage end;
    end.mutable_end_of_stream()->set_stream_id(id);
    end.mutable_end_of_stream()->set_bands_sent(5);
    send(ws, end);
  }));
  const auto s = run_against(fake);
  EXPECT_EQ(s.state, StreamState::kComplete) << s.message;
  EXPECT_EQ(s.complete_band, 4);
}

}  // namespace
}  // namespace chihat::client
