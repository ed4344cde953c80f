// The server core without sockets: the rate limiter, the wire parsers, and handle_request over
// a real Service (routing, formats, ETags, errors, uploads and edits).
#include <gtest/gtest.h>

#include <chrono>
#include <cstring>
#include <functional>
#include <future>
#include <mutex>
#include <thread>
#include <fstream>
#include <sstream>

#include <nlohmann/json.hpp>

#include "chihat/bands/band_codec.hpp"
#include "chihat/bands/bands.hpp"
#include "chihat/exact/exact_frame_engine.hpp"
#include "chihat/mesh/mesh_check.hpp"
#include "chihat/store/model_edit.hpp"
#include "chihat/mesh/mesh_io.hpp"
#include "chihat/recon/reconstruct.hpp"
#include "chihat/mesh/selection.hpp"
#include "chihat/wire/codes.hpp"
#include "core/band_formats.hpp"
#include "core/compute_pool.hpp"
#include "core/http_api.hpp"
#include "core/http_query.hpp"
#include "core/rate_limiter.hpp"
#include "server_test_support.hpp"

namespace chihat::server {
namespace {

using json = nlohmann::json;
using test::kTestToken;

Request make_request(http::verb method, std::string target, std::string body = {}) {
  Request r{method, target, 11};
  r.set(http::field::host, "localhost");
  r.body() = std::move(body);
  r.prepare_payload();
  return r;
}

std::string read_file(const std::filesystem::path& path) {
  std::ifstream in(path, std::ios::binary);
  return {std::istreambuf_iterator<char>(in), std::istreambuf_iterator<char>()};
}

// The bands of a protobuf body: a chihat.v1.BandList (band_formats.hpp writes its bytes).
std::vector<v1::Band> parse_band_list(const std::string& body) {
  v1::BandList list;
  EXPECT_TRUE(list.ParseFromString(body));
  return {list.bands().begin(), list.bands().end()};
}

class CoreTest : public ::testing::Test {
 protected:
  void SetUp() override { service_ = test::make_service(dir_); }
  Response get(std::string target, std::vector<std::pair<http::field, std::string>> headers = {}) {
    Request r = make_request(http::verb::get, std::move(target));
    for (auto& [f, v] : headers) r.set(f, v);
    return handle_request(*service_, r, {"127.0.0.1"});
  }
  Response write(http::verb method, std::string target, std::string body, const char* token = kTestToken) {
    Request r = make_request(method, std::move(target), std::move(body));
    if (token) r.set(http::field::authorization, std::string("Bearer ") + token);
    return handle_request(*service_, r, {"127.0.0.1"});
  }
  static json body_json(const Response& r) { return json::parse(r.body()); }
  static void expect_error(const Response& r, http::status status, const char* code) {
    EXPECT_EQ(r.result(), status) << r.body();
    EXPECT_EQ(r[http::field::content_type], "application/json");
    const json j = json::parse(r.body(), nullptr, false);
    ASSERT_TRUE(j.is_object()) << r.body();
    EXPECT_EQ(j.value("code", ""), code) << r.body();
    EXPECT_FALSE(j.value("message", "").empty());
  }

