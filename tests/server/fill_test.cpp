// chihat-fill (server/fill/): the MPI-free split and partial bands in process (FillPlan.*), and
// the program itself, alone and under mpirun (FillMpi.*: registered by tests/server/CMakeLists.txt
// only when MPI's mpirun is found). Values are held against one process's exact computation
// (compute_bands, the server's engine) within 1e-12·V/L³, the spectrum's tolerance.
#include <gtest/gtest.h>

#include <signal.h>
#include <sys/types.h>

#include <chrono>
#include <complex>
#include <cstdlib>
#include <filesystem>
#include <fstream>
#include <optional>
#include <sstream>
#include <string>
#include <utility>
#include <vector>

#include <nlohmann/json.hpp>

#include "chihat/bands/band_file.hpp"
#include "chihat/bands/bands.hpp"
#include "chihat/bands/model_bands.hpp"
#include "chihat/mesh/mesh_check.hpp"
#include "chihat/store/whole_model.hpp"
#include "fill/fill_plan.hpp"
#include "support/child_process.hpp"
#include "support/metrics_text.hpp"
#include "support/redis_server.hpp"
#include "support/temp_dir.hpp"
#include "support/ws_test_client.hpp"

namespace chihat {
namespace {

namespace fs = std::filesystem;

fs::path repository_mesh(const char* where, const char* name) { return fs::path(CHIHAT_SOURCE_DIR) / where / name; }

struct Loaded {
  SolidMesh solid;
  ModelFrame frame;
};

Loaded load(const fs::path& path) {
  auto solid = load_solid(path);
  EXPECT_TRUE(solid) << solid.error().message;
  auto frame = ModelFrame::around(solid->report.bbox);
  EXPECT_TRUE(frame);
  return {std::move(*solid), *frame};
}

// Max |a − b| over every coefficient of bands 0..B, relative to V/L³.
double max_difference(const std::vector<std::vector<std::complex<double>>>& a,
                      const std::vector<std::vector<std::complex<double>>>& b, double volume, double period) {
  EXPECT_EQ(a.size(), b.size());
  double worst = 0;
  for (std::size_t band = 0; band < std::min(a.size(), b.size()); ++band) {
    EXPECT_EQ(a[band].size(), b[band].size()) << "band " << band;
    for (std::size_t i = 0; i < std::min(a[band].size(), b[band].size()); ++i) {
      worst = std::max(worst, std::abs(a[band][i] - b[band][i]));
    }
  }
  return worst / (volume / (period * period * period));
}

std::vector<std::vector<std::complex<double>>> exact_bands(const Loaded& m, int B) {
  auto bands = compute_bands(m.solid.mesh, m.frame, B);
  EXPECT_TRUE(bands) << bands.error().message;
  return bands ? bands->bands : std::vector<std::vector<std::complex<double>>>{};
}

TEST(FillPlan, SplitsTrianglesAndWholeBandsEvenly) {
  for (int P : {1, 2, 3, 7}) {
    std::size_t covered = 0;
    for (int r = 0; r < P; ++r) {
      const fill::TriangleRange range = fill::triangle_range(1001, P, r);
      EXPECT_EQ(range.begin, covered);
      EXPECT_LE(range.size(), 1001 / P + 1);
      covered = range.end;
    }
    EXPECT_EQ(covered, 1001u);
    const std::vector<int> first = fill::band_owners(64, P);
    ASSERT_EQ(first.size(), static_cast<std::size_t>(P) + 1);
    EXPECT_EQ(first.front(), 0);
    EXPECT_EQ(first.back(), 65);
    const double share = static_cast<double>(cumulative_size(64)) / P;
    for (int r = 0; r < P; ++r) {
      EXPECT_LE(first[r], first[r + 1]);
      const double held = static_cast<double>(cumulative_size(first[r + 1] - 1) - cumulative_size(first[r] - 1));
      // Whole bands: off the even share by at most the largest band, band 64.
      EXPECT_NEAR(held, share, static_cast<double>(band_size(64))) << "P " << P << " rank " << r;
    }
  }
  // More ranks than bands: the last ranks own none.
  const std::vector<int> few = fill::band_owners(1, 4);
  EXPECT_EQ(few.back(), 2);
  EXPECT_EQ(few[0], 0);
}

TEST(FillPlan, PartialBandsOfEitherEngineSumToTheWhole) {
  const Loaded knight = load(repository_mesh("tests/data/reference", "knight-1k.ply"));
  const int B = 12, P = 3;
  const auto expected = exact_bands(knight, B);
  for (fill::FillEngine engine : {fill::FillEngine::kExact, fill::FillEngine::kSpectrum}) {
    std::vector<std::complex<double>> sum;
    for (int r = 0; r < P; ++r) {
      const TriangleMesh part =
          fill::part_mesh(knight.solid.mesh, fill::triangle_range(knight.solid.mesh.triangles.size(), P, r));
      auto values = fill::partial_bands(part, knight.frame, B, engine, knight.solid.report.volume, P, {});
      ASSERT_TRUE(values) << values.error().message;
      ASSERT_EQ(values->size(), cumulative_size(B));
      if (sum.empty()) sum.assign(values->size(), 0.0);
      for (std::size_t i = 0; i < sum.size(); ++i) sum[i] += (*values)[i];
    }
    std::vector<std::vector<std::complex<double>>> got;
    std::size_t offset = 0;
    for (int b = 0; b <= B; ++b) {
      got.emplace_back(sum.begin() + static_cast<std::ptrdiff_t>(offset),
                       sum.begin() + static_cast<std::ptrdiff_t>(offset + band_size(b)));
      offset += band_size(b);
    }
    const double err = max_difference(got, expected, knight.solid.report.volume, knight.frame.period());
    std::printf("[          ] knight-1k, %d parts, %s: max |Δc|/(V/L³) = %.2e\n", P, fill::to_string(engine), err);
    EXPECT_LE(err, engine == fill::FillEngine::kExact ? 1e-13 : 1e-12) << fill::to_string(engine);
  }
}

TEST(FillPlan, EngineChoiceFollowsThePlannersTest) {
  const Loaded bob = load(repository_mesh("samples", "bob-11k.ply"));
  const CostModel nominal;
  fill::FillOptions options;
  double exact = 0, spectrum = 0;
  // Band 0 alone, or a few low bands: below the planner's minimum, never a fill.
  EXPECT_EQ(fill::choose_engine(bob.solid.mesh, bob.frame, 0, options, nominal), fill::FillEngine::kExact);
  EXPECT_EQ(fill::choose_engine(bob.solid.mesh, bob.frame, 2, options, nominal, &exact), fill::FillEngine::kExact);
  EXPECT_LT(exact, PlannerOptions{}.min_fill_seconds);
  // Bands 0..48 of 10k triangles: the fill pays by far.
  EXPECT_EQ(fill::choose_engine(bob.solid.mesh, bob.frame, 48, options, nominal, &exact, &spectrum),
            fill::FillEngine::kSpectrum);
  EXPECT_LT(spectrum * PlannerOptions{}.fill_margin, exact);
  // Not allowed: exact only, or B above the spectrum's cap.
  options.tolerance = 0;
  EXPECT_EQ(fill::choose_engine(bob.solid.mesh, bob.frame, 48, options, nominal), fill::FillEngine::kExact);
  options.tolerance = 1e-12;
  options.spectrum_max_band = 32;
  EXPECT_EQ(fill::choose_engine(bob.solid.mesh, bob.frame, 48, options, nominal), fill::FillEngine::kExact);
}

// The values of a JSON band answer (format=json, float64), band by band.
std::vector<std::vector<std::complex<double>>> served_bands(const std::string& body) {
  std::vector<std::vector<std::complex<double>>> served;
  const auto json = nlohmann::json::parse(body);
  for (const auto& band : json.at("bands")) {
    served.emplace_back();
    for (const auto& v : band.at("values")) served.back().emplace_back(v.at("re").get<double>(), v.at("im").get<double>());
  }
  return served;
}

// chihat-fill as a child process: its exit code and everything it printed (stderr merged).
struct FillRun {
  int code = -1;
  std::string output;
};

FillRun run_fill(const std::vector<std::string>& args, int ranks, bool oversubscribe = false) {
  std::vector<std::string> argv;
  if (ranks > 0) {
    argv = {CHIHAT_MPIEXEC, "-np", std::to_string(ranks)};
    if (oversubscribe) argv.push_back("--oversubscribe");
  }
  argv.push_back(CHIHAT_FILL_PATH);
  argv.insert(argv.end(), args.begin(), args.end());
  test::SpawnOptions options;
  options.stderr_on_stdout = true;
  test::ChildProcess child(argv, options);
  FillRun run;
  run.code = child.collect_until_exit(std::chrono::seconds(120));
  run.output = child.output();
  return run;
}

// mpirun -np P chihat-fill MESH --to B -o FILE, against one process's exact bands.
void expect_band_file_matches(int P, bool oversubscribe, const fs::path& mesh, int B, const std::string& engine) {
  const Loaded m = load(mesh);
  test::TempDir dir;
  const fs::path out = dir.path() / "bands.chb";
  const FillRun run = run_fill({mesh.string(), "--to", std::to_string(B), "-o", out.string(), "--engine", engine}, P,
                           oversubscribe);
  ASSERT_EQ(run.code, 0) << run.output;
  EXPECT_NE(run.output.find("rank " + std::to_string(P - 1) + "/" + std::to_string(P)), std::string::npos)
      << run.output;
  EXPECT_NE(run.output.find("engine: " + engine), std::string::npos) << run.output;
  auto bands = load_bands(out);
  ASSERT_TRUE(bands) << bands.error().message;
  EXPECT_EQ(bands->frame.centre(), m.frame.centre());
  EXPECT_EQ(bands->frame.period(), m.frame.period());
  const double err = max_difference(bands->bands, exact_bands(m, B), m.solid.report.volume, m.frame.period());
  std::printf("[          ] %s, %d ranks, %s, bands 0..%d: max |Δc|/(V/L³) = %.2e\n", mesh.filename().c_str(), P,
              engine.c_str(), B, err);
  EXPECT_LE(err, 1e-12);
}

TEST(FillMpi, TwoRanksSpectrumMatchesOneProcess) {
  expect_band_file_matches(2, false, repository_mesh("samples", "bob-11k.ply"), 24, "spectrum");
}

TEST(FillMpi, TwoRanksExactMatchesOneProcess) {
  expect_band_file_matches(2, false, repository_mesh("samples", "spot-6k.ply"), 10, "exact");
}

TEST(FillMpi, ThreeRanksOversubscribedMatchOneProcess) {
  expect_band_file_matches(3, true, repository_mesh("tests/data/reference", "knight-1k.ply"), 16, "spectrum");
  expect_band_file_matches(3, true, repository_mesh("tests/data/reference", "knight-1k.ply"), 8, "exact");
}

TEST(FillMpi, ServerServesTheFilledBandsFromDisk) {
  // mpirun -np 2 chihat-fill into a cache directory, then the real chihat-server on it: every
  // band comes from disk (no computation, neither for the request nor for the server's start-up
  // precomputation of the same bands), equal to one process's exact bands.
  const fs::path mesh = repository_mesh("samples", "spot-6k.ply");
  const Loaded m = load(mesh);
  const int B = 16;
  test::TempDir dir;
  const fs::path models = dir.path() / "models", cache = dir.path() / "cache";
  fs::create_directories(models);
  fs::copy_file(mesh, models / "spot-6k.ply");
  const FillRun run = run_fill({mesh.string(), "--to", std::to_string(B), "--cache-dir", cache.string()}, 2);
  ASSERT_EQ(run.code, 0) << run.output;
  std::size_t files = 0;
  for (const auto& entry : fs::directory_iterator(cache)) files += entry.path().extension() == ".chb" ? 1 : 0;
  EXPECT_EQ(files, static_cast<std::size_t>(B + 1));

  test::ChildProcess server(test::command_line(CHIHAT_SERVER_PATH, {"--models", models.string(), "--cache-dir",
                                                                    cache.string(), "--precompute-bands",
                                                                    std::to_string(B), "--port", "0", "--listen",
                                                                    "127.0.0.1", "--log-level", "warn"}));
  const std::uint16_t port = server.wait_listening();
  ASSERT_NE(port, 0) << "chihat-server did not print its listening line";
  const auto answer = test::http_request(port, test::http::verb::get,
                                         "/v1/models/spot-6k/bands?from=0&to=" + std::to_string(B) +
                                             "&encoding=float64&format=json");
  ASSERT_EQ(answer.status(), 200u) << answer.response.body();
  const auto served = served_bands(answer.response.body());
  const double err = max_difference(served, exact_bands(m, B), m.solid.report.volume, m.frame.period());
  EXPECT_LE(err, 1e-12);
  const std::string metrics = test::http_request(port, test::http::verb::get, "/metrics").response.body();
  EXPECT_GE(test::metric(metrics, "chihat_cache_disk_hits_total").value_or(-1), B + 1) << metrics;
  EXPECT_EQ(test::metric(metrics, "chihat_cache_misses_total").value_or(-1), 0) << metrics;
  EXPECT_EQ(server.terminate(), 0);
}

TEST(FillMpi, KeyedOutputIsServedByAServerWithTheSameKey) {
  // chihat-fill --band-key-file (one process: the key is read by every rank alike), then
  // chihat-server with that key serves every band from disk; a server with another key refuses
  // every file (MAC mismatch) and recomputes. A key file open to others stops chihat-fill.
  const fs::path mesh = repository_mesh("tests/data/reference", "knight-1k.ply");
  const int B = 8;
  test::TempDir dir;
  const fs::path models = dir.path() / "models", cache = dir.path() / "cache";
  fs::create_directories(models);
  fs::copy_file(mesh, models / "knight-1k.ply");
  auto key_file = [&](const char* name, char fill, fs::perms mode) {
    const fs::path path = dir.path() / name;
    std::ofstream(path, std::ios::binary) << std::string(32, fill);
    fs::permissions(path, mode);
    return path.string();
  };
  const auto owner_only = fs::perms::owner_read | fs::perms::owner_write;
  const std::string key = key_file("band.key", 'k', owner_only), other = key_file("other.key", 'o', owner_only);
  const FillRun open = run_fill({mesh.string(), "--to", "2", "--cache-dir", cache.string(), "--band-key-file",
                                 key_file("open.key", 'k', owner_only | fs::perms::group_read)},
                                0);
  EXPECT_EQ(open.code, 1) << open.output;
  EXPECT_NE(open.output.find("mode 0640: readable or writable by group or others"), std::string::npos) << open.output;
  const FillRun run = run_fill({mesh.string(), "--to", std::to_string(B), "--cache-dir", cache.string(),
                                "--band-key-file", key},
                               0);
  ASSERT_EQ(run.code, 0) << run.output;
  auto serve = [&](const std::string& with_key) {
    test::ChildProcess server(test::command_line(
        CHIHAT_SERVER_PATH, {"--models", models.string(), "--cache-dir", cache.string(), "--band-key-file", with_key,
                             "--precompute-bands", "-1", "--no-calibrate", "--port", "0", "--listen", "127.0.0.1",
                             "--log-level", "error"}));
    const std::uint16_t port = server.wait_listening();
    EXPECT_NE(port, 0) << "chihat-server did not print its listening line";
    const auto answer = test::http_request(port, test::http::verb::get,
                                           "/v1/models/knight-1k/bands?from=0&to=" + std::to_string(B));
    EXPECT_EQ(answer.status(), 200u) << answer.response.body();
    const std::string metrics = test::http_request(port, test::http::verb::get, "/metrics").response.body();
    EXPECT_EQ(server.terminate(), 0);
    return std::pair(test::metric(metrics, "chihat_cache_misses_total").value_or(-1),
                     test::metric(metrics, "chihat_cache_corrupt_files_total").value_or(-1));
  };
  EXPECT_EQ(serve(key), std::pair(0.0, 0.0)) << "every band from chihat-fill's files";
  EXPECT_EQ(serve(other), std::pair(B + 1.0, B + 1.0))
      << "another key: every file refused (band 0 by the start-up probe, the others by the request), every band "
         "recomputed";
}

#ifdef CHIHAT_FILL_HAS_REDIS
TEST(FillMpi, RedisOutputIsServedByAReplicaWithoutComputing) {
  // chihat-fill --redis (one process, no mpirun: the Redis write is the same on every rank) into
  // a real redis-server, then a chihat-server replica on it without a cache directory: every
  // band comes from the shared store (issue 19, the last item; docs/scaling.md).
  if (!test::RedisServer::available()) GTEST_SKIP() << "redis-server is not installed (scripts/setup installs it)";
  const fs::path mesh = repository_mesh("tests/data/reference", "knight-1k.ply");
  const Loaded m = load(mesh);
  const int B = 10;
  test::TempDir dir;
  test::RedisServer redis(dir.path());
  ASSERT_TRUE(redis.start());
  const fs::path models = dir.path() / "models";
  fs::create_directories(models);
  fs::copy_file(mesh, models / "knight-1k.ply");
  const FillRun run = run_fill({mesh.string(), "--to", std::to_string(B), "--redis", redis.url()}, 0);
  ASSERT_EQ(run.code, 0) << run.output;
  EXPECT_NE(run.output.find("wrote bands 0.." + std::to_string(B) + " to " + redis.url()), std::string::npos)
      << run.output;

  test::ChildProcess server(test::command_line(CHIHAT_SERVER_PATH, {"--models", models.string(), "--redis", redis.url(),
                                                                    "--precompute-bands", "-1", "--no-calibrate",
                                                                    "--port", "0", "--log-level", "warn"}));
  const std::uint16_t port = server.wait_listening();
  ASSERT_NE(port, 0);
  const auto answer = test::http_request(port, test::http::verb::get,
                                         "/v1/models/knight-1k/bands?from=0&to=" + std::to_string(B) +
                                             "&encoding=float64&format=json");
  ASSERT_EQ(answer.status(), 200u) << answer.response.body();
  const auto served = served_bands(answer.response.body());
  EXPECT_LE(max_difference(served, exact_bands(m, B), m.solid.report.volume, m.frame.period()), 1e-12);
  const std::string metrics = test::http_request(port, test::http::verb::get, "/metrics").response.body();
  EXPECT_EQ(test::metric(metrics, "chihat_cache_computed_coefficients_total").value_or(-1), 0) << metrics;
  EXPECT_EQ(test::metric(metrics, "chihat_cache_shared_hits_total").value_or(-1), B + 1) << metrics;

  // Redis gone before the computation: refused at the inputs, nothing computed.
  redis.stop();
  const FillRun refused = run_fill({mesh.string(), "--to", "2", "--redis", redis.url()}, 0);
  EXPECT_NE(refused.code, 0);
  EXPECT_NE(refused.output.find("cannot connect"), std::string::npos) << refused.output;
  EXPECT_EQ(server.terminate(), 0);
}
#endif

// The pids of the processes whose parent is `parent` and whose command name is `name`.
std::vector<pid_t> children_named(pid_t parent, const std::string& name) {
  std::vector<pid_t> out;
  for (const auto& entry : fs::directory_iterator("/proc")) {
    const std::string pid = entry.path().filename().string();
    if (pid.find_first_not_of("0123456789") != std::string::npos) continue;
    std::ifstream stat(entry.path() / "stat");
    std::string line;
    if (!std::getline(stat, line)) continue;
    // "pid (comm) state ppid ...": comm may hold spaces, so split at the last ')'.
    const auto open = line.find('('), close = line.rfind(')');
    if (open == std::string::npos || close == std::string::npos) continue;
    std::istringstream rest(line.substr(close + 2));
    char state = 0;
    long ppid = 0;
    rest >> state >> ppid;
    if (ppid == parent && line.substr(open + 1, close - open - 1) == name) out.push_back(std::stoi(pid));
  }
  return out;
}

TEST(FillMpi, ARankKilledDuringTheComputationFailsTheJobAndWritesNothing) {
  test::TempDir dir;
  const fs::path cache = dir.path() / "cache";
  test::SpawnOptions options;
  options.stderr_on_stdout = true;
  test::ChildProcess job({CHIHAT_MPIEXEC, "-np", "2", CHIHAT_FILL_PATH,
                          repository_mesh("samples", "bob-11k.ply").string(), "--to", "64", "--engine", "spectrum",
                          "--cache-dir", cache.string()},
                         options);
  ASSERT_TRUE(job.running());
  // The engine line comes after the inputs were checked, before the partial bands are computed.
  bool computing = false;
  while (auto line = job.read_line(std::chrono::seconds(60))) {
    if (line->find("engine: spectrum") != std::string::npos) {
      computing = true;
      break;
    }
  }
  ASSERT_TRUE(computing) << job.output();
  std::vector<pid_t> ranks = children_named(job.pid(), "chihat-fill");
  ASSERT_EQ(ranks.size(), 2u) << job.output();
  ::kill(ranks[1], SIGKILL);
  const int code = job.collect_until_exit(std::chrono::seconds(60));
  EXPECT_NE(code, 0) << job.output();
  EXPECT_NE(job.output().find("signal 9"), std::string::npos) << job.output();
  std::size_t bands = 0;
  for (const auto& entry : fs::directory_iterator(cache)) bands += entry.path().extension() == ".chb" ? 1 : 0;
  EXPECT_EQ(bands, 0u) << "a band was written although a rank died before the reduction";
}

TEST(FillMpi, ClearErrorsAloneAndUnderMpirun) {
  test::TempDir dir;
  const std::string mesh = repository_mesh("samples", "spot-6k.ply").string();
  const std::string cache = (dir.path() / "cache").string();
  struct Case {
    std::vector<std::string> args;
    int code;
    std::string says;
  };
  // A regular file where a directory is needed makes the cache directory unusable even for root.
  const fs::path file = dir.path() / "a-file";
  std::ofstream(file) << "x";
  const std::vector<Case> cases = {
      {{(dir.path() / "missing.ply").string(), "--to", "4", "--cache-dir", cache}, 1, "missing.ply"},
      {{repository_mesh("tests/data/bad", "open-box.off").string(), "--to", "4", "--cache-dir", cache}, 1,
       "open-box.off"},
      {{mesh, "--to", "9999", "--cache-dir", cache}, 2, "--to"},
      {{mesh, "--to", "4"}, 2, "--cache-dir, --redis or -o"},
      {{mesh, "--to", "4", "--cache-dir", (file / "cache").string()}, 1, "cannot create the cache directory"},
  };
  for (int ranks : {0, 2}) {
    for (const Case& c : cases) {
      const FillRun run = run_fill(c.args, ranks);
      EXPECT_EQ(run.code, c.code) << run.output;
      EXPECT_NE(run.output.find(c.says), std::string::npos) << run.output;
    }
  }
  const FillRun help = run_fill({"--help"}, 0);
  EXPECT_EQ(help.code, 0);
  EXPECT_NE(help.output.find("--cache-dir"), std::string::npos) << help.output;
  EXPECT_NE(help.output.find("--redis"), std::string::npos) << help.output;
}

}  // namespace
}  // namespace chihat
