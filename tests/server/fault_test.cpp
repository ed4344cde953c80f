// Faults against a real chihat-server process (issue 8, "Faults"):
//  * KillTest: SIGKILL at random moments while the server streams bands and writes cache files,
//    restart on the same cache directory, many times; between runs some band files are removed
//    (so there is always writing to interrupt) and some damaged (truncated, bit-flipped, emptied,
//    extended, swapped for another band's file). Every band any run serves must equal the
//    library's value to the cache's stated bound (float64 on the wire adds no error), every
//    damaged file must be reported by the server as damaged, and the server must start every time.
//  * DiskFull*: the cache directory fills up (a small tmpfs when this process may mount one, else
//    RLIMIT_FSIZE on the server with SIGXFSZ ignored): the server keeps serving correct bands from
//    memory, logs the condition once, reports it on /metrics, and writes again once space returns.
//
//  * BandKey: --band-key-file. Band files written carry an HMAC; forged ones (plausible values,
//    SHA-1 recomputed, MAC missing, wrong or stale) are reported, recomputed and never served;
//    key files that are missing, short or open to others stop the server with a precise error.
//  * ModelsDirectory: --models meshes that fail the solid check are skipped (or, with
//    --allow-overlaps, served with a warning); the others are served.
//
// CHIHAT_FAULT_KILLS=N sets the number of kills (default 40, about 30 s here); the long runs of
// docs/RELIABILITY.md use a few hundred.
#include <gtest/gtest.h>

#include <signal.h>
#include <sys/mount.h>
#include <sys/resource.h>
#include <sys/stat.h>
#include <unistd.h>

#include <chrono>
#include <complex>
#include <cstdio>
#include <cstdlib>
#include <filesystem>
#include <cstring>
#include <fstream>
#include <functional>
#include <map>
#include <optional>
#include <random>
#include <set>
#include <sstream>
#include <string>
#include <thread>
#include <vector>

#include <boost/asio/io_context.hpp>
#include <boost/asio/ip/tcp.hpp>
#include <boost/beast/core.hpp>
#include <boost/beast/http.hpp>
#include <boost/beast/websocket.hpp>
#include <nlohmann/json.hpp>

#include "chihat/bands/band_codec.hpp"
#include "chihat/bands/band_file.hpp"
#include "chihat/base/byte_io.hpp"
#include "chihat/base/hmac.hpp"
#include "chihat/base/sha1.hpp"
#include "chihat/mesh/mesh_io.hpp"
#include "chihat/store/coefficient_cache.hpp"
#include "chihat/v1/chihat.pb.h"
#include "core/catalog.hpp"
#include "chihat/wire/wire.hpp"
#include "net_test_client.hpp"
#include "support/child_process.hpp"
#include "support/metrics_text.hpp"
#include "support/temp_dir.hpp"
#include "support/test_support.hpp"

namespace chihat::server {
namespace {

using namespace test::net_test_names;
namespace fs = std::filesystem;

constexpr int kMaxBand = 14;
const std::vector<std::string> kModels = {"icosphere2", "knight-1k", "torus-32x16"};

// The body of GET target ("" when the request fails).
std::string http_get(std::uint16_t port, const std::string& target) {
  return http_request(port, http::verb::get, target).response.body();
}

using chihat::test::metric;

std::string read_text(const fs::path& path) {
  std::ifstream in(path, std::ios::binary);
  return std::string((std::istreambuf_iterator<char>(in)), std::istreambuf_iterator<char>());
}

std::size_t count_lines_with(const std::string& text, const std::string& needle) {
  std::size_t n = 0;
  std::istringstream in(text);
  for (std::string line; std::getline(in, line);) n += line.find(needle) != std::string::npos;
  return n;
}

// A chihat-server child on the fault tests' settings, stderr appended to `log`.
class ServerProcess : public chihat::test::ChildProcess {
 public:
  ServerProcess(const fs::path& models, const fs::path& cache, const fs::path& log, std::vector<std::string> extra = {})
      : ChildProcess(chihat::test::command_line(CHIHAT_SERVER_PATH, arguments(models, cache, std::move(extra))),
                     log_to(log)) {}

