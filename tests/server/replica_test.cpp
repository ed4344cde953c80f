// Replicas sharing one real redis-server (issue 18; docs/scaling.md): a band computed by one is
// served by the other without computing; two cold replicas compute each band once; catalog
// changes reach the other replica within a second and survive a SIGKILL; two writes of one id at
// once: one wins, the other gets 409; Redis gone: streams go on, writes answer 503
// store_unavailable, /readyz and /metrics say so, and the replicas recover when it returns.
// redis-server runs on a unix socket in a temporary directory (tests/support/redis_server.hpp).
#include <gtest/gtest.h>

#include <signal.h>
#include <unistd.h>

#include <chrono>
#include <filesystem>
#include <fstream>
#include <future>
#include <map>
#include <sstream>
#include <string>
#include <thread>

#include <nlohmann/json.hpp>

#include "chihat/bands/bands.hpp"
#include "chihat/mesh/mesh_check.hpp"
#include "chihat/store/coefficient_cache.hpp"
#include "chihat/store/whole_model.hpp"
#include "net_test_client.hpp"
#include "server_child.hpp"
#include "store/redis_client.hpp"
#include "support/metrics_text.hpp"
#include "support/redis_server.hpp"
#include "support/temp_dir.hpp"
#include "support/test_support.hpp"

namespace chihat::server {
namespace {

using namespace test::net_test_names;
using chihat::test::RedisServer;
using chihat::test::TempDir;
using json = nlohmann::json;
using test::read_file;
using test::reference;
using test::write;
namespace fs = std::filesystem;

double metric(std::uint16_t port, const std::string& name) {
  return chihat::test::metric(http_request(port, http::verb::get, "/metrics").response.body(), name).value_or(-1);
}

std::string content_hash(std::uint16_t port, const std::string& id) {
  const HttpResult r = http_request(port, http::verb::get, "/v1/models/" + id);
  return r.status() == 200 ? json::parse(r.response.body())["content_hash"].get<std::string>() : "";
}

// Polls until `done` (every 20 ms, up to `limit`): the time it took, or nullopt.
template <class F>
std::optional<std::chrono::milliseconds> within(std::chrono::milliseconds limit, F done) {
  const auto start = Clock::now();
  while (Clock::now() - start < limit) {
    if (done()) return std::chrono::duration_cast<std::chrono::milliseconds>(Clock::now() - start);
    std::this_thread::sleep_for(20ms);
  }
  return std::nullopt;
}

TEST(RedisUrl, BothFormsParseAndAnythingElseIsRefusedNamingWhy) {
  auto tcp = parse_redis_url("redis://cache.internal:6380/3");
  ASSERT_TRUE(tcp.ok()) << tcp.error().message;
  EXPECT_EQ(tcp->host, "cache.internal");
  EXPECT_EQ(tcp->port, 6380);
  EXPECT_EQ(tcp->db, 3);
  auto unix_socket = parse_redis_url("unix:///run/redis/redis.sock?db=2");
  ASSERT_TRUE(unix_socket.ok()) << unix_socket.error().message;
  EXPECT_EQ(unix_socket->socket_path, "/run/redis/redis.sock");
  EXPECT_EQ(unix_socket->db, 2);
  const std::pair<const char*, const char*> bad[] = {
      {"http://host:6379", "unknown scheme"},      {"redis://host", "missing :PORT"},
      {"redis://:6379", "missing HOST"},           {"redis://host:0", "port must be 1..65535"},
      {"redis://host:6379/16", "database must be 0..15"}, {"redis://ho st:6379", "HOST must be"},
      {"unix://relative.sock", "must be absolute"}, {"unix:///r.sock?database=1", "db=0..15"},
  };
  for (const auto& [url, why] : bad) {
    auto r = parse_redis_url(url);
    ASSERT_FALSE(r.ok()) << url;
    EXPECT_NE(r.error().message.find(why), std::string::npos) << url << ": " << r.error().message;
  }
  // chihat-server refuses a bad URL as a usage error (exit 2) before doing anything.
  chihat::test::SpawnOptions merged;
  merged.stderr_on_stdout = true;
  chihat::test::ChildProcess server(chihat::test::command_line(CHIHAT_SERVER_PATH, {"--redis", "redis://host"}), merged);
  EXPECT_EQ(server.collect_until_exit(std::chrono::seconds(20)), 2);
  EXPECT_NE(server.output().find("--redis: redis URL 'redis://host': missing :PORT"), std::string::npos)
      << server.output();
}

class Replicas : public ::testing::Test {
 protected:
  void SetUp() override {
    if (!RedisServer::available()) GTEST_SKIP() << "redis-server is not installed (scripts/setup installs it)";
    models_ = dir_ / "models";
    fs::create_directories(models_);
    for (const char* name : {"knight-1k.ply", "tetrahedron.off"}) fs::copy_file(reference(name), models_ / name);
    ASSERT_TRUE(redis_.start()) << "redis-server did not start";
  }
  std::vector<std::string> flags(const std::string& name) const {
    return {"--models", models_.string(), "--redis", redis_.url(), "--cache-dir", (dir_ / name).string(),
            "--max-band", "12", "--redis-lease", "5"};
  }
  std::unique_ptr<test::ServerChild> replica(const std::string& name) const {
    auto r = std::make_unique<test::ServerChild>(flags(name), dir_ / (name + ".log"));
    EXPECT_NE(r->port(), 0) << r->log();
    return r;
  }

