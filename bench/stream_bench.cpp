// stream_bench: end to end on loopback, from connect to the first level of detail and to band 32.
//
//   stream_bench [--mesh FILE] [--bands B (32)] [--encoding float32|float64|quantized16]
//                [--server-workers N (2)] [--repeat R (3)]
//
// Starts chihat-server (CHIHAT_SERVER_PATH) on 127.0.0.1:0 over a directory holding only FILE
// (default tests/data/reference/knight-1k.ply) with a fresh cache directory, then streams bands
// 0..B with chihat::client::StreamClient and reconstructs on the LodScheduler's default
// schedule, exactly as chihat-client does (levels 4, 8, 16, 32: each built on this thread
// while the network thread keeps receiving). Rows:
//   cold         the first stream: every band is computed by the server (ExactFrameEngine);
//   warm memory  the same server again: bands from its in-memory cache (best of R);
//   warm disk    a restarted server on the same cache directory: bands read from disk (best of R,
//                restarting each time).
// Columns: time from request() (resolve + connect + handshake included) to the first band, to
// the first level of detail (band 4 reconstructed), to band B received and to level B
// reconstructed, plus bytes. Reconstruction alone (FFT, window, isosurface per level for bands
// 8..64) is bench/recon_bench, tabled in docs/reconstruction.md; not repeated here.

#include <signal.h>

#include <algorithm>
#include <chrono>
#include <cstdio>
#include <cstdlib>
#include <filesystem>
#include <mutex>
#include <optional>
#include <string>
#include <vector>

#include "bench_cli.hpp"
#include "chihat/bands/bands.hpp"
#include "chihat/client/stream_client.hpp"
#include "chihat/mesh/mesh_check.hpp"
#include "chihat/mesh/mesh_io.hpp"
#include "chihat/spectrum/spectrum_engine.hpp"
#include "chihat/recon/reconstruct.hpp"
#include "support/child_process.hpp"
#include "support/temp_dir.hpp"

namespace {

using namespace chihat;
using namespace chihat::client;
using Clock = std::chrono::steady_clock;

double since(Clock::time_point t0, Clock::time_point t) { return std::chrono::duration<double>(t - t0).count(); }

// chihat-server (CHIHAT_SERVER_PATH) over `models` with the cache in `cache`, on 127.0.0.1:0.
class Server {
 public:
  Server(std::filesystem::path models, std::filesystem::path cache, int workers, std::vector<std::string> extra = {})
      : models_(std::move(models)), cache_(std::move(cache)), workers_(workers), extra_(std::move(extra)) {}
  ~Server() { stop(); }
  // The port, or 0 when the server did not start.
  int start() {
    std::vector<std::string> args = {"--models", models_.string(), "--cache-dir", cache_.string(), "--port", "0",
                                     "--workers", std::to_string(workers_), "--rate-limit", "0", "--max-band", "64",
                                     "--log-level", "error"};
    args.insert(args.end(), extra_.begin(), extra_.end());
    if (!process_.start(chihat::test::command_line(CHIHAT_SERVER_PATH, args))) {
      return 0;
    }
    return process_.wait_listening(std::chrono::seconds(60));
  }
  // SIGTERM, then waits for the server to exit however long its shutdown takes.
  void stop() {
    process_.signal(SIGTERM);
    process_.wait();
  }