 private:
  static chihat::test::SpawnOptions log_to(const fs::path& log) {
    chihat::test::SpawnOptions options;
    options.stderr_log = log;
    return options;
  }
  static std::vector<std::string> arguments(const fs::path& models, const fs::path& cache, std::vector<std::string> extra) {
    std::vector<std::string> args = {"--models",   models.string(), "--cache-dir",        cache.string(),
                                     "--port",     "0",             "--log-level",        "warn",
                                     "--workers",  "2",             "--max-band",         std::to_string(kMaxBand),
                                     "--rate-limit", "0",           "--shutdown-timeout", "2",
                                     // The scenarios count the band files the streams write,
                                     // and restart the server hundreds of times: no start-up
                                     // work that is not theirs (calibration: ~0.3 s, 2 s under ASan).
                                     "--precompute-bands", "-1", "--no-calibrate"};
    args.insert(args.end(), extra.begin(), extra.end());
    return args;
  }
};

// The library's values: the models exactly as the server loads them (same catalog code, same
// frames), every band from the exact engine at rounding level (an in-process memory-only cache
// with full-spectrum fills off). The server may fill bands from the SpectrumEngine instead
// (coefficient_cache.hpp), within spectrum_tolerance·V/L³ = 1e-12·c_0 of these: that is the
// bound served values are held to, float64 carrying them exactly. Damage below that bound is the
// checksum's job, checked separately (every damaged file must be reported).
constexpr double kTolerance = 1e-12;
struct Expected {
  std::map<std::string, std::vector<std::vector<std::complex<double>>>> bands;  // model -> band -> values
  std::map<std::string, ModelSource> sources;
};

void library_values(const fs::path& models, Expected& e) {
  CacheOptions options;
  options.planner.spectrum_tolerance = 0;
  CoefficientCache cache(options);
  auto load = load_model_directory(models, MeshLimits{}, cache, kMaxBand);
  EXPECT_EQ(load.models.size(), kModels.size());
  for (const auto& model : load.models) {
    auto bands = cache.bands(model->source, 0, kMaxBand);
    ASSERT_TRUE(bands.ok()) << bands.error().message;
    for (const BandPtr& band : *bands) e.bands[model->id].push_back(band->values);
    e.sources.emplace(model->id, model->source);
  }
}

using chihat::test::TempDir;

fs::path make_models(const TempDir& dir) {
  const fs::path models = dir.path() / "models";
  fs::create_directories(models);
  for (const std::string& m : kModels) {
    for (const char* ext : {".ply", ".off"}) {
      const fs::path src = chihat::test::data_dir() / "reference" / (m + ext);
      if (fs::exists(src)) fs::copy_file(src, models / (m + ext));
    }
  }
  return models;
}

using test::stream_request;

struct StreamCheck {
  int bands = 0;       // bands received and compared
  int mismatches = 0;  // bands that differ from the library (must stay 0)
  int ended = 0;       // streams that ended with EndOfStream
  double worst = 0;    // largest |served - library| / c_0 over the bands
  std::string problem;
};

// Opens one stream per model (0..kMaxBand, float64) on one connection and compares every band
// that arrives with the library (to kTolerance). `stop_after` >= 0: returns after that many bands (the
// caller kills the server there).
StreamCheck stream_and_compare(std::uint16_t port, const Expected& expected, const std::vector<std::string>& models,
                               int stop_after = -1) {
  StreamCheck check;
  WsClient client(port);
  if (!client.open()) {
    check.problem = "connect: " + client.handshake_error.message();
    return check;
  }
  std::uint32_t id = 1;
  std::map<std::uint32_t, std::string> model_of;
  for (const std::string& m : models) {
    model_of[id] = m;
    if (client.send(stream_request(id++, m, 0, kMaxBand))) {
      check.problem = "send: " + client.last_error.message();
      return check;
    }
  }
  while (check.ended < static_cast<int>(models.size())) {
    if (stop_after >= 0 && check.bands >= stop_after) return check;
    auto message = client.receive(30s);
    if (!message) {
      check.problem = "receive: " + client.last_error.message();
      return check;
    }
    if (message->has_error()) {
      check.problem = "server error: " + message->error().message();
      return check;
    }
    if (message->has_end_of_stream()) ++check.ended;
    if (!message->has_band()) continue;
    const v1::Band& band = message->band();
    const auto it = model_of.find(band.stream_id());
    if (it == model_of.end() || band.band() > static_cast<std::uint32_t>(kMaxBand)) {
      check.problem = "band of an unknown stream or beyond the range";
      return check;
    }
    auto values = decode_band(band.payload(), BandEncoding::kFloat64, static_cast<int>(band.band()));
    ++check.bands;
    const auto& want = expected.bands.at(it->second)[band.band()];
    const double c0 = std::abs(expected.bands.at(it->second)[0][0]);
    double worst = 0;
    for (std::size_t j = 0; values && j < want.size() && j < values->size(); ++j) {
      worst = std::max(worst, std::abs((*values)[j] - want[j]) / c0);
    }
    check.worst = std::max(check.worst, worst);
    if (!values || values->size() != want.size() || !(worst <= kTolerance)) {
      ++check.mismatches;
      ADD_FAILURE() << it->second << " band " << band.band() << " differs from the library"
                    << (values ? " by " + std::to_string(worst) + " c_0" : ": " + values.error().message);
    }
  }
  return check;
}

// Damages a band file in one of several ways a crash, a bad disk or an operator could; returns
// what was done (for failure messages).
std::string damage(const fs::path& file, const fs::path& other_band_file, std::mt19937_64& rng) {
  std::string bytes = read_text(file);
  const int kind = static_cast<int>(rng() % 5);
  std::string what;
  switch (kind) {
    case 0:
      bytes.resize(rng() % std::max<std::size_t>(bytes.size(), 1));
      what = "truncated to " + std::to_string(bytes.size());
      break;
    case 1: {
      const std::size_t at = rng() % bytes.size();
      bytes[at] = static_cast<char>(bytes[at] ^ (1u << (rng() % 8)));
      what = "bit flipped at " + std::to_string(at);
      break;
    }
    case 2:
      bytes.clear();
      what = "emptied";
      break;
    case 3:
      bytes += std::string(1 + rng() % 64, '\x5a');
      what = "extended";
      break;
    default:
      if (other_band_file.empty()) {
        bytes[bytes.size() / 2] = static_cast<char>(~bytes[bytes.size() / 2]);
        what = "byte inverted";
      } else {
        bytes = read_text(other_band_file);
        what = "replaced by " + other_band_file.filename().string();
      }
  }
  std::ofstream(file, std::ios::binary | std::ios::trunc) << bytes;
  return what;
}

int env_int(const char* name, int fallback) {
  const char* v = std::getenv(name);
  return v && *v ? std::atoi(v) : fallback;
}

TEST(Faults, KillDuringCacheWritesThenRestart) {
  const int kills = env_int("CHIHAT_FAULT_KILLS", 40);
  TempDir dir("chihat-fault-kill-");
  const fs::path models = make_models(dir);
  const fs::path cache = dir.path() / "cache";
  fs::create_directories(cache);
  Expected expected;
  library_values(models, expected);
  ASSERT_EQ(expected.bands.size(), kModels.size());
  const int total_bands = static_cast<int>(kModels.size()) * (kMaxBand + 1);
  std::mt19937_64 rng(env_int("CHIHAT_FAULT_SEED", 20261212));

  // An abandoned temporary of a writer that died long ago must be removed at startup; a fresh
  // one (possibly another live process's) left alone and never served.
  const fs::path old_temp = cache / (".deadbeef-3.chb.1-00000000-1.tmp");
  std::ofstream(old_temp) << "half a band";
  const auto hour_ago = fs::file_time_type::clock::now() - 1h;
  fs::last_write_time(old_temp, hour_ago);

  std::map<std::string, std::string> damaged_outstanding;  // damaged by us, not yet reported: name -> how
  std::set<std::string> ever_damaged;
  std::set<std::string> temps_seen;
  int planted = 0, detected = 0, kills_with_temp = 0, served = 0, removed = 0, max_temps = 0;
  double longest_start_ms = 0, worst = 0;
  const auto started = Clock::now();
  for (int cycle = 0; cycle <= kills; ++cycle) {
    const bool last = cycle == kills;
    // Remove some band files so the next run writes again, and damage one now and then.
    std::vector<fs::path> files;
    for (const auto& entry : fs::directory_iterator(cache)) {
      const std::string name = entry.path().filename().string();
      if (name.ends_with(".chb") && !damaged_outstanding.contains(name)) files.push_back(entry.path());
    }
    std::sort(files.begin(), files.end());
    if (!last && !files.empty() && rng() % 2 == 0) {
      const fs::path victim = files[rng() % files.size()];
      const fs::path other = files[rng() % files.size()];
      const std::string how = damage(victim, other == victim ? fs::path() : other, rng);
      damaged_outstanding[victim.filename().string()] = how;
      ever_damaged.insert(victim.filename().string());
      ++planted;
    }
    for (const fs::path& f : files) {
      if (!damaged_outstanding.contains(f.filename().string()) && rng() % 100 < 35) {
        fs::remove(f);
        ++removed;
      }
    }
    const fs::path log = dir.path() / ("server-" + std::to_string(cycle) + ".log");
    const auto t0 = Clock::now();
    ServerProcess server(models, cache, log);
    const std::uint16_t port = server.wait_listening();
    ASSERT_NE(port, 0) << "run " << cycle << ": the server did not start:\n" << read_text(log);
    longest_start_ms = std::max(longest_start_ms, std::chrono::duration<double, std::milli>(Clock::now() - t0).count());
    if (cycle == 0) {
      EXPECT_FALSE(fs::exists(old_temp)) << "stale temporary not removed at startup";
    }

    if (last) {
      const StreamCheck check = stream_and_compare(port, expected, kModels);
      EXPECT_EQ(check.problem, "");
      EXPECT_EQ(check.bands, total_bands);
      EXPECT_EQ(check.ended, static_cast<int>(kModels.size()));
      served += check.bands;
      worst = std::max(worst, check.worst);
      const std::string metrics = http_get(port, "/metrics");
      EXPECT_EQ(metric(metrics, "chihat_cache_disk_write_failures_total"), 0.0);
      EXPECT_EQ(server.terminate(), 0);
    } else {
      // Kill after a random number of bands (sometimes before the first, sometimes after the
      // last), a random fraction of a band later: writes follow each band, so this lands in
      // the write/fsync/rename sequence again and again.
      const int stop_after = static_cast<int>(rng() % static_cast<std::uint64_t>(total_bands + 4));
      const StreamCheck check = stream_and_compare(port, expected, kModels, stop_after);
      EXPECT_EQ(check.problem, "") << "run " << cycle;
      served += check.bands;
      worst = std::max(worst, check.worst);
      std::this_thread::sleep_for(std::chrono::microseconds(rng() % 3000));
      server.kill9();
      // Temporaries stay until they are 10 minutes old (another live process may own a young
      // one): a new one means this kill landed between create and rename.
      int temps = 0, fresh = 0;
      for (const auto& entry : fs::directory_iterator(cache)) {
        if (entry.path().extension() != ".tmp") continue;
        ++temps;
        fresh += temps_seen.insert(entry.path().filename().string()).second;
      }
      kills_with_temp += fresh > 0;
      max_temps = std::max(max_temps, temps);
    }
    // Every damaged file the server met is reported with its name, and counts as detected. A
    // damaged file we never touched would mean a kill left a torn file under a final name. (A
    // file reported just before a kill may be met again: the report precedes the unlink.)
    const std::string text = read_text(log);
    std::istringstream lines(text);
    for (std::string line; std::getline(lines, line);) {
      if (line.find("damaged file") == std::string::npos) continue;
      const auto slash = line.find(cache.string() + "/");
      const auto colon = slash == std::string::npos ? slash : line.find(':', slash + cache.string().size());
      ASSERT_NE(colon, std::string::npos) << line;
      const std::string name = line.substr(slash + cache.string().size() + 1, colon - slash - cache.string().size() - 1);
      EXPECT_TRUE(ever_damaged.contains(name)) << "run " << cycle << ": " << line;
      if (damaged_outstanding.erase(name) > 0) ++detected;
    }
  }
  for (const auto& [name, how] : damaged_outstanding) ADD_FAILURE() << name << " (" << how << ") never reported";
  EXPECT_EQ(detected, planted);

  // What is left on disk is whole: an independent cache over the directory finds no damaged file
  // and every band it finds equals the library's.
  std::vector<std::string> problems;
  CacheOptions options;
  options.disk_directory = cache;
  options.diagnostics = [&](std::string_view line) { problems.emplace_back(line); };
  CoefficientCache reader(options);
  int on_disk = 0;
  for (const auto& [id, source] : expected.sources) {
    for (int b = 0; b <= kMaxBand; ++b) {
      if (BandPtr found = reader.find(model_key(source), b)) {
        ++on_disk;
        const auto& want = expected.bands.at(id)[static_cast<std::size_t>(b)];
        ASSERT_EQ(found->values.size(), want.size());
        for (std::size_t j = 0; j < want.size(); ++j) {
          ASSERT_LE(std::abs(found->values[j] - want[j]), kTolerance * std::abs(expected.bands.at(id)[0][0]))
              << id << " band " << b << " #" << j;
        }
      }
    }
  }
  EXPECT_EQ(reader.stats().corrupt_files, 0u);
  EXPECT_TRUE(problems.empty()) << problems.front();
  EXPECT_EQ(on_disk, total_bands);  // the final full run wrote every band
  const double seconds = std::chrono::duration<double>(Clock::now() - started).count();
  std::printf("fault kill: %d SIGKILLs survived (%d left a new temporary: killed mid-write; %d temporaries at most), "
              "%d restarts, %d band files removed, %d damaged files planted, %d detected and recomputed, "
              "%d bands served, all within %.1e c_0 of the library, longest start %.0f ms, %.1f s\n",
              kills, kills_with_temp, max_temps, kills + 1, removed, planted, detected, served, worst,
              longest_start_ms, seconds);
  RecordProperty("kills", kills);
  RecordProperty("kills_mid_write", kills_with_temp);
  RecordProperty("damaged_detected", detected);
}

// Disk full: the first models are streamed while the cache directory cannot take their files
// (`fill`), the last one after `make_room`. Every band must be served and correct throughout,
// the condition logged once and shown on /metrics, and writing must resume with space.
void disk_full_scenario(const char* mode, const std::function<void(pid_t)>& fill, const std::function<void(pid_t)>& make_room,
                        const TempDir& dir, const fs::path& cache) {
  const fs::path models = make_models(dir);
  const fs::path log = dir.path() / "server.log";
  Expected expected;
  library_values(models, expected);
  const std::vector<std::string> while_full(kModels.begin(), kModels.end() - 1);
  const std::vector<std::string> after(kModels.end() - 1, kModels.end());
  const int bands_full = static_cast<int>(while_full.size()) * (kMaxBand + 1);

  ServerProcess server(models, cache, log);
  const std::uint16_t port = server.wait_listening();
  ASSERT_NE(port, 0) << read_text(log);
  fill(server.pid());

  StreamCheck check = stream_and_compare(port, expected, while_full);
  EXPECT_EQ(check.problem, "");
  EXPECT_EQ(check.bands, bands_full);
  std::string metrics = http_get(port, "/metrics");
  const double failures = metric(metrics, "chihat_cache_disk_write_failures_total").value_or(-1);
  const double written_while_full = metric(metrics, "chihat_cache_disk_writes_total").value_or(-1);
  EXPECT_GE(failures, 3) << mode << ": expected several writes to fail";
  EXPECT_EQ(metric(metrics, "chihat_cache_disk_write_failing"), 1.0);
  EXPECT_EQ(metric(metrics, "chihat_cache_corrupt_files_total"), 0.0);
  EXPECT_EQ(http_get(port, "/healthz"), R"({"status":"ok"})");
  std::string text = read_text(log);
  EXPECT_EQ(count_lines_with(text, "band not persisted"), 1u) << mode << ": logged once, not per band:\n" << text;
  for (const auto& entry : fs::directory_iterator(cache)) {
    EXPECT_NE(entry.path().extension(), ".tmp") << "a failed write left " << entry.path();
  }

  // Still full: the same bands again, from memory, correct, and no new log line.
  check = stream_and_compare(port, expected, while_full);
  EXPECT_EQ(check.problem, "");
  metrics = http_get(port, "/metrics");
  EXPECT_GE(metric(metrics, "chihat_cache_memory_hits_total").value_or(0), bands_full);
  EXPECT_EQ(count_lines_with(read_text(log), "band not persisted"), 1u);

  // Space returns: the next bands computed are written, and the server says so once.
  make_room(server.pid());
  check = stream_and_compare(port, expected, after);
  EXPECT_EQ(check.problem, "");
  EXPECT_EQ(check.bands, kMaxBand + 1);
  metrics = http_get(port, "/metrics");
  EXPECT_EQ(metric(metrics, "chihat_cache_disk_write_failing"), 0.0);
  const double written_after = metric(metrics, "chihat_cache_disk_writes_total").value_or(0) - written_while_full;
  EXPECT_EQ(written_after, kMaxBand + 1) << mode << ": writing resumed";
  EXPECT_EQ(server.terminate(), 0);
  text = read_text(log);
  EXPECT_EQ(count_lines_with(text, "band files are written again"), 1u) << text;

  // Restarted on the same directory: what was written is read back whole, the rest recomputed.
  ServerProcess again(models, cache, log);
  const std::uint16_t port2 = again.wait_listening();
  ASSERT_NE(port2, 0) << read_text(log);
  check = stream_and_compare(port2, expected, kModels);
  EXPECT_EQ(check.problem, "");
  EXPECT_EQ(check.bands, static_cast<int>(kModels.size()) * (kMaxBand + 1));
  metrics = http_get(port2, "/metrics");
  EXPECT_EQ(metric(metrics, "chihat_cache_corrupt_files_total"), 0.0) << "a failed write left a damaged file";
  EXPECT_EQ(metric(metrics, "chihat_cache_disk_write_failures_total"), 0.0);
  const double hits = metric(metrics, "chihat_cache_disk_hits_total").value_or(0);
  EXPECT_GE(hits, written_while_full + written_after);
  EXPECT_EQ(again.terminate(), 0);
  std::printf("disk full (%s): %d bands served correctly (within 1e-12 c_0) while full, %.0f files written before it filled, "
              "%.0f writes failed, 1 log line; after space returned %.0f written; after a restart %.0f read back\n",
              mode, 2 * bands_full, written_while_full, failures, written_after, hits);
}

TEST(Faults, DiskFullTmpfs) {
  TempDir dir("chihat-fault-tmpfs-");
  const fs::path cache = dir.path() / "cache";
  fs::create_directories(cache);
  // 48 KiB: a few low bands fit, the rest of two models' 0..14 (about 190 KB) does not.
  if (::mount("tmpfs", cache.c_str(), "tmpfs", 0, "size=48k") != 0) {
    GTEST_SKIP() << "cannot mount a tmpfs here (" << std::strerror(errno)
                 << "); DiskWriteFailsRlimit covers the write failures";
  }
  struct Unmount {
    fs::path path;
    ~Unmount() { ::umount2(path.c_str(), MNT_DETACH); }
  } unmount{cache};
  disk_full_scenario(
      "tmpfs 48 KiB", [](pid_t) {},
      [&](pid_t) {
        ASSERT_EQ(::mount("tmpfs", cache.c_str(), "tmpfs", MS_REMOUNT, "size=16m"), 0) << std::strerror(errno);
      },
      dir, cache);
}

// Without mount rights: RLIMIT_FSIZE on the server makes every band file above 8 KiB fail with
// EFBIG (SIGXFSZ ignored, as the server inherits); raising it again is "space returns".
TEST(Faults, DiskWriteFailsRlimit) {
  TempDir dir("chihat-fault-fsize-");
  const fs::path cache = dir.path() / "cache";
  fs::create_directories(cache);
  struct sigaction ignore {}, previous {};
  ignore.sa_handler = SIG_IGN;
  sigaction(SIGXFSZ, &ignore, &previous);
  disk_full_scenario(
      "RLIMIT_FSIZE 8 KiB",
      [](pid_t pid) {
        rlimit limit{};
        ASSERT_EQ(prlimit(pid, RLIMIT_FSIZE, nullptr, &limit), 0);
        limit.rlim_cur = 8192;
        ASSERT_EQ(prlimit(pid, RLIMIT_FSIZE, &limit, nullptr), 0) << std::strerror(errno);
      },
      [](pid_t pid) {
        rlimit limit{};
        ASSERT_EQ(prlimit(pid, RLIMIT_FSIZE, nullptr, &limit), 0);
        limit.rlim_cur = limit.rlim_max;
        ASSERT_EQ(prlimit(pid, RLIMIT_FSIZE, &limit, nullptr), 0) << std::strerror(errno);
      },
      dir, cache);
  sigaction(SIGXFSZ, &previous, nullptr);
}

// A secret key file of `bytes` bytes (random unless `fill` is given) with permissions `mode`.
fs::path write_key_file(const fs::path& path, std::size_t bytes, fs::perms mode, int fill = -1) {
  std::string key(bytes, '\0');
  std::random_device entropy;
  for (char& c : key) c = static_cast<char>(fill >= 0 ? fill : static_cast<int>(entropy() & 0xff));
  std::ofstream(path, std::ios::binary) << key;
  fs::permissions(path, mode);
  return path;
}

std::uint32_t file_version(const fs::path& file) {
  const std::string bytes = read_text(file);
  return bytes.size() >= 12 ? load_le<std::uint32_t>(bytes.data() + 8) : 0;
}

void write_bytes(const fs::path& file, const std::string& bytes) {
  std::ofstream(file, std::ios::binary | std::ios::trunc) << bytes;
}

// A keyed server's band files carry an HMAC, are read back on restart, and forgeries that pass
// every other check (plausible values within the solid's bound, SHA-1 recomputed) are refused:
// a file without a MAC, one under another key, one whose values changed after the MAC.
TEST(BandKey, ForgedBandFilesAreRecomputedNeverServed) {
  TempDir dir("chihat-band-key-");
  const fs::path models = make_models(dir);
  const fs::path cache = dir.path() / "cache";
  const fs::path key_file = write_key_file(dir.path() / "band.key", 32, fs::perms::owner_read | fs::perms::owner_write);
  auto key = read_secret_key_file(key_file);
  ASSERT_TRUE(key) << key.error().message;
  Expected expected;
  library_values(models, expected);
  const int total_bands = static_cast<int>(kModels.size()) * (kMaxBand + 1);
  const std::vector<std::string> keyed = {"--band-key-file", key_file.string()};

  const fs::path log = dir.path() / "server.log";
  {
    ServerProcess server(models, cache, log, keyed);
    const std::uint16_t port = server.wait_listening();
    ASSERT_NE(port, 0) << read_text(log);
    const StreamCheck check = stream_and_compare(port, expected, kModels);
    EXPECT_EQ(check.problem, "");
    EXPECT_EQ(check.bands, total_bands);
    EXPECT_EQ(server.terminate(), 0);
  }
  int files = 0;
  for (const auto& entry : fs::directory_iterator(cache)) {
    if (entry.path().extension() != ".chb") continue;
    ++files;
    EXPECT_EQ(file_version(entry.path()), kKeyedBandFileVersion) << entry.path();
  }
  EXPECT_EQ(files, total_bands);

  // Three forgeries of knight-1k's bands, each a valid band file to a reader without the key.
  const ModelKey knight = model_key(expected.sources.at("knight-1k"));
  auto file_of = [&](int band) { return cache / (knight.digest() + "-" + std::to_string(band) + ".chb"); };
  auto contents_of = [&](int band) {
    return decode_band_file_contents(read_text(file_of(band)), file_of(band).string(), &*key);
  };
  auto view_of = [](const BandFileContents& c) {
    return BandFileView{c.frame, c.key, c.first_band, c.bands, c.encoding};
  };
  {
    // Band 3: plausible values (halved), written as an unkeyed file (version 2, SHA-1 valid).
    auto c = contents_of(3);
    ASSERT_TRUE(c) << c.error().message;
    for (auto& v : c->bands[0]) v *= 0.5;
    write_bytes(file_of(3), *encode_band_file(view_of(*c)));
    // Band 4: the true values under another key.
    const SecretKey other(std::vector<std::uint8_t>(32, 0x77));
    auto genuine = contents_of(4);
    ASSERT_TRUE(genuine) << genuine.error().message;
    write_bytes(file_of(4), *encode_band_file(view_of(*genuine), &other));
    // Band 5: keyed, one value changed after the MAC, the SHA-1 recomputed.
    std::string bytes = read_text(file_of(5));
    const std::size_t first_value = bytes.size() - kBandFileChecksumBytes - kBandFileMacBytes - 16 * band_size(5);
    const double forged = 0.5 * load_le<double>(bytes.data() + first_value);
    store_le(bytes.data() + first_value, forged);
    const Sha1Digest digest = sha1(std::as_bytes(std::span<const char>(bytes.data(), bytes.size() - 20)));
    std::memcpy(bytes.data() + bytes.size() - 20, digest.data(), digest.size());
    write_bytes(file_of(5), bytes);
    ASSERT_TRUE(decode_band_file_contents(bytes, "band 5").ok()) << "a valid file to a reader without the key";
  }
  const std::size_t lines_before = count_lines_with(read_text(log), "damaged file");
  {
    ServerProcess server(models, cache, log, keyed);
    const std::uint16_t port = server.wait_listening();
    ASSERT_NE(port, 0) << read_text(log);
    const StreamCheck check = stream_and_compare(port, expected, kModels);
    EXPECT_EQ(check.problem, "");
    EXPECT_EQ(check.bands, total_bands);
    EXPECT_EQ(check.mismatches, 0) << "a forged band was served";
    const std::string metrics = http_get(port, "/metrics");
    EXPECT_EQ(metric(metrics, "chihat_cache_corrupt_files_total"), 3.0);
    EXPECT_EQ(metric(metrics, "chihat_cache_misses_total"), 3.0) << "only the forged bands were computed";
    EXPECT_EQ(server.terminate(), 0);
  }
  const std::string text = read_text(log);
  EXPECT_EQ(count_lines_with(text, "damaged file") - lines_before, 3u) << text;
  EXPECT_EQ(count_lines_with(text, file_of(3).string() +
                                       ": damaged file (no MAC: a version 2 file, written without a band key"),
            1u)
      << text;
  for (int band : {4, 5}) {
    EXPECT_EQ(count_lines_with(text, file_of(band).string() + ": damaged file (MAC mismatch"), 1u) << text;
  }
  // Rewritten under the key, with the true values.
  for (int band : {3, 4, 5}) {
    EXPECT_EQ(file_version(file_of(band)), kKeyedBandFileVersion);
    auto rewritten = contents_of(band);
    ASSERT_TRUE(rewritten) << rewritten.error().message;
    const auto& want = expected.bands.at("knight-1k")[static_cast<std::size_t>(band)];
    const double c0 = std::abs(expected.bands.at("knight-1k")[0][0]);
    for (std::size_t j = 0; j < want.size(); ++j) {
      ASSERT_LE(std::abs(rewritten->bands.at(0)[j] - want[j]), kTolerance * c0) << band << " #" << j;
    }
  }
}

// The key file is checked before anything starts: each problem is one line naming the file, and
// exit status 2 (a usage error), as for every bad flag.
TEST(BandKey, UnusableKeyFilesStopTheServerWithAPreciseError) {
  TempDir dir("chihat-band-key-file-");
  const fs::path models = make_models(dir);
  const fs::path cache = dir.path() / "cache";
  const auto owner_only = fs::perms::owner_read | fs::perms::owner_write;
  const fs::path missing = dir.path() / "missing.key";
  const fs::path short_key = write_key_file(dir.path() / "short.key", 16, owner_only);
  const fs::path readable = write_key_file(dir.path() / "readable.key", 64, owner_only | fs::perms::group_read |
                                                                           fs::perms::others_read);
  const std::vector<std::pair<fs::path, std::string>> cases = {
      {missing, "--band-key-file " + missing.string() + ": cannot open: No such file or directory"},
      {short_key, "--band-key-file " + short_key.string() + ": 16 bytes, a key needs at least 32 random bytes"},
      {readable, "--band-key-file " + readable.string() +
                     ": mode 0644: readable or writable by group or others; a secret must be the owner's alone "
                     "(chmod 600 " + readable.string() + ")"},
  };
  for (const auto& [file, message] : cases) {
    const fs::path log = dir.path() / (file.stem().string() + ".log");
    ServerProcess server(models, cache, log, {"--band-key-file", file.string()});
    EXPECT_EQ(server.wait_listening(), 0) << file;
    EXPECT_EQ(server.wait(), 2) << file;
    EXPECT_EQ(count_lines_with(read_text(log), "chihat-server: " + message), 1u) << read_text(log);
  }
}

// --models meshes go through the solid check uploads get: a file listing the cube twice (closed,
// oriented, but bounding every point of the cube twice) is skipped with the reason, and the
// server starts with the others; --allow-overlaps serves it, with a warning.
TEST(ModelsDirectory, MeshesFailingTheSolidCheckAreSkippedUnlessAllowed) {
  TempDir dir("chihat-models-solid-");
  const fs::path models = dir.path() / "models";
  fs::create_directories(models);
  fs::copy_file(chihat::test::data_dir() / "reference" / "unit-cube.off", models / "unit-cube.off");
  TriangleMesh twice = chihat::test::make_box({0, 0, 0}, {1, 1, 1});
  const auto n = static_cast<std::uint32_t>(twice.vertices.size());
  const std::size_t t = twice.triangles.size();
  for (std::size_t i = 0; i < n; ++i) twice.vertices.push_back(twice.vertices[i]);
  for (std::size_t i = 0; i < t; ++i) {
    const Triangle tri = twice.triangles[i];
    twice.triangles.push_back({tri[0] + n, tri[1] + n, tri[2] + n});
  }
  ASSERT_TRUE(write_mesh(twice, models / "cube-twice.ply"));
  auto served_ids = [](std::uint16_t port) {
    std::vector<std::string> ids;
    const auto listing = nlohmann::json::parse(http_get(port, "/v1/models"), nullptr, false);
    if (listing.is_object() && listing.contains("models")) {
      for (const auto& m : listing["models"]) ids.push_back(m.value("id", ""));
    }
    return ids;
  };
  const fs::path cache = dir.path() / "cache";
  {
    const fs::path log = dir.path() / "checked.log";
    ServerProcess server(models, cache, log);
    const std::uint16_t port = server.wait_listening();
    ASSERT_NE(port, 0) << read_text(log);
    EXPECT_EQ(served_ids(port), std::vector<std::string>{"unit-cube"});
    EXPECT_EQ(server.terminate(), 0);
    const std::string text = read_text(log);
    EXPECT_EQ(count_lines_with(text, "skipping " + (models / "cube-twice.ply").string() + ": cube-twice.ply: "), 1u)
        << text;
    EXPECT_EQ(count_lines_with(text, "(--allow-overlaps serves it anyway)"), 1u) << text;
  }
  {
    const fs::path log = dir.path() / "allowed.log";
    ServerProcess server(models, cache, log, {"--allow-overlaps"});
    const std::uint16_t port = server.wait_listening();
    ASSERT_NE(port, 0) << read_text(log);
    EXPECT_EQ(served_ids(port), (std::vector<std::string>{"cube-twice", "unit-cube"}));
    EXPECT_EQ(server.terminate(), 0);
    const std::string text = read_text(log);
    EXPECT_EQ(count_lines_with(text, "serving " + (models / "cube-twice.ply").string() +
                                         " although it fails the solid check (--allow-overlaps): cube-twice.ply: "),
              1u)
        << text;
  }
}

}  // namespace
}  // namespace chihat::server