  TempDir dir_{"chihat-replicas-"};
  fs::path models_;
  RedisServer redis_{dir_.path()};
};

TEST_F(Replicas, ABandComputedByOneIsServedByTheOtherWithoutComputing) {
  auto a = replica("a");
  auto b = replica("b");
  const std::string target = "/v1/models/knight-1k/bands?from=0&to=10&encoding=float64";
  const HttpResult first = http_request(a->port(), http::verb::get, target);
  ASSERT_EQ(first.status(), 200u) << first.response.body();
  EXPECT_GT(metric(a->port(), "chihat_cache_computed_coefficients_total"), 0);
  const HttpResult second = http_request(b->port(), http::verb::get, target);
  ASSERT_EQ(second.status(), 200u);
  EXPECT_EQ(second.response.body(), first.response.body());
  EXPECT_EQ(metric(b->port(), "chihat_cache_computed_coefficients_total"), 0);
  EXPECT_EQ(metric(b->port(), "chihat_cache_shared_hits_total"), 11);
  EXPECT_EQ(metric(b->port(), "chihat_shared_store_up"), 1);
  // Kept on B's disk too: a restart of B without Redis still has them.
  EXPECT_EQ(metric(b->port(), "chihat_cache_disk_files"), 11);
}

// --band-key-file with a shared Redis (issue 21): replicas of one key share bands through it, each
// entry carrying the key's MAC; a replica with another key refuses every entry (MAC mismatch),
// computes the bands itself and serves the same values.
TEST_F(Replicas, WithABandKeyOnlyReplicasOfTheSameKeyShareBands) {
  auto key_file = [&](const char* name, char fill) {
    const fs::path path = dir_.path() / name;
    std::ofstream(path, std::ios::binary) << std::string(32, fill);
    fs::permissions(path, fs::perms::owner_read | fs::perms::owner_write);
    return path.string();
  };
  const std::string key = key_file("band.key", 'k'), other = key_file("other.key", 'o');
  auto keyed_replica = [&](const std::string& name, const std::string& file) {
    std::vector<std::string> f = flags(name);
    f.insert(f.end(), {"--band-key-file", file});
    auto r = std::make_unique<test::ServerChild>(f, dir_ / (name + ".log"));
    EXPECT_NE(r->port(), 0) << r->log();
    return r;
  };
  auto a = keyed_replica("a", key);
  auto b = keyed_replica("b", key);
  auto c = keyed_replica("c", other);
  const std::string target = "/v1/models/knight-1k/bands?from=0&to=10&encoding=float64";
  const HttpResult first = http_request(a->port(), http::verb::get, target);
  ASSERT_EQ(first.status(), 200u) << first.response.body();
  const HttpResult same_key = http_request(b->port(), http::verb::get, target);
  ASSERT_EQ(same_key.status(), 200u);
  EXPECT_EQ(same_key.response.body(), first.response.body());
  EXPECT_EQ(metric(b->port(), "chihat_cache_computed_coefficients_total"), 0);
  EXPECT_EQ(metric(b->port(), "chihat_cache_shared_hits_total"), 11);
  EXPECT_EQ(metric(b->port(), "chihat_cache_shared_damaged_total"), 0);
  const HttpResult other_key = http_request(c->port(), http::verb::get, target);
  ASSERT_EQ(other_key.status(), 200u);
  EXPECT_EQ(other_key.response.body(), first.response.body()) << "computed again, the same values";
  EXPECT_GT(metric(c->port(), "chihat_cache_computed_coefficients_total"), 0);
  EXPECT_EQ(metric(c->port(), "chihat_cache_shared_hits_total"), 0);
  EXPECT_GE(metric(c->port(), "chihat_cache_shared_damaged_total"), 11);
  EXPECT_NE(c->log().find("refused (MAC mismatch (HMAC-SHA-256 of the first"), std::string::npos) << c->log();
}

TEST_F(Replicas, TwoColdReplicasComputeEachBandOnce) {
  auto a = replica("a");
  auto b = replica("b");
  const std::string target = "/v1/models/knight-1k/bands?from=0&to=12&encoding=float64";
  auto ask = [&](std::uint16_t port) { return http_request(port, http::verb::get, target); };
  auto fa = std::async(std::launch::async, ask, a->port());
  auto fb = std::async(std::launch::async, ask, b->port());
  const HttpResult ra = fa.get(), rb = fb.get();
  ASSERT_EQ(ra.status(), 200u);
  ASSERT_EQ(rb.status(), 200u);
  EXPECT_EQ(ra.response.body(), rb.response.body());
  const double computed = metric(a->port(), "chihat_cache_computed_coefficients_total") +
                          metric(b->port(), "chihat_cache_computed_coefficients_total");
  EXPECT_EQ(computed, static_cast<double>(cumulative_size(12)));
}

TEST_F(Replicas, ALeaseLeftByADeadReplicaDelaysTheBandByAtMostItsExpiry) {
  // A lease on knight-1k's band 5 that no live replica holds (its holder died): the replica waits
  // for it to expire (1.5 s), then computes the band itself.
  auto solid = load_solid(reference("knight-1k.ply"));
  ASSERT_TRUE(solid.ok());
  auto source = whole_model_source(std::move(*solid));
  ASSERT_TRUE(source.ok());
  const std::string lease = "chihat:v1:lease:" + model_key(*source).digest() + "-5.chb";
  auto a = replica("a");
  const auto start = Clock::now();
  chihat::test::ChildProcess cli(chihat::test::command_line(
      "/usr/bin/redis-cli", {"-s", redis_.socket().string(), "SET", lease, "a-replica-that-died", "PX", "1500"}));
  ASSERT_EQ(cli.wait(), 0);
  const HttpResult band = http_request(a->port(), http::verb::get, "/v1/models/knight-1k/bands?from=5&to=5");
  const double waited = std::chrono::duration<double>(Clock::now() - start).count();
  ASSERT_EQ(band.status(), 200u) << band.response.body();
  std::printf("band 5 after %.2f s behind a dead replica's 1.5 s lease\n", waited);
  EXPECT_GT(waited, 1.2);
  // Expiry, then the next poll (at most 100 ms) takes the lease; the rest is slack for a loaded
  // or sanitized build. Without expiry it would wait for ever.
  EXPECT_LT(waited, 1.5 + 2.5);
  EXPECT_EQ(metric(a->port(), "chihat_cache_shared_lease_waits_total"), 1);
  EXPECT_EQ(metric(a->port(), "chihat_cache_computed_coefficients_total"), static_cast<double>(band_size(5)));
}

TEST_F(Replicas, CatalogChangesReachTheOtherReplicaWithinASecondAndSurviveSigkill) {
  auto a = replica("a");
  auto b = replica("b");
  ASSERT_EQ(write(a->port(), http::verb::put, "/v1/models/shared", read_file(reference("torus-32x16.off"))).status(),
            201u);
  const std::string put_hash = content_hash(a->port(), "shared");
  auto seen = within(1000ms, [&] { return content_hash(b->port(), "shared") == put_hash; });
  ASSERT_TRUE(seen) << "the upload did not reach the other replica within a second";
  std::printf("upload seen by the other replica after %lld ms\n", static_cast<long long>(seen->count()));

  // Edit on B (moving a vertex of the tetrahedron outward), seen by A.
  const json edit = {{"moved_vertices", json::array({json{{"vertex", 0}, {"position", {-0.01, -0.01, -0.01}}}})}};
  const HttpResult patch = write(b->port(), http::verb::patch, "/v1/models/tetrahedron", edit.dump());
  ASSERT_EQ(patch.status(), 200u) << patch.response.body();
  EXPECT_EQ(patch.response["Chihat-Durability"], "redis");
  const std::string edited = json::parse(patch.response.body())["content_hash"];
  EXPECT_TRUE(within(1000ms, [&] { return content_hash(a->port(), "tetrahedron") == edited; }));

  ASSERT_EQ(write(a->port(), http::verb::delete_, "/v1/models/knight-1k").status(), 204u);
  EXPECT_TRUE(within(1000ms, [&] { return http_request(b->port(), http::verb::get, "/v1/models/knight-1k").status() == 404; }));

  // SIGKILL both, restart one: the shared catalog is Redis'.
  a->kill9();
  b->kill9();
  auto c = replica("c");
  EXPECT_EQ(content_hash(c->port(), "shared"), put_hash);
  EXPECT_EQ(content_hash(c->port(), "tetrahedron"), edited);
  EXPECT_EQ(http_request(c->port(), http::verb::get, "/v1/models/knight-1k").status(), 404u);
}

// A delete made on one replica reaches the other through the shared catalog, which then releases
// the engines it had prepared for that model (BandPlanner::forget), as for a local delete.
TEST_F(Replicas, AModelDeletedOnAnotherReplicaReleasesItsEngines) {
  auto a = replica("a");
  auto b = replica("b");
  ASSERT_EQ(http_request(b->port(), http::verb::get, "/v1/models/knight-1k/bands?from=0&to=6").status(), 200u);
  const double prepared = metric(b->port(), "chihat_planner_prepared_models");
  ASSERT_GE(prepared, 1.0) << "B computed knight-1k's bands on a prepared engine";
  const double forgotten = metric(b->port(), "chihat_planner_forgotten_models_total");
  ASSERT_EQ(write(a->port(), http::verb::delete_, "/v1/models/knight-1k").status(), 204u);
  EXPECT_TRUE(within(2000ms, [&] {
    return metric(b->port(), "chihat_planner_forgotten_models_total") > forgotten;
  })) << "B kept the engines of a model deleted on A";
  EXPECT_LT(metric(b->port(), "chihat_planner_prepared_models"), prepared);
}

TEST_F(Replicas, TwoWritesOfOneIdAtOnceOneWinsTheOtherGets409) {
  auto a = replica("a");
  auto b = replica("b");
  const std::string torus = read_file(reference("torus-32x16.off")), cube = read_file(reference("unit-cube.off"));
  int conflicts = 0;
  for (int round = 0; round < 5; ++round) {
    const std::string target = "/v1/models/race-" + std::to_string(round);
    auto fa = std::async(std::launch::async, [&] { return write(a->port(), http::verb::put, target, torus); });
    auto fb = std::async(std::launch::async, [&] { return write(b->port(), http::verb::put, target, cube); });
    const HttpResult ra = fa.get(), rb = fb.get();
    const unsigned sa = ra.status(), sb = rb.status();
    // One creates; the other is refused (409), or — when the first write reached it before it
    // wrote — replaces it (200). Never two creations.
    EXPECT_TRUE((sa == 201 && (sb == 409 || sb == 200)) || (sb == 201 && (sa == 409 || sa == 200)))
        << sa << " " << sb << " " << ra.response.body() << rb.response.body();
    if (sa == 409 || sb == 409) {
      ++conflicts;
      EXPECT_EQ((sa == 409 ? ra : rb).code(), "conflict");
    }
    // Both replicas end on the same content.
    const std::string id = "race-" + std::to_string(round);
    EXPECT_TRUE(within(1000ms, [&] {
      const std::string h = content_hash(a->port(), id);
      return !h.empty() && h == content_hash(b->port(), id);
    }));
  }
  EXPECT_GT(conflicts, 0);
}

TEST_F(Replicas, RedisGoneStreamsGoOnWritesAnswer503AndTheReplicaRecovers) {
  auto a = replica("a");
  // A stream open while Redis goes away, and one opened after: both end with every band.
  WsClient before(a->port());
  ASSERT_TRUE(before.open());
  ASSERT_FALSE(before.send(stream_request(1, "knight-1k", 0, 12)));
  redis_.stop();
  WsClient after(a->port());
  ASSERT_TRUE(after.open());
  ASSERT_FALSE(after.send(stream_request(2, "tetrahedron", 0, 12)));
  for (WsClient* client : {&before, &after}) {
    int bands = 0;
    for (;;) {
      auto message = client->receive(30s);
      ASSERT_TRUE(message) << client->last_error.message();
      ASSERT_FALSE(message->has_error()) << message->error().message();
      bands += message->has_band();
      if (message->has_end_of_stream()) break;
    }
    EXPECT_EQ(bands, 13);
  }
  const HttpResult bands = http_request(a->port(), http::verb::get, "/v1/models/knight-1k/bands?from=0&to=6");
  EXPECT_EQ(bands.status(), 200u) << bands.response.body();
  const HttpResult put = write(a->port(), http::verb::put, "/v1/models/late", read_file(reference("unit-cube.off")));
  EXPECT_EQ(put.status(), 503u);
  EXPECT_EQ(put.code(), "store_unavailable");
  EXPECT_EQ(metric(a->port(), "chihat_shared_store_up"), 0);
  const HttpResult ready = http_request(a->port(), http::verb::get, "/readyz");
  EXPECT_EQ(ready.status(), 200u);
  EXPECT_EQ(json::parse(ready.response.body())["shared_store"], "unreachable");
  EXPECT_NE(a->log().find("shared store unreachable"), std::string::npos);

  ASSERT_TRUE(redis_.start());
  auto recovered = within(5000ms, [&] {
    return write(a->port(), http::verb::put, "/v1/models/late", read_file(reference("unit-cube.off"))).status() == 201;
  });
  EXPECT_TRUE(recovered);
  EXPECT_EQ(metric(a->port(), "chihat_shared_store_up"), 1);
  EXPECT_EQ(json::parse(http_request(a->port(), http::verb::get, "/readyz").response.body())["shared_store"], "up");
}

// A free TCP port on 127.0.0.1 for nginx (which cannot report a port 0 of its own).
std::uint16_t free_port() {
  net::io_context ioc;
  tcp::acceptor acceptor(ioc, {net::ip::make_address("127.0.0.1"), 0});
  return acceptor.local_endpoint().port();
}

// scripts/replicas on knight-1k up to `max_band`: nginx's port (0 when it did not start) and
// each replica's port and pid, from the lines it prints.
struct ReplicaScript {
  TempDir dir{"chihat-replicas-script-"};
  std::uint16_t port = free_port();
  std::map<std::uint16_t, pid_t> replicas;
  chihat::test::ChildProcess script;