  test::ModelDirectory dir_;
  std::unique_ptr<Service> service_;
};

TEST(RateLimiter, TokenBucketRefillsAtItsRate) {
  RateLimiter limiter(10, 3);
  const auto t0 = RateLimiter::Clock::now();
  EXPECT_TRUE(limiter.allow("a", t0));
  EXPECT_TRUE(limiter.allow("a", t0));
  EXPECT_TRUE(limiter.allow("a", t0));
  EXPECT_FALSE(limiter.allow("a", t0));
  EXPECT_TRUE(limiter.allow("b", t0)) << "buckets are per client";
  EXPECT_TRUE(limiter.allow("a", t0 + std::chrono::milliseconds(100)));
  EXPECT_FALSE(limiter.allow("a", t0 + std::chrono::milliseconds(100)));
  EXPECT_TRUE(RateLimiter(0, 1).allow("x")) << "rate 0 disables limiting";
}

TEST(RateLimiter, TableStaysBounded) {
  RateLimiter limiter(1, 5, 100);
  const auto t0 = RateLimiter::Clock::now();
  for (int i = 0; i < 1000; ++i) limiter.allow("client-" + std::to_string(i), t0);
  EXPECT_LE(limiter.tracked_clients(), 100u);
}

TEST(Wire, WavenumberAndEncodingParsing) {
  auto k = parse_wavenumber("1,-2,3");
  ASSERT_TRUE(k.ok());
  EXPECT_EQ(*k, (Wavenumber{1, -2, 3}));
  for (const char* bad : {"1,2", "1,2,3,4", "a,b,c", "1,2,99999999999", "1, 2,3", "-2147483648,0,0", "0,2147483647,0"}) {
    EXPECT_FALSE(parse_wavenumber(bad).ok()) << bad;  // INT_MIN is refused without std::abs(INT_MIN)
  }
  EXPECT_TRUE(parse_wavenumber("-1000000,0,1000000").ok());
  EXPECT_EQ(*wire::encoding_from_proto(v1::ENCODING_UNSPECIFIED), BandEncoding::kFloat32);
  EXPECT_EQ(*wire::encoding_from_proto(v1::ENCODING_QUANTIZED16), BandEncoding::kQuantized16);
  EXPECT_FALSE(wire::encoding_from_proto(77).ok());
}

TEST(HttpQuery, TargetsSplitByTheOriginFormGrammar) {
  std::string problem;
  auto t = parse_target("/v1/models/x?selection=box%3A0%2C1&from=1&plus=a+b", problem);
  ASSERT_TRUE(t) << problem;
  EXPECT_EQ(t->segments, (std::vector<std::string_view>{"v1", "models", "x"}));
  EXPECT_EQ(*query_value(*t, "selection"), "box:0,1") << "query values are percent-decoded";
  EXPECT_EQ(*query_value(*t, "plus"), "a+b") << "'+' is not a space outside forms";
  EXPECT_EQ(query_value(*t, "to"), nullptr);
  auto raw = parse_target("/v1/models/a%20b/", problem);
  ASSERT_TRUE(raw) << problem;
  EXPECT_EQ(raw->segments, (std::vector<std::string_view>{"v1", "models", "a%20b"}))
      << "segments stay encoded; a trailing slash is tolerated";
  auto sparse = parse_target("/v1?a&&b=&", problem);
  ASSERT_TRUE(sparse) << problem;
  EXPECT_EQ(sparse->query.size(), 2u);
  const auto refusal = [](std::string_view target) {
    std::string why;
    EXPECT_FALSE(parse_target(target, why)) << target;
    return why;
  };
  EXPECT_EQ(refusal("v1/models"), "request target must be an absolute path");
  EXPECT_EQ(refusal("/v1//models"), "empty path segment");
  EXPECT_EQ(refusal("/v1?a=1&a=2"), "query parameter given twice");
  std::string many = "/v1?";
  for (std::size_t i = 0; i <= kMaxQueryParameters; ++i) {
    many += 'p';  // appended piecewise: GCC 12 -Wrestrict misfires on "p" + std::to_string(i)
    many += std::to_string(i);
    many += "=1&";
  }
  EXPECT_EQ(refusal(many), "too many query parameters");
  EXPECT_EQ(refusal("/v1/models?format=a|b"), "request target: byte 0x7c at offset 19 must be percent-encoded (RFC 3986)");
  EXPECT_EQ(refusal("/v1/models?x=%4"), "malformed percent-encoding at offset 13 of the request target");
  EXPECT_EQ(refusal("/v1/m%zz"), "malformed percent-encoding at offset 5 of the request target");
}

TEST_F(CoreTest, TheBearerSchemeIsCaseInsensitive) {
  for (const char* scheme : {"Bearer ", "bearer ", "BEARER ", "bEaReR "}) {
    EXPECT_TRUE(service_->authorized(std::string(scheme) + kTestToken)) << scheme;
  }
  for (const std::string& wrong : {std::string("Bearer  ") + kTestToken, std::string("Basic ") + kTestToken,
                                   std::string("Bearer"), std::string("Bearerx") + kTestToken}) {
    EXPECT_FALSE(service_->authorized(wrong)) << wrong;
  }
}

TEST(HttpQuery, ETagComparison) {
  EXPECT_TRUE(etag_matches("\"a\", \"b\"", "\"b\""));
  EXPECT_TRUE(etag_matches("W/\"b\"", "\"b\""));
  EXPECT_TRUE(etag_matches("*", "\"b\""));
  EXPECT_FALSE(etag_matches("\"a\"", "\"b\""));
}

TEST(BandFormats, NpyHeaderIsAlignedAndDescribesTheRows) {
  for (std::size_t rows : {0u, 1u, 12345u}) {
    const std::string h = npy_header(rows, BandEncoding::kFloat64);
    EXPECT_EQ(h.size() % 64, 0u);
    EXPECT_EQ(h.substr(0, 6), "\x93NUMPY");
    EXPECT_NE(h.find("'shape': (" + std::to_string(rows) + ",)"), std::string::npos);
    EXPECT_EQ(h.back(), '\n');
  }
  EXPECT_NE(npy_header(1, BandEncoding::kFloat32).find("<c8"), std::string::npos);
}

TEST_F(CoreTest, DirectoryLoadSkipsInvalidFilesWithTheReason) {
  auto load = load_model_directory(dir_.path(), MeshLimits{}, service_->cache(), 4);
  EXPECT_EQ(load.models.size(), 4u);
  ASSERT_EQ(load.skipped.size(), 2u);
  for (const auto& s : load.skipped) EXPECT_FALSE(s.reason.empty()) << s.path;
  MeshLimits tiny;
  tiny.max_triangles = 100;
  auto limited = load_model_directory(dir_.path(), tiny, service_->cache(), 4);
  EXPECT_EQ(limited.models.size(), 2u) << "knight (1000) and icosphere2 (320) exceed 100 triangles";
}

TEST_F(CoreTest, HealthReadinessAndMetrics) {
  EXPECT_EQ(get("/healthz").result(), http::status::ok);
  EXPECT_EQ(get("/readyz").result(), http::status::ok);
  const Response metrics = get("/metrics");
  EXPECT_EQ(metrics.result(), http::status::ok);
  EXPECT_NE(metrics[http::field::content_type].find("text/plain"), std::string::npos);
  for (const char* name : {"chihat_http_requests_total", "chihat_streams_open", "chihat_cache_memory_hits_total",
                           "chihat_cache_misses_total", "chihat_cache_memory_bytes", "chihat_compute_seconds_total",
                           "chihat_websocket_sent_bytes_total", "chihat_limit_max_band"}) {
    EXPECT_NE(metrics.body().find(std::string("# TYPE ") + name), std::string::npos) << name;
  }
  service_->begin_draining();
  EXPECT_EQ(get("/readyz").result(), http::status::service_unavailable);
  EXPECT_EQ(get("/healthz").result(), http::status::ok);
}

TEST_F(CoreTest, ModelListingAndInfoInJsonAndProtobuf) {
  const Response list = get("/v1/models");
  ASSERT_EQ(list.result(), http::status::ok);
  const json j = body_json(list);
  ASSERT_EQ(j["models"].size(), 4u);
  EXPECT_EQ(j["models"][0]["id"], "icosphere2");
  const Response info = get("/v1/models/knight-1k");
  ASSERT_EQ(info.result(), http::status::ok);
  EXPECT_EQ(body_json(info)["triangles"], 1000);
  EXPECT_EQ(body_json(info)["max_band"], 24);
  const Response proto = get("/v1/models/knight-1k", {{http::field::accept, "application/protobuf"}});
  ASSERT_EQ(proto.result(), http::status::ok);
  EXPECT_EQ(proto[http::field::content_type], "application/protobuf");
  v1::ModelInfo parsed;
  ASSERT_TRUE(parsed.ParseFromString(proto.body()));
  EXPECT_EQ(parsed.id(), "knight-1k");
  EXPECT_EQ(parsed.content_hash(), body_json(info)["content_hash"]);
  v1::ModelList all;
  ASSERT_TRUE(all.ParseFromString(get("/v1/models", {{http::field::accept, "application/x-protobuf"}}).body()));
  EXPECT_EQ(all.models_size(), 4);
}

TEST_F(CoreTest, RoutingErrorsAreJsonWithTheRightStatus) {
  expect_error(get("/nothing"), http::status::not_found, "not_found");
  expect_error(get("/v1/models/missing"), http::status::not_found, "not_found");
  expect_error(get("/v1/models/bad%20id"), http::status::bad_request, "invalid_argument");
  expect_error(get("/v1/models/" + std::string(65, 'a')), http::status::bad_request, "invalid_argument");
  expect_error(get("/v1/models/knight-1k/bands?from=3&to=1"), http::status::bad_request, "invalid_argument");
  expect_error(get("/v1/models/knight-1k/bands?to=25"), http::status::bad_request, "limit_exceeded");
  expect_error(get("/v1/models/knight-1k/bands?from=x"), http::status::bad_request, "invalid_argument");
  expect_error(get("/v1/models/knight-1k/bands?form=1"), http::status::bad_request, "invalid_argument");
  expect_error(get("/v1/models/knight-1k/bands?encoding=float16"), http::status::bad_request, "invalid_argument");
  expect_error(get("/v1/models/knight-1k/bands?selection=cone:1"), http::status::bad_request, "invalid_argument");
  expect_error(get("/v1/models/knight-1k/bands?selection=indices:999999"), http::status::bad_request,
               "invalid_argument");
  expect_error(get("/v1/models/knight-1k/bands?from=0&from=1"), http::status::bad_request, "bad_request");
  expect_error(get("/v1/models/knight-1k/bands", {{http::field::accept, "image/png"}}), http::status::not_acceptable,
               "not_acceptable");
  expect_error(get("/v1/models/knight-1k/bands?content_hash=0000"), http::status::conflict, "conflict");
  expect_error(get("/v1/models/knight-1k/coefficient"), http::status::bad_request, "invalid_argument");
  expect_error(get("/v1/models/knight-1k/coefficient?k=100,0,0"), http::status::bad_request, "limit_exceeded");
  expect_error(get("/v1/stream"), http::status::upgrade_required, "upgrade_required");
  ServerLimits few = test::test_limits();
  few.max_values_per_http_request = 50;
  auto small = test::make_service(dir_, test::test_options(few));
  expect_error(handle_request(*small, make_request(http::verb::get, "/v1/models/knight-1k/bands?from=0&to=4"),
                              {"127.0.0.1"}),
               http::status::bad_request, "limit_exceeded");
  Request post = make_request(http::verb::post, "/v1/models");
  const Response r = handle_request(*service_, post, {"127.0.0.1"});
  expect_error(r, http::status::method_not_allowed, "method_not_allowed");
  EXPECT_EQ(r[http::field::allow], "GET, HEAD");
}

TEST_F(CoreTest, JsonProtobufAndNpyCarryTheSameValues) {
  for (const char* encoding : {"float64", "float32", "quantized16"}) {
    SCOPED_TRACE(encoding);
    const std::string target = std::string("/v1/models/knight-1k/bands?from=0&to=4&encoding=") + encoding;
    const Response as_json = get(target);
    const Response as_proto = get(target, {{http::field::accept, "application/protobuf"}});
    const Response as_npy = get(target + "&format=npy");
    ASSERT_EQ(as_json.result(), http::status::ok);
    ASSERT_EQ(as_proto.result(), http::status::ok);
    ASSERT_EQ(as_npy.result(), http::status::ok);
    EXPECT_EQ(as_proto[http::field::content_type], "application/protobuf");
    EXPECT_EQ(as_npy[http::field::content_type], "application/x-npy");
    const BandEncoding enc = *parse_band_encoding(encoding);

    // Protobuf: decode every payload.
    std::vector<std::complex<double>> from_proto;
    std::vector<Wavenumber> ks;
    const auto bands = parse_band_list(as_proto.body());
    ASSERT_EQ(bands.size(), 5u);
    for (std::size_t i = 0; i < bands.size(); ++i) {
      EXPECT_EQ(bands[i].band(), i);
      EXPECT_EQ(bands[i].encoding(), wire::to_proto(enc));
      auto values = decode_band(bands[i].payload(), enc, static_cast<int>(bands[i].band()));
      ASSERT_TRUE(values.ok()) << values.error().message;
      from_proto.insert(from_proto.end(), values->begin(), values->end());
      const auto band_ks = band_wavenumbers(static_cast<int>(i));
      ks.insert(ks.end(), band_ks.begin(), band_ks.end());
    }
    // JSON: k and values written out.
    const json j = body_json(as_json);
    std::size_t n = 0;
    for (const auto& band : j["bands"]) {
      for (const auto& v : band["values"]) {
        ASSERT_LT(n, ks.size());
        EXPECT_EQ(v["k"][0].get<int>(), ks[n][0]);
        EXPECT_EQ(v["k"][1].get<int>(), ks[n][1]);
        EXPECT_EQ(v["k"][2].get<int>(), ks[n][2]);
        EXPECT_EQ(v["re"].get<double>(), from_proto[n].real());
        EXPECT_EQ(v["im"].get<double>(), from_proto[n].imag());
        ++n;
      }
    }
    EXPECT_EQ(n, from_proto.size());
    // npy: header, then rows of (band i4, k 3×i4, c complex).
    const std::string& npy = as_npy.body();
    const std::size_t header = 10 + static_cast<unsigned char>(npy[8]) + 256u * static_cast<unsigned char>(npy[9]);
    const std::size_t value_bytes = enc == BandEncoding::kFloat32 ? 8 : 16;
    const std::size_t row = 16 + value_bytes;
    ASSERT_EQ(npy.size(), header + row * from_proto.size());
    for (std::size_t i = 0; i < from_proto.size(); ++i) {
      const char* p = npy.data() + header + i * row;
      std::int32_t k[3];
      std::memcpy(k, p + 4, 12);
      EXPECT_EQ(k[0], ks[i][0]);
      EXPECT_EQ(k[2], ks[i][2]);
      double re, im;
      if (value_bytes == 8) {
        float f[2];
        std::memcpy(f, p + 16, 8);
        re = f[0];
        im = f[1];
      } else {
        std::memcpy(&re, p + 16, 8);
        std::memcpy(&im, p + 24, 8);
      }
      EXPECT_EQ(re, from_proto[i].real());
      EXPECT_EQ(im, from_proto[i].imag());
    }
  }
}

TEST_F(CoreTest, BandsEqualTheLibraryAndTheCoefficientEndpointAgrees) {
  const SolidMesh knight = test::load_reference("knight-1k.ply");
  const ModelFrame frame = *ModelFrame::around(knight.report.bbox);
  const double scale = knight.report.volume / std::pow(frame.period(), 3);
  const Response r = get("/v1/models/knight-1k/bands?from=0&to=3&encoding=float64",
                         {{http::field::accept, "application/protobuf"}});
  const auto bands = parse_band_list(r.body());
  ASSERT_EQ(bands.size(), 4u);
  for (int b = 0; b <= 3; ++b) {
    // Whole-model bands come from the vectorised surface engine: the fan's values to rounding.
    const auto expected = test::library_band(knight.mesh, frame, b);
    auto got = decode_band(bands[static_cast<std::size_t>(b)].payload(), BandEncoding::kFloat64, b);
    ASSERT_TRUE(got.ok());
    ASSERT_EQ(got->size(), expected.size());
    for (std::size_t i = 0; i < expected.size(); ++i) {
      EXPECT_LE(std::abs((*got)[i] - expected[i]), 1e-13 * scale) << "band " << b << " #" << i;
    }
  }
  // k = (1, -2, 0) is in band 2 (cached now) and (-1, 2, 0) is its conjugate (computed anew).
  const auto ks = band_wavenumbers(2);
  const auto expected = test::library_band(knight.mesh, frame, 2);
  const auto at = std::find(ks.begin(), ks.end(), Wavenumber{1, -2, 0}) - ks.begin();
  const json cached = body_json(get("/v1/models/knight-1k/coefficient?k=1,-2,0"));
  EXPECT_EQ(cached["band"], 2);
  const auto band2 = decode_band(bands[2].payload(), BandEncoding::kFloat64, 2);
  ASSERT_TRUE(band2.ok());
  const std::complex<double> served = (*band2)[static_cast<std::size_t>(at)];
  EXPECT_EQ(cached["re"].get<double>(), served.real()) << "read from the cached band";
  EXPECT_EQ(cached["im"].get<double>(), served.imag());
  const json conjugate = body_json(get("/v1/models/knight-1k/coefficient?k=-1,2,0"));
  EXPECT_EQ(conjugate["re"].get<double>(), served.real());
  EXPECT_EQ(conjugate["im"].get<double>(), -served.imag());
  EXPECT_LE(std::abs(served - expected[static_cast<std::size_t>(at)]), 1e-13 * scale);
  const json uncached = body_json(get("/v1/models/knight-1k/coefficient?k=0,0,7"));
  const auto band7 = test::library_band(knight.mesh, frame, 7);
  const auto ks7 = band_wavenumbers(7);
  const auto at7 = std::find(ks7.begin(), ks7.end(), Wavenumber{0, 0, 7}) - ks7.begin();
  EXPECT_EQ(uncached["re"].get<double>(), band7[static_cast<std::size_t>(at7)].real()) << "computed by the fan";
  EXPECT_EQ(uncached["im"].get<double>(), band7[static_cast<std::size_t>(at7)].imag());
}

TEST_F(CoreTest, SelectionsAreKeyedByTheirResolvedTriangles) {
  const SolidMesh cube = test::load_reference("unit-cube.off");
  const ModelFrame frame = *ModelFrame::around(cube.report.bbox);
  // The bottom face (z = 0): its two triangles' centroids lie in the box.
  const std::string box = "/v1/models/unit-cube/bands?from=0&to=2&encoding=float64&format=protobuf&selection=box%3A-1,-1,-0.1,2,2,0.1";
  const auto bands = parse_band_list(get(box).body());
  ASSERT_EQ(bands.size(), 3u);
  EXPECT_FALSE(bands[0].selection_hash().empty());
  auto picked = select_triangles(cube.mesh, Selection::box({-1, -1, -0.1}, {2, 2, 0.1}));
  ASSERT_TRUE(picked.ok());
  ASSERT_EQ(picked->size(), 2u);
  EXPECT_EQ(bands[0].selection_hash(), selection_hash(Selection::indices(*picked)));
  for (int b = 0; b <= 2; ++b) {
    const auto expected = test::library_band(cube.mesh, frame, b, *picked);
    auto got = decode_band(bands[static_cast<std::size_t>(b)].payload(), BandEncoding::kFloat64, b);
    ASSERT_TRUE(got.ok());
    // The selection closed by cone triangles through the frame engine: the fan to rounding.
    const double l = frame.period();
    for (std::size_t i = 0; i < expected.size(); ++i) EXPECT_LE(std::abs((*got)[i] - expected[i]), 1e-13 / (l * l * l));
  }
  // The same triangles by index: same hash.
  const std::string by_index = "/v1/models/unit-cube/bands?from=0&to=0&format=protobuf&selection=indices:" +
                               std::to_string((*picked)[0]) + "," + std::to_string((*picked)[1]);
  EXPECT_EQ(parse_band_list(get(by_index).body())[0].selection_hash(), bands[0].selection_hash());
  // A box around everything is the whole model.
  const auto whole = parse_band_list(get("/v1/models/unit-cube/bands?format=protobuf&selection=box:-5,-5,-5,5,5,5").body());
  EXPECT_TRUE(whole[0].selection_hash().empty());
}

TEST_F(CoreTest, ALooserToleranceIsItsOwnResourceWithinItsBound) {
  const SolidMesh knight = test::load_reference("knight-1k.ply");
  const ModelFrame frame = *ModelFrame::around(knight.report.bbox);
  const double scale = knight.report.volume / std::pow(frame.period(), 3);
  const std::string target = "/v1/models/knight-1k/bands?from=0&to=12&encoding=float64&format=protobuf";
  const Response plain = get(target);
  const Response loose = get(target + "&tolerance=1e-8");
  ASSERT_EQ(loose.result(), http::status::ok) << loose.body();
  EXPECT_NE(loose[http::field::etag], plain[http::field::etag]) << "cached and revalidated per tolerance";
  EXPECT_EQ(get(target + "&tolerance=1e-12")[http::field::etag], plain[http::field::etag]) << "the server's own";
  EXPECT_EQ(get(target + "&tolerance=0")[http::field::etag], plain[http::field::etag]);
  const auto bands = parse_band_list(loose.body());
  ASSERT_EQ(bands.size(), 13u);
  for (int b = 0; b <= 12; b += 4) {
    const auto expected = test::library_band(knight.mesh, frame, b);
    auto got = decode_band(bands[static_cast<std::size_t>(b)].payload(), BandEncoding::kFloat64, b);
    ASSERT_TRUE(got.ok());
    for (std::size_t i = 0; i < expected.size(); ++i) EXPECT_LE(std::abs((*got)[i] - expected[i]), 1e-8 * scale);
  }
  expect_error(get(target + "&tolerance=1e-13"), http::status::bad_request, "invalid_argument");
  expect_error(get(target + "&tolerance=1e-3"), http::status::bad_request, "invalid_argument");
  expect_error(get(target + "&tolerance=abc"), http::status::bad_request, "invalid_argument");
  expect_error(get(target + "&tolerance=nan"), http::status::bad_request, "invalid_argument");
}

TEST_F(CoreTest, StrongETagRevalidatesWith304) {
  const std::string target = "/v1/models/tetrahedron/bands?from=0&to=2";
  const Response first = get(target);
  ASSERT_EQ(first.result(), http::status::ok);
  const std::string etag(first[http::field::etag]);
  ASSERT_FALSE(etag.empty());
  EXPECT_EQ(etag.front(), '"') << "strong, not W/";
  EXPECT_EQ(first[http::field::cache_control], "public, no-cache");
  const Response again = get(target, {{http::field::if_none_match, etag}});
  EXPECT_EQ(again.result(), http::status::not_modified);
  EXPECT_TRUE(again.body().empty());
  EXPECT_EQ(again[http::field::etag], etag);
  EXPECT_EQ(get(target + "&encoding=float64", {{http::field::if_none_match, etag}}).result(), http::status::ok);
  EXPECT_NE(get(target, {{http::field::accept, "application/protobuf"}})[http::field::etag], etag);
  // Pinned to the content hash: immutable.
  const std::string hash = body_json(get("/v1/models/tetrahedron"))["content_hash"];
  const Response pinned = get(target + "&content_hash=" + hash);
  EXPECT_EQ(pinned[http::field::cache_control], "public, max-age=31536000, immutable");
}

TEST_F(CoreTest, CorsHeadersForAllowedOriginsOnly) {
  const Response allowed = get("/v1/models", {{http::field::origin, "https://viewer.example"}});
  EXPECT_EQ(allowed[http::field::access_control_allow_origin], "https://viewer.example");
  const Response other = get("/v1/models", {{http::field::origin, "https://evil.example"}});
  EXPECT_EQ(other.count(http::field::access_control_allow_origin), 0u);
  Request preflight = make_request(http::verb::options, "/v1/models/x");
  preflight.set(http::field::origin, "https://viewer.example");
  const Response p = handle_request(*service_, preflight, {"127.0.0.1"});
  EXPECT_EQ(p.result(), http::status::no_content);
  EXPECT_NE(p[http::field::access_control_allow_methods].find("PUT"), std::string::npos);
  EXPECT_NE(p[http::field::access_control_allow_headers].find("Authorization"), std::string::npos);
}

TEST_F(CoreTest, UploadEditAndDeleteNeedTheToken) {
  const std::string cube = read_file(test::data_dir() / "reference" / "unit-cube.off");
  expect_error(write(http::verb::put, "/v1/models/box", cube, nullptr), http::status::unauthorized, "unauthorized");
  expect_error(write(http::verb::put, "/v1/models/box", cube, "wrong"), http::status::unauthorized, "unauthorized");
  expect_error(write(http::verb::delete_, "/v1/models/knight-1k", "", nullptr), http::status::unauthorized,
               "unauthorized");
  const Response created = write(http::verb::put, "/v1/models/box?name=My%20box", cube);
  ASSERT_EQ(created.result(), http::status::created) << created.body();
  EXPECT_EQ(created[http::field::location], "/v1/models/box");
  EXPECT_EQ(body_json(created)["name"], "My box");
  EXPECT_EQ(write(http::verb::put, "/v1/models/box", cube).result(), http::status::ok) << "replaced";
  // Bands 0..2 computed, then an edit moves a corner out: the bands are updated incrementally
  // and equal a recomputation.
  ASSERT_EQ(get("/v1/models/box/bands?from=0&to=2").result(), http::status::ok);
  EXPECT_EQ(body_json(get("/v1/models/box"))["bands_available"], 3);
  const SolidMesh original = test::load_reference("unit-cube.off");
  std::uint32_t corner = 0;
  for (std::uint32_t v = 0; v < original.mesh.vertices.size(); ++v) {
    const Vec3 p = original.mesh.vertices[v];
    if (p.x == 1 && p.y == 1 && p.z == 1) corner = v;
  }
  const std::string edit = "{\"moved_vertices\": [{\"vertex\": " + std::to_string(corner) + ", \"position\": [1.1, 1.1, 1.1]}]}";
  expect_error(write(http::verb::patch, "/v1/models/box", edit, nullptr), http::status::unauthorized, "unauthorized");
  const Response edited = write(http::verb::patch, "/v1/models/box", edit);
  ASSERT_EQ(edited.result(), http::status::ok) << edited.body();
  EXPECT_EQ(body_json(edited)["bands_available"], 3) << "updated bands are stored under the new content";
  EXPECT_GT(body_json(edited)["volume"].get<double>(), 1.0);
  MeshEdit mesh_edit;
  mesh_edit.moved_vertices.push_back({corner, {1.1, 1.1, 1.1}});
  auto moved = apply_edit(original.mesh, mesh_edit);
  ASSERT_TRUE(moved.ok());
  const ModelFrame frame = *ModelFrame::around(original.report.bbox);
  const auto bands = parse_band_list(get("/v1/models/box/bands?from=0&to=3&encoding=float64&format=protobuf").body());
  ASSERT_EQ(bands.size(), 4u);
  for (int b = 0; b <= 3; ++b) {
    const auto expected = test::library_band(*moved, frame, b);
    auto got = decode_band(bands[static_cast<std::size_t>(b)].payload(), BandEncoding::kFloat64, b);
    ASSERT_TRUE(got.ok());
    for (std::size_t i = 0; i < expected.size(); ++i) EXPECT_LE(std::abs((*got)[i] - expected[i]), 1e-13 * 0.512);
  }
  expect_error(write(http::verb::patch, "/v1/models/box", "{\"moved_vertices\": 3}"), http::status::bad_request,
               "invalid_argument");
  expect_error(write(http::verb::patch, "/v1/models/box", "{\"typo\": []}"), http::status::bad_request,
               "invalid_argument");
  expect_error(write(http::verb::patch, "/v1/models/box", "not json"), http::status::bad_request, "parse_error");
  expect_error(write(http::verb::patch, "/v1/models/box", "{\"removed_triangles\": [0]}"),
               http::status::unprocessable_entity, "invalid_mesh");
  const std::string far = "{\"moved_vertices\": [{\"vertex\": " + std::to_string(corner) + ", \"position\": [9, 9, 9]}]}";
  expect_error(write(http::verb::patch, "/v1/models/box", far), http::status::unprocessable_entity, "invalid_mesh");
  EXPECT_EQ(write(http::verb::delete_, "/v1/models/box", "").result(), http::status::no_content);
  expect_error(get("/v1/models/box"), http::status::not_found, "not_found");
  expect_error(write(http::verb::delete_, "/v1/models/box", ""), http::status::not_found, "not_found");
}

TEST_F(CoreTest, UploadsAreValidated) {
  expect_error(write(http::verb::put, "/v1/models/x", ""), http::status::bad_request, "parse_error");
  expect_error(write(http::verb::put, "/v1/models/x", "OFF\n1000 1 0\n0 0 0\n"), http::status::bad_request,
               "parse_error");
  const std::string open_box = "OFF\n4 2 0\n0 0 0\n1 0 0\n0 1 0\n0 0 1\n3 0 2 1\n3 0 1 3\n";
  expect_error(write(http::verb::put, "/v1/models/x", open_box), http::status::unprocessable_entity, "invalid_mesh");
  expect_error(write(http::verb::put, "/v1/models/x?mesh_format=gltf", open_box), http::status::bad_request,
               "invalid_argument");
  expect_error(write(http::verb::put, "/v1/models/bad.id", open_box), http::status::bad_request, "invalid_argument");
  // Over the triangle limit.
  ServerLimits small = test::test_limits();
  small.max_triangles_per_model = 100;
  auto limited = test::make_service(dir_, test::test_options(small));
  Request put = make_request(http::verb::put, "/v1/models/k", read_file(test::data_dir() / "reference" / "knight-1k.ply"));
  put.set(http::field::authorization, std::string("Bearer ") + kTestToken);
  expect_error(handle_request(*limited, put, {"127.0.0.1"}), http::status::payload_too_large, "limit_exceeded");
  // Writing disabled without a token.
  ServiceOptions no_token = test::test_options();
  no_token.write_tokens.clear();
  auto read_only = test::make_service(dir_, std::move(no_token));
  expect_error(handle_request(*read_only, put, {"127.0.0.1"}), http::status::forbidden, "forbidden");
}

// The store lane's pass answers exactly what the computation thread would — same status, headers
// and bytes — or nothing when it would have to compute.
TEST_F(CoreTest, StoreLaneAnswersAsTheComputationThreadOrNotAtAll) {
  auto store = [&](http::verb method, const std::string& target) {
    return answer_from_store(*service_, make_request(method, target), {"127.0.0.1"});
  };
  const std::string bands = "/v1/models/knight-1k/bands?from=0&to=3&encoding=float64";
  EXPECT_FALSE(store(http::verb::get, bands)) << "nothing stored yet";
  EXPECT_FALSE(store(http::verb::get, "/v1/models/knight-1k/coefficient?k=1,2,0"));
  EXPECT_FALSE(store(http::verb::get, "/v1/models/knight-1k/filtered?cutoff=2")) << "a reconstruction computes";
  EXPECT_FALSE(store(http::verb::put, "/v1/models/knight-1k")) << "writes always compute";
  const Response computed = get(bands);
  ASSERT_EQ(computed.result(), http::status::ok);
  for (const std::string& target :
       {bands, bands + "&format=protobuf", std::string("/v1/models/knight-1k/coefficient?k=1,2,0"),
        std::string("/v1/models/knight-1k/bands?from=2&to=1"), std::string("/v1/models/nosuch/bands?from=0"),
        std::string("/v1/models/knight-1k/bands?from=0&colour=red")}) {
    SCOPED_TRACE(target);
    for (http::verb method : {http::verb::get, http::verb::head}) {
      const auto stored = store(method, target);
      ASSERT_TRUE(stored.has_value());
      const Response direct = handle_request(*service_, make_request(method, target), {"127.0.0.1"});
      EXPECT_EQ(stored->result(), direct.result());
      EXPECT_EQ(stored->body(), direct.body());
      EXPECT_EQ((*stored)[http::field::etag], direct[http::field::etag]);
      EXPECT_EQ((*stored)[http::field::content_length], direct[http::field::content_length]);
    }
  }
  EXPECT_FALSE(store(http::verb::get, "/v1/models/knight-1k/bands?from=0&to=4")) << "band 4 is not stored";
  EXPECT_GE(service_->metrics().http_store_answers.load(), 12u);
}

// Issue 21: repeated PATCHes grew a model past every upload limit. The result of an edit is held
// to the upload limits: triangles, the vertex bound (3 per allowed triangle) and bytes.
TEST_F(CoreTest, EditResultsAreHeldToTheUploadLimits) {
  ServerLimits limits = test::test_limits();
  limits.max_triangles_per_model = 20;  // vertex bound 60
  auto service = test::make_service(dir_, test::test_options(limits));
  auto patch = [&](Service& s, const std::string& body) {
    Request r = make_request(http::verb::patch, "/v1/models/unit-cube", body);
    r.set(http::field::authorization, std::string("Bearer ") + kTestToken);
    return handle_request(s, r, {"127.0.0.1"});
  };
  std::string twenty = "{\"added_vertices\": [";
  for (int i = 0; i < 20; ++i) twenty += std::string(i ? "," : "") + "[0.5, 0.5, 0.5]";
  twenty += "]}";
  ASSERT_EQ(patch(*service, twenty).result(), http::status::ok) << "28 vertices";
  ASSERT_EQ(patch(*service, twenty).result(), http::status::ok) << "48 vertices";
  const Response over = patch(*service, twenty);
  expect_error(over, http::status::payload_too_large, "limit_exceeded");
  EXPECT_EQ(body_json(over)["message"], "the edit leaves 68 vertices, at most 60 allowed");
  EXPECT_EQ(body_json(handle_request(*service, make_request(http::verb::get, "/v1/models/unit-cube"), {"127.0.0.1"}))["vertices"],
            48);
  // Bytes: the cube is 8 vertices and 12 triangles, 252 bytes as binary PLY.
  ServerLimits tight = test::test_limits();
  tight.max_upload_bytes = 300;
  auto small = test::make_service(dir_, test::test_options(tight));
  const Response too_big = patch(*small, "{\"added_vertices\": [[0.5, 0.5, 0.5], [0.5, 0.5, 0.5], [0.5, 0.5, 0.5], "
                                          "[0.5, 0.5, 0.5], [0.5, 0.5, 0.5]]}");
  expect_error(too_big, http::status::payload_too_large, "limit_exceeded");
  EXPECT_EQ(body_json(too_big)["message"],
            "the edit leaves a mesh of 312 bytes as binary PLY, above the upload limit of 300");
}

// Issue 21: a deleted or replaced model's prepared engines stayed in the band planner. They are
// released once no model of the catalog has that mesh any more (an id sharing it keeps them).
TEST_F(CoreTest, DeletedAndReplacedModelsReleaseTheirEngines) {
  auto box_ply = [](Vec3 hi) {
    auto bytes = encode_mesh(chihat::test::make_box({0, 0, 0}, hi), MeshFormat::kPly);
    EXPECT_TRUE(bytes);
    return bytes ? *bytes : std::string();
  };
  auto stats = [&] { return service_->cache().planner().stats(); };
  auto compute = [&](const char* id) {
    EXPECT_EQ(get(std::string("/v1/models/") + id + "/bands?from=0&to=3").result(), http::status::ok);
  };
  const std::size_t base = stats().prepared_models;
  ASSERT_EQ(write(http::verb::put, "/v1/models/box", box_ply({1, 2, 3})).result(), http::status::created);
  ASSERT_EQ(write(http::verb::put, "/v1/models/same-box", box_ply({1, 2, 3})).result(), http::status::created);
  compute("box");
  EXPECT_EQ(stats().prepared_models, base + 1) << "one mesh, one prepared model";
  ASSERT_EQ(write(http::verb::delete_, "/v1/models/same-box", "").result(), http::status::no_content);
  EXPECT_EQ(stats().forgotten_models, 0u) << "box still has that mesh";
  EXPECT_EQ(stats().prepared_models, base + 1);
  // Replaced by another mesh (PUT over the id): the old mesh's engine goes.
  ASSERT_EQ(write(http::verb::put, "/v1/models/box", box_ply({2, 2, 3})).result(), http::status::ok);
  EXPECT_EQ(stats().forgotten_models, 1u);
  EXPECT_EQ(stats().prepared_models, base);
  compute("box");
  // Replaced by an edit: the same.
  ASSERT_EQ(write(http::verb::patch, "/v1/models/box", R"({"added_vertices": [[0.5, 0.5, 0.5]]})").result(),
            http::status::ok);
  EXPECT_EQ(stats().forgotten_models, 2u);
  compute("box");
  ASSERT_EQ(write(http::verb::delete_, "/v1/models/box", "").result(), http::status::no_content);
  EXPECT_EQ(stats().forgotten_models, 3u);
  EXPECT_EQ(stats().prepared_models, base);
  const std::string metrics = service_->metrics_text();
  EXPECT_NE(metrics.find("chihat_planner_prepared_models " + std::to_string(base)), std::string::npos);
  EXPECT_NE(metrics.find("chihat_planner_forgotten_models_total 3"), std::string::npos);
}

// Closed and oriented is not enough (issue 21, item 4): an upload listing the cube twice, and an
// edit folding it through itself, are refused 422 with the reason; allow_overlaps=true accepts
// the upload with the reason among its warnings.
TEST_F(CoreTest, NonSolidUploadsAndEditsAreRefusedUnlessAllowed) {
  const std::string cube = read_file(test::data_dir() / "reference" / "unit-cube.off");
  std::string twice = "OFF\n16 24 0\n";
  std::istringstream lines(cube);
  std::vector<std::string> rows;
  for (std::string line; std::getline(lines, line);) rows.push_back(line);
  for (int copy = 0; copy < 2; ++copy) {
    for (std::size_t i = 2; i < 10; ++i) twice += rows[i] + "\n";
  }
  for (int copy = 0; copy < 2; ++copy) {
    for (std::size_t i = 10; i < 22; ++i) {
      std::istringstream face(rows[i]);
      int n = 0, a = 0, b = 0, c = 0;
      face >> n >> a >> b >> c;
      twice += "3 " + std::to_string(a + 8 * copy) + " " + std::to_string(b + 8 * copy) + " " +
               std::to_string(c + 8 * copy) + "\n";
    }
  }
  const Response refused = write(http::verb::put, "/v1/models/twice", twice);
  expect_error(refused, http::status::unprocessable_entity, "invalid_mesh");
  EXPECT_NE(body_json(refused)["message"].get<std::string>().find("twice: not a solid: shell"), std::string::npos)
      << refused.body();
  const Response allowed = write(http::verb::put, "/v1/models/twice?allow_overlaps=true", twice);
  ASSERT_EQ(allowed.result(), http::status::created) << allowed.body();
  const json warnings = body_json(allowed)["warnings"];
  ASSERT_EQ(warnings.size(), 1u) << allowed.body();
  EXPECT_NE(warnings[0].get<std::string>().find("accepted: allow_overlaps=true"), std::string::npos);
  expect_error(write(http::verb::put, "/v1/models/twice?allow_overlaps=yes", twice), http::status::bad_request,
               "invalid_argument");
  // PATCH: the corner (1, 1, 1) pushed through the bottom face.
  ASSERT_EQ(write(http::verb::put, "/v1/models/box", cube).result(), http::status::created);
  const std::string fold = "{\"moved_vertices\": [{\"vertex\": 6, \"position\": [0.6, 0.7, -0.8]}]}";
  const Response folded = write(http::verb::patch, "/v1/models/box", fold);
  expect_error(folded, http::status::unprocessable_entity, "invalid_mesh");
  EXPECT_NE(body_json(folded)["message"].get<std::string>().find("cross: the surface passes through itself"),
            std::string::npos)
      << folded.body();
}

TEST_F(CoreTest, AdmissionRefusesBeforeTheBody) {
  ServerLimits limits = test::test_limits();
  limits.requests_per_second = 1;
  limits.request_burst = 2;
  limits.max_upload_bytes = 1000;
  auto service = test::make_service(dir_, test::test_options(limits));
  Request get_models = make_request(http::verb::get, "/v1/models");
  EXPECT_FALSE(check_admission(*service, get_models, {"10.0.0.1"}).has_value());
  EXPECT_FALSE(check_admission(*service, get_models, {"10.0.0.1"}).has_value());
  auto limited = check_admission(*service, get_models, {"10.0.0.1"});
  ASSERT_TRUE(limited.has_value());
  expect_error(*limited, http::status::too_many_requests, "rate_limited");
  EXPECT_EQ((*limited)[http::field::retry_after], "1");
  Request big = make_request(http::verb::put, "/v1/models/x");
  big.set(http::field::content_length, "5000");
  big.set(http::field::authorization, std::string("Bearer ") + kTestToken);
  auto too_big = check_admission(*service, big, {"10.0.0.2"});
  ASSERT_TRUE(too_big.has_value());
  expect_error(*too_big, http::status::payload_too_large, "payload_too_large");
  Request anonymous = make_request(http::verb::put, "/v1/models/x");
  auto unauthorized = check_admission(*service, anonymous, {"10.0.0.3"});
  ASSERT_TRUE(unauthorized.has_value());
  EXPECT_EQ(unauthorized->result(), http::status::unauthorized);
  EXPECT_EQ(body_limit(*service, anonymous), 1000u);
  EXPECT_TRUE(needs_computation_thread(make_request(http::verb::get, "/v1/models/a/bands?from=1")));
  EXPECT_FALSE(needs_computation_thread(get_models));
}

TEST_F(CoreTest, UpgradeChecks) {
  Request up = make_request(http::verb::get, "/v1/stream");
  up.set(http::field::upgrade, "websocket");
  up.set(http::field::sec_websocket_protocol, "other, chihat.v1");
  EXPECT_FALSE(check_upgrade(*service_, up).has_value());
  up.set(http::field::sec_websocket_protocol, "chihat.v2");
  EXPECT_EQ(check_upgrade(*service_, up)->result(), http::status::bad_request);
  up.set(http::field::sec_websocket_protocol, "chihat.v1");
  up.set(http::field::origin, "https://evil.example");
  EXPECT_EQ(check_upgrade(*service_, up)->result(), http::status::forbidden);
  up.set(http::field::origin, "https://viewer.example");
  EXPECT_FALSE(check_upgrade(*service_, up).has_value());
  up.target("/elsewhere");
  EXPECT_EQ(check_upgrade(*service_, up)->result(), http::status::not_found);
}

TEST_F(CoreTest, FilteredModelIsTheReconstructionAtTheCutoff) {
  const Response r = get("/v1/models/icosphere2/filtered?cutoff=8&format=ply");
  ASSERT_EQ(r.result(), http::status::ok) << r.body();
  EXPECT_EQ(r[http::field::content_type], "application/octet-stream");
  auto mesh = parse_mesh(r.body(), MeshFormat::kPly, "filtered");
  ASSERT_TRUE(mesh.ok()) << mesh.error().message;
  auto solid = make_solid(*mesh, "filtered");
  ASSERT_TRUE(solid.ok()) << solid.error().message;  // closed, outward
  // A band-8 sphere keeps its volume to a few percent (icosphere2 volume ~4.1).
  const SolidMesh original = test::load_reference("icosphere2.off");
  EXPECT_NEAR(solid->report.volume, original.report.volume, 0.05 * original.report.volume);
  // Same bytes as the library's own reconstruction of the same bands.
  ModelPtr model = service_->catalog().find("icosphere2");
  ASSERT_TRUE(model);
  ModelBands bands{model->source.frame, {}};
  const ExactFrameEngine engine(*model->mesh, model->source.frame, 8);
  for (int b = 0; b <= 8; ++b) bands.bands.push_back(engine.coefficients(band_wavenumbers(b)));
  ReconstructOptions options;
  options.band = 8;
  auto lod = reconstruct(bands, options);
  ASSERT_TRUE(lod.ok());
  EXPECT_EQ(*encode_mesh(lod->mesh, MeshFormat::kPly), r.body());
  // ETag round trip, OBJ, and the errors.
  const Response again = get("/v1/models/icosphere2/filtered?cutoff=8&format=ply",
                             {{http::field::if_none_match, std::string(r[http::field::etag])}});
  EXPECT_EQ(again.result(), http::status::not_modified);
  const Response obj = get("/v1/models/icosphere2/filtered?cutoff=4&format=obj&window=gaussian");
  ASSERT_EQ(obj.result(), http::status::ok);
  EXPECT_EQ(obj[http::field::content_type], "model/obj");
  EXPECT_TRUE(parse_mesh(obj.body(), MeshFormat::kObj, "obj").ok());
  expect_error(get("/v1/models/icosphere2/filtered"), http::status::bad_request, "invalid_argument");
  expect_error(get("/v1/models/icosphere2/filtered?cutoff=9999"), http::status::bad_request, "limit_exceeded");
  expect_error(get("/v1/models/icosphere2/filtered?cutoff=4&format=stl"), http::status::bad_request, "invalid_argument");
  expect_error(get("/v1/models/icosphere2/filtered?cutoff=4&window=boxcar"), http::status::bad_request, "invalid_argument");
  expect_error(get("/v1/models/nosuch/filtered?cutoff=4"), http::status::not_found, "not_found");
  // A looser fill tolerance is its own resource (its own ETag); the server's own is the plain one.
  const Response loose = get("/v1/models/icosphere2/filtered?cutoff=8&format=ply&tolerance=1e-8");
  ASSERT_EQ(loose.result(), http::status::ok) << loose.body();
  EXPECT_NE(loose[http::field::etag], r[http::field::etag]);
  EXPECT_TRUE(make_solid(*parse_mesh(loose.body(), MeshFormat::kPly, "loose"), "loose").ok());
  EXPECT_EQ(get("/v1/models/icosphere2/filtered?cutoff=8&format=ply&tolerance=0")[http::field::etag],
            r[http::field::etag]);
  expect_error(get("/v1/models/icosphere2/filtered?cutoff=8&tolerance=1e-3"), http::status::bad_request,
               "invalid_argument");
  expect_error(get("/v1/models/icosphere2/filtered?cutoff=8&tolerance=x"), http::status::bad_request,
               "invalid_argument");
}

TEST_F(CoreTest, TransferAddsTheSourceBandsToTheTarget) {
  auto post = [&](const std::string& body) {
    Request r = make_request(http::verb::post, "/v1/transfer", body);
    return handle_request(*service_, r, {"127.0.0.1"});
  };
  const Response zero = post(R"({"source": "unit-cube", "target": "icosphere2", "from_band": 2, "to_band": 6, "gain": 0})");
  ASSERT_EQ(zero.result(), http::status::ok) << zero.body();
  const Response own = get("/v1/models/icosphere2/filtered?cutoff=6");
  ASSERT_EQ(own.result(), http::status::ok);
  EXPECT_EQ(zero.body(), own.body()) << "gain 0 is the target's own reconstruction";
  const Response some = post(R"({"source": "unit-cube", "target": "icosphere2", "from_band": 2, "to_band": 6, "gain": 1, "format": "obj"})");
  ASSERT_EQ(some.result(), http::status::ok) << some.body();
  EXPECT_NE(some.body(), own.body());
  EXPECT_TRUE(parse_mesh(some.body(), MeshFormat::kObj, "transfer").ok());
  const Response loose = post(R"({"source": "unit-cube", "target": "icosphere2", "from_band": 2, "to_band": 6, "gain": 1, "tolerance": 1e-8})");
  ASSERT_EQ(loose.result(), http::status::ok) << loose.body();
  expect_error(post(R"({"source": "unit-cube", "target": "icosphere2", "from_band": 2, "tolerance": 1e-2})"),
               http::status::bad_request, "invalid_argument");
  expect_error(post(R"({"source": "unit-cube", "target": "icosphere2", "from_band": 2, "tolerance": "tight"})"),
               http::status::bad_request, "invalid_argument");
  expect_error(post("not json"), http::status::bad_request, "invalid_argument");
  expect_error(post(R"({"source": "unit-cube", "target": "icosphere2", "from_band": 2, "colour": 1})"),
               http::status::bad_request, "invalid_argument");
  expect_error(post(R"({"source": "unit-cube", "target": "icosphere2", "from_band": 5, "to_band": 2})"),
               http::status::bad_request, "invalid_argument");
  expect_error(post(R"({"source": "nosuch", "target": "icosphere2", "from_band": 1})"), http::status::not_found,
               "not_found");
  Request get_transfer = make_request(http::verb::get, "/v1/transfer");
  EXPECT_EQ(handle_request(*service_, get_transfer, {"127.0.0.1"}).result(), http::status::method_not_allowed);
}

}  // namespace
}  // namespace chihat::server

