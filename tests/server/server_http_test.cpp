// The real server on 127.0.0.1, port 0, over HTTP: band requests that agree with the stream and
// revalidate, uploads (token, size limits) and the per-client rate limit.
#include <gtest/gtest.h>

#include <atomic>
#include <chrono>
#include <map>
#include <optional>
#include <thread>

#include <boost/asio/connect.hpp>
#include <boost/asio/io_context.hpp>
#include <boost/asio/ip/tcp.hpp>
#include <boost/beast/core.hpp>
#include <boost/beast/http.hpp>
#include <boost/beast/websocket.hpp>
#include <google/protobuf/io/coded_stream.h>

#include "chihat/mesh/mesh_io.hpp"
#include "live_server.hpp"

namespace chihat::server {
namespace {

using namespace test::net_test_names;
using test::collect;
using test::LiveServer;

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

}  // namespace
}  // namespace chihat::server