  explicit ReplicaScript(int max_band) {
    fs::create_directories(dir / "models");
    fs::copy_file(reference("knight-1k.ply"), dir / "models" / "knight-1k.ply");
    const fs::path build = fs::path(CHIHAT_SERVER_PATH).parent_path().parent_path();
    script.start(chihat::test::command_line(
        std::string(CHIHAT_SOURCE_DIR) + "/scripts/replicas",
        {"--port", std::to_string(port), "--build", build.string(), "--models", (dir / "models").string(), "--token",
         test::kWriteToken, "--", "--no-calibrate", "--precompute-bands", "-1", "--max-band",
         std::to_string(max_band)}));
    if (script.wait_listening(std::chrono::seconds(60)) != port) port = 0;
    std::istringstream lines(script.output());
    for (std::string line; std::getline(lines, line);) {
      const auto at = line.find("http://127.0.0.1:"), pid = line.find("(pid ");
      if (line.starts_with("replica ") && at != std::string::npos && pid != std::string::npos) {
        replicas[static_cast<std::uint16_t>(std::stoi(line.substr(at + 17)))] = std::stoi(line.substr(pid + 5));
      }
    }
  }
  static bool available() { return RedisServer::available() && ::access("/usr/sbin/nginx", X_OK) == 0; }
};

// scripts/replicas: redis, two replicas and nginx on loopback. A stream, an upload and a band query
// through nginx; the upload is on both replicas.
TEST(ReplicasScript, StreamsAndWritesGoThroughNginxToBothReplicas) {
  if (!ReplicaScript::available()) GTEST_SKIP() << "redis-server or nginx is not installed (scripts/setup installs them)";
  ReplicaScript run(12);
  const std::uint16_t port = run.port;
  ASSERT_NE(port, 0) << run.script.output();
  ASSERT_EQ(run.replicas.size(), 2u) << run.script.output();

  WsClient client(port);
  ASSERT_TRUE(client.open()) << client.handshake_error.message();
  ASSERT_FALSE(client.send(stream_request(1, "knight-1k", 0, 12)));
  int bands = 0;
  for (;;) {
    auto message = client.receive(30s);
    ASSERT_TRUE(message) << client.last_error.message();
    ASSERT_FALSE(message->has_error()) << message->error().message();
    bands += message->has_band();
    if (message->has_end_of_stream()) break;
  }
  EXPECT_EQ(bands, 13);
  ASSERT_EQ(write(port, http::verb::put, "/v1/models/through-nginx", read_file(reference("unit-cube.off"))).status(),
            201u);
  for (const auto& [replica, pid] : run.replicas) {
    EXPECT_TRUE(within(1000ms, [&] {
      return http_request(replica, http::verb::get, "/v1/models/through-nginx").status() == 200;
    })) << replica;
  }
  EXPECT_EQ(run.script.terminate(std::chrono::seconds(20)), 0);
}

#ifdef CHIHAT_CLIENT_PATH
// The bytes of the one file in `dir` ("" when there is not exactly one).
std::string only_file(const fs::path& dir) {
  std::vector<fs::path> files;
  if (fs::exists(dir)) {
    for (const auto& e : fs::directory_iterator(dir)) files.push_back(e.path());
  }
  return files.size() == 1 ? read_file(files[0]) : "";
}

// A replica SIGKILLed mid-stream: chihat-client --reconnect through nginx resumes on the other one,
// and the level it reconstructs from bands 0..28 is byte for byte the one of a stream that was
// never interrupted (every band equal).
TEST(ReplicasScript, AReplicaKilledMidStreamTheClientResumesOnTheOther) {
  if (!ReplicaScript::available()) GTEST_SKIP() << "redis-server or nginx is not installed (scripts/setup installs them)";
  ReplicaScript run(28);
  const std::uint16_t port = run.port;
  ASSERT_NE(port, 0) << run.script.output();
  ASSERT_EQ(run.replicas.size(), 2u) << run.script.output();
  const TempDir& dir = run.dir;
  const auto& replicas = run.replicas;
  const std::string url = "ws://127.0.0.1:" + std::to_string(port);
  auto client = [&](const fs::path& out, std::vector<std::string> extra) {
    std::vector<std::string> args = {url, "knight-1k", "--bands", "0:28", "--levels", "28", "--out", out.string(),
                                     "--json", "--encoding", "float64"};
    args.insert(args.end(), extra.begin(), extra.end());
    return std::make_unique<chihat::test::ChildProcess>(chihat::test::command_line(CHIHAT_CLIENT_PATH, args));
  };
  auto whole = client(dir / "whole", {});
  ASSERT_EQ(whole->collect_until_exit(std::chrono::seconds(60)), 0) << whole->output();
  const std::string expected = only_file(dir / "whole");
  ASSERT_FALSE(expected.empty());

  // ~0.5 MB of float64 payload at 150 kB/s: the stream runs for seconds, the kill lands inside it.
  auto resumed = client(dir / "resumed", {"--rate", "150000", "--reconnect", "3"});
  pid_t serving = 0;
  ASSERT_TRUE(within(10000ms, [&] {
    for (const auto& [p, pid] : replicas) {
      if (metric(p, "chihat_streams_open") == 1) serving = pid;
    }
    return serving != 0;
  }));
  std::this_thread::sleep_for(1s);
  ASSERT_EQ(::kill(serving, SIGKILL), 0);
  ASSERT_EQ(resumed->collect_until_exit(std::chrono::seconds(60)), 0) << resumed->output();
  EXPECT_NE(resumed->output().find("\"reconnects\":1"), std::string::npos) << resumed->output();
  EXPECT_EQ(only_file(dir / "resumed"), expected);
  run.script.terminate(std::chrono::seconds(20));
}
#endif

}  // namespace
}  // namespace chihat::server