 private:
  std::filesystem::path models_, cache_;
  int workers_;
  std::vector<std::string> extra_;
  chihat::test::ChildProcess process_;
};

struct Row {
  double first_band = -1, first_level = -1, band_received = -1, level_done = -1;
  int first_level_band = -1, levels = 0;
  std::uint64_t bytes = 0;
  std::string error;
};

// A client of the server on 127.0.0.1:port that waits as long as a cold computation takes.
ClientOptions loopback(int port) {
  ClientOptions options;
  options.url = *parse_server_url("ws://127.0.0.1:" + std::to_string(port));
  options.read_timeout = std::chrono::minutes(30);
  return options;
}

Row stream_once(int port, const std::string& model, int top, BandEncoding encoding) {
  Row row;
  std::mutex m;
  Clock::time_point t0{}, first_band{}, band_top{};
  StreamClient client(loopback(port), [&](const ClientEvent& e) {
    if (e.kind != ClientEvent::Kind::kBand) return;
    std::lock_guard lock(m);
    if (first_band == Clock::time_point{}) first_band = Clock::now();
    if (e.band == top) band_top = Clock::now();
  });
  auto scheduler = *LodScheduler::create(0, top);
  t0 = Clock::now();
  if (auto gen = client.request({.model_id = model, .bands = {0, top}, .encoding = encoding, .selection = {},
                                 .max_bytes_per_second = 0});
      !gen) {
    row.error = gen.error().message;
    return row;
  }
  std::uint64_t seen = 0;
  bool did_work = false;
  for (;;) {
    StreamSnapshot s = did_work ? client.snapshot() : client.wait_for_update(seen, std::chrono::milliseconds(500));
    seen = s.version;
    did_work = false;
    if (s.state == StreamState::kFailed) {
      row.error = s.message;
      return row;
    }
    const bool finished = s.state == StreamState::kComplete;
    const auto next = scheduler.next(s.complete_band, finished);
    if (!next) {
      if (finished) break;
      continue;
    }
    did_work = true;
    auto bands = client.bands_through(*next);
    auto level = reconstruct(*bands, {.band = *next});
    if (!level) {
      row.error = level.error().message;
      return row;
    }
    scheduler.mark_done(*next);
    ++row.levels;
    if (row.first_level < 0) {
      row.first_level = since(t0, Clock::now());
      row.first_level_band = *next;
    }
    if (*next == top) row.level_done = since(t0, Clock::now());
    if (finished && scheduler.finished()) break;
  }
  const auto s = client.snapshot();
  row.bytes = s.bytes_received;
  std::lock_guard lock(m);
  row.first_band = since(t0, first_band);
  row.band_received = since(t0, band_top);
  return row;
}

Row best(const std::vector<Row>& rows) {
  Row b = rows.front();
  for (const auto& r : rows) {
    if (!r.error.empty()) return r;
    if (r.level_done < b.level_done) b = r;
  }
  return b;
}

void print(const char* name, const Row& r, int top) {
  if (!r.error.empty()) {
    std::printf("| %s | error: %s |\n", name, r.error.c_str());
    return;
  }
  std::printf("| %s | %.4f | %.4f (band %d) | %.4f | %.4f | %d | %.2f |\n", name, r.first_band, r.first_level,
              r.first_level_band, r.band_received, r.level_done, r.levels, static_cast<double>(r.bytes) / 1e6);
  (void)top;
}

// Seconds from request() until each band 0..top arrived (-1: never), for the --targets table.
struct Arrivals {
  std::vector<double> at;
  std::string error;
  double until(int b) const { return b < static_cast<int>(at.size()) ? at[static_cast<std::size_t>(b)] : -1; }
};

Arrivals arrivals(int port, const std::string& model, int top, BandEncoding encoding, const Selection& selection) {
  Arrivals out;
  out.at.assign(static_cast<std::size_t>(top + 1), -1.0);
  std::mutex m;
  Clock::time_point t0{};
  StreamClient client(loopback(port), [&](const ClientEvent& e) {
    if (e.kind != ClientEvent::Kind::kBand) return;
    std::lock_guard lock(m);
    if (e.band >= 0 && e.band <= top) out.at[static_cast<std::size_t>(e.band)] = since(t0, Clock::now());
  });
  t0 = Clock::now();
  if (auto gen = client.request({.model_id = model, .bands = {0, top}, .encoding = encoding, .selection = selection,
                                 .max_bytes_per_second = 0});
      !gen) {
    out.error = gen.error().message;
    return out;
  }
  std::uint64_t seen = 0;
  for (;;) {
    const StreamSnapshot snap = client.wait_for_update(seen, std::chrono::milliseconds(500));
    seen = snap.version;
    if (snap.state == StreamState::kFailed) {
      out.error = snap.message;
      break;
    }
    if (snap.state == StreamState::kComplete) break;
  }
  return out;
}

// The issue-16 targets on one mesh: the engine's own K = 64 time (in process, as the server's
// fills run it: FFTW_ESTIMATE, the same threads) beside a cold server's stream of the whole
// model, of the half below the bounding box's mid-x, of a nearby view (that half widened by 10 %
// of the box), and of the whole model again from memory.
int targets(const std::filesystem::path& models, const std::filesystem::path& cache, const std::string& model,
            const std::filesystem::path& mesh_file, int top, int workers, BandEncoding encoding) {
  auto loaded = read_mesh(mesh_file);
  if (!loaded) {
    std::fprintf(stderr, "stream_bench: %s\n", loaded.error().message.c_str());
    return 1;
  }
  auto solid = make_solid(std::move(*loaded), mesh_file.filename().string());
  if (!solid) {
    std::fprintf(stderr, "stream_bench: %s\n", solid.error().message.c_str());
    return 1;
  }
  const BoundingBox box = solid->report.bbox;
  const auto frame = ModelFrame::around(box);
  SpectrumOptions so;
  so.threads = workers;
  so.fft_effort = nufft::FftEffort::kEstimate;
  so.keep_fine_grids = false;
  const SpectrumEngine engine(so);
  double engine_seconds = 1e30;
  for (int r = 0; r < 2; ++r) {
    const auto t = Clock::now();
    if (!engine.coefficients(solid->mesh, *frame, top)) return 1;
    engine_seconds = std::min(engine_seconds, since(t, Clock::now()));
  }
  const auto half_to = [&](double fraction) {
    return Selection::box(box.min, {box.min.x + fraction * (box.max.x - box.min.x), box.max.y, box.max.z});
  };
  Server server(models, cache, workers, {"--precompute-bands", "-1"});
  const int port = server.start();
  if (port == 0) {
    std::fprintf(stderr, "stream_bench: chihat-server did not start\n");
    return 1;
  }
  const Arrivals whole = arrivals(port, model, top, encoding, Selection::all());
  const Arrivals half = arrivals(port, model, top, encoding, half_to(0.5));
  const Arrivals near = arrivals(port, model, 16, encoding, half_to(0.6));
  Arrivals cached;
  for (int r = 0; r < 3; ++r) {
    Arrivals a = arrivals(port, model, top, encoding, Selection::all());
    if (cached.at.empty() || a.until(top) < cached.until(top)) cached = std::move(a);
  }
  for (const Arrivals* a : {&whole, &half, &near, static_cast<const Arrivals*>(&cached)}) {
    if (!a->error.empty()) {
      std::fprintf(stderr, "stream_bench: stream failed: %s\n", a->error.c_str());
      return 1;
    }
  }
  const int mid = std::min(16, top);
  std::printf("stream_bench --targets: %s, %zu triangles, bands 0..%d, %s, %d server workers, loopback, cold "
              "server (--precompute-bands -1)\n\n",
              mesh_file.filename().c_str(), solid->mesh.triangles.size(), top, to_string(encoding), workers);
  std::printf("| measured | seconds | ratio | target |\n|---|---|---|---|\n");
  std::printf("| engine: SpectrumEngine K = %d, in process (best of 2) | %.3f | 1 | |\n", top, engine_seconds);
  std::printf("| whole model, cold: band 8 | %.3f | | <= 0.25 s |\n", whole.until(8));
  std::printf("| whole model, cold: band %d | %.3f | %.2fx engine | <= 0.4x |\n", mid, whole.until(mid),
              whole.until(mid) / engine_seconds);
  std::printf("| whole model, cold: band %d | %.3f | %.2fx engine | <= 1.3x |\n", top, whole.until(top),
              whole.until(top) / engine_seconds);
  std::printf("| half model, cold: band 12 | %.3f | %.2fx whole | <= 1.5x |\n", half.until(12),
              half.until(12) / whole.until(12));
  std::printf("| half model, cold: band %d | %.3f | %.2fx whole | <= 1.5x |\n", std::min(32, top),
              half.until(std::min(32, top)), half.until(std::min(32, top)) / whole.until(std::min(32, top)));
  std::printf("| nearby view (+10 %% of the box), bands 0..16 | %.3f | %.2fx the half's | <= 0.3x |\n", near.until(16),
              near.until(16) / half.until(16));
  std::printf("| whole model, cached (memory): bands 0..%d | %.3f | | <= 0.1 s |\n", top, cached.until(top));
  return 0;
}

}  // namespace