namespace chihat::server {
namespace {

// The one worker of a ComputePool(1), held by a job until release(), and the order in which the
// jobs queued behind it ran (recorder(name) makes a job that records its name).
class HeldWorker {
 public:
  explicit HeldWorker(ComputePool& pool) : gate_(release_.get_future().share()) {
    EXPECT_TRUE(pool.submit([this] {
      started_.set_value();
      gate_.wait();
    }));
    started_.get_future().wait();  // the worker is busy: everything submitted now queues
  }
  ~HeldWorker() { release(); }
  void release() {
    if (!released_) release_.set_value();
    released_ = true;
  }
  std::function<void()> recorder(std::string name) {
    return [this, name] {
      std::lock_guard lock(mutex_);
      order_.push_back(name);
    };
  }
  std::vector<std::string> order() {
    std::lock_guard lock(mutex_);
    return order_;
  }

 private:
  std::promise<void> release_;
  std::shared_future<void> gate_;
  std::promise<void> started_;
  bool released_ = false;
  std::mutex mutex_;
  std::vector<std::string> order_;
};

// Background jobs run only when no client job waits, one at a time.
TEST(ComputePool, ClientJobsGoBeforeBackgroundJobs) {
  ComputePool pool(1);
  HeldWorker held(pool);
  ASSERT_TRUE(pool.submit_background(held.recorder("background 1")));
  ASSERT_TRUE(pool.submit_background(held.recorder("background 2")));
  ASSERT_TRUE(pool.submit(held.recorder("client")));
  EXPECT_EQ(pool.queued(), 1u);
  EXPECT_EQ(pool.background_queued(), 2u);
  std::promise<void> done;
  ASSERT_TRUE(pool.submit_background([&] { done.set_value(); }));
  held.release();
  ASSERT_EQ(done.get_future().wait_for(std::chrono::seconds(20)), std::future_status::ready);
  EXPECT_EQ(held.order(), (std::vector<std::string>{"client", "background 1", "background 2"}));
}

// Clients are served round-robin (one queued job of each in turn), a client's queue can be capped,
// and a cancelled job is dropped unrun.
TEST(ComputePool, ClientsTakeTurnsAndCancelledJobsNeverRun) {
  ComputePool pool(1);
  HeldWorker held(pool);
  ASSERT_TRUE(pool.submit(held.recorder("a1"), "10.0.0.1", 3));
  const Submission a2 = pool.submit(held.recorder("a2"), "10.0.0.1", 3);
  ASSERT_TRUE(a2);
  ASSERT_TRUE(pool.submit(held.recorder("a3"), "10.0.0.1", 3));
  const Submission a4 = pool.submit(held.recorder("a4"), "10.0.0.1", 3);
  EXPECT_FALSE(a4);
  EXPECT_TRUE(a4.over_share);
  ASSERT_TRUE(pool.submit(held.recorder("b1"), "10.0.0.2", 3));
  ASSERT_TRUE(pool.submit(held.recorder("c1"), "10.0.0.3", 3));
  EXPECT_EQ(pool.queued(), 5u);
  EXPECT_EQ(pool.queued_for("10.0.0.1"), 3u);
  EXPECT_TRUE(pool.cancel("10.0.0.1", a2.ticket));
  EXPECT_FALSE(pool.cancel("10.0.0.1", a2.ticket));
  EXPECT_FALSE(pool.cancel("10.0.0.2", a2.ticket)) << "a ticket belongs to its client";
  EXPECT_EQ(pool.queued(), 4u);
  EXPECT_EQ(pool.cancelled_jobs(), 1u);
  std::promise<void> done;
  ASSERT_TRUE(pool.submit([&] { done.set_value(); }, "10.0.0.2"));
  held.release();
  ASSERT_EQ(done.get_future().wait_for(std::chrono::seconds(20)), std::future_status::ready);
  // 10.0.0.1 queued three before the others queued one: it still gets one turn in each round.
  EXPECT_EQ(held.order(), (std::vector<std::string>{"a1", "b1", "c1", "a3"}));
  EXPECT_EQ(pool.queued(), 0u);
}

// The store lane answers while every computation thread is busy.
TEST(ComputePool, StoreLaneRunsWhileEveryWorkerIsBusy) {
  ComputePool pool(1);
  HeldWorker held(pool);
  ASSERT_TRUE(pool.submit([] {}, "10.0.0.1"));  // queued behind the busy worker
  std::promise<void> answered;
  ASSERT_TRUE(pool.submit_store([&] { answered.set_value(); }));
  EXPECT_EQ(answered.get_future().wait_for(std::chrono::seconds(20)), std::future_status::ready);
  EXPECT_EQ(pool.running(), 1u);
  EXPECT_EQ(pool.queued(), 1u);
  held.release();
  pool.stop();
  EXPECT_TRUE(pool.join_for(std::chrono::seconds(20)));
  EXPECT_EQ(pool.store_jobs(), 1u);
}

// --precompute-bands: every model's bands 0..B are computed in the background, shown by the
// model's availability and the metrics; a client's request meanwhile is answered.
TEST(Precompute, ModelsAreFilledInTheBackground) {
  test::ModelDirectory dir;
  ServiceOptions options = test::test_options();
  options.precompute_bands = 6;
  auto service = test::make_service(dir, options);
  const auto models = service->catalog().list();
  ASSERT_FALSE(models.empty());
  for (const ModelPtr& model : models) service->precompute(model);
  // A client band while the precomputation runs: computed or found, never refused.
  auto first = service->band(*models.front(), models.front()->source, 9);
  ASSERT_TRUE(first) << first.error().message;
  const auto deadline = std::chrono::steady_clock::now() + std::chrono::seconds(60);
  auto all_done = [&] {
    for (const ModelPtr& model : models) {
      if (model->availability->available() < 7) return false;
    }
    return true;
  };
  while (!all_done() && std::chrono::steady_clock::now() < deadline) std::this_thread::sleep_for(std::chrono::milliseconds(20));
  ASSERT_TRUE(all_done());
  while (service->metrics().precompute_models_pending.load() != 0 && std::chrono::steady_clock::now() < deadline) {
    std::this_thread::sleep_for(std::chrono::milliseconds(20));
  }
  EXPECT_EQ(service->metrics().precompute_models_pending.load(), 0);
  EXPECT_EQ(service->metrics().precomputed_bands.load(), 7 * models.size());
  const std::string text = service->metrics_text();
  EXPECT_NE(text.find("chihat_precompute_bands_total " + std::to_string(7 * models.size())), std::string::npos)
      << text;
  // Off (-1, the library default): nothing is queued.
  test::ModelDirectory other;
  auto quiet = test::make_service(other);
  quiet->precompute(quiet->catalog().list().front());
  EXPECT_EQ(quiet->metrics().precompute_models_pending.load(), 0);
  EXPECT_EQ(quiet->pool().background_queued(), 0u);
}

}  // namespace
}  // namespace chihat::server