int main(int argc, char** argv) {
  std::filesystem::path mesh = std::filesystem::path(CHIHAT_SOURCE_DIR) / "tests/data/reference/knight-1k.ply";
  int top = 32, workers = 2, repeat = 3;
  std::string encoding_name = "float32";
  CLI::App app{"stream_bench: end to end on loopback, from connect to the first level of detail and to band B"};
  app.add_option("--mesh", mesh, "The model to stream")->capture_default_str();
  app.add_option("--bands", top, "Last band B (2..64)")->capture_default_str();
  app.add_option("--encoding", encoding_name, "float32, float64 or quantized16")->capture_default_str();
  app.add_option("--server-workers", workers, "chihat-server --workers")->capture_default_str();
  app.add_option("--repeat", repeat, "Runs of each warm row (best of R; at least 1)")->capture_default_str();
  bool target_table = false;
  app.add_flag("--targets", target_table,
               "The stream targets instead: cold whole model, half-model selection, nearby view and cached "
               "stream beside the engine's own K = B time, measured in the same run");
  if (const auto status = chihat::bench::parse_command_line(app, argc, argv)) return *status;
  repeat = std::max(1, repeat);
  auto encoding = parse_band_encoding(encoding_name);
  if (!encoding || top < 2 || top > 64 || workers < 1) {
    std::fprintf(stderr, "stream_bench: bad --encoding, --bands (2..64) or --server-workers\n");
    return 2;
  }
  const chihat::test::TempDir root("chihat-stream-bench-");
  const auto models = root / "models", cache = root / "cache";
  std::filesystem::create_directories(models);
  std::filesystem::create_directories(cache);
  std::error_code ec;
  std::filesystem::copy_file(mesh, models / mesh.filename(), ec);
  if (ec) {
    std::fprintf(stderr, "stream_bench: cannot copy %s: %s\n", mesh.c_str(), ec.message().c_str());
    return 1;
  }
  const std::string model = mesh.stem().string();
  if (target_table) return targets(models, cache, model, mesh, top, workers, *encoding);

  std::printf("stream_bench: %s, bands 0..%d (%zu coefficients), %s, server with %d workers, loopback; "
              "levels on the default LOD schedule; seconds from request()\n\n",
              mesh.filename().c_str(), top, cumulative_size(top), to_string(*encoding), workers);
  std::printf("| cache | first band | first level | band %d received | level %d built | levels | MB received |\n"
              "|---|---|---|---|---|---|---|\n", top, top);
  int rc = 0;
  {
    Server server(models, cache, workers);
    const int port = server.start();
    if (port == 0) {
      std::fprintf(stderr, "stream_bench: chihat-server did not start\n");
      return 1;
    }
    const Row cold = stream_once(port, model, top, *encoding);
    print("cold (computed)", cold, top);
    std::vector<Row> warm;
    for (int r = 0; r < repeat; ++r) warm.push_back(stream_once(port, model, top, *encoding));
    print("warm (memory cache)", best(warm), top);
    rc |= !cold.error.empty() || !best(warm).error.empty();
  }
  std::vector<Row> disk;
  for (int r = 0; r < repeat; ++r) {
    Server server(models, cache, workers);
    const int port = server.start();
    if (port == 0) {
      std::fprintf(stderr, "stream_bench: chihat-server did not restart\n");
      return 1;
    }
    disk.push_back(stream_once(port, model, top, *encoding));
  }
  print("warm (disk cache, fresh server)", best(disk), top);
  rc |= !best(disk).error.empty();
  return rc;
}
