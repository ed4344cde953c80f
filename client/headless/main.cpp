// chihat-client: the headless frontend (docs/client.md). The network thread of StreamClient
// keeps receiving while this thread reconstructs, so a slow level never stalls the stream; the
// LodScheduler picks the newest planned level each time this thread is free.

#include <CLI/CLI.hpp>
#include <nlohmann/json.hpp>

#include <chrono>
#include <cstdio>
#include <filesystem>
#include <iostream>
#include <optional>
#include <string>

#include "chihat/client/stream_client.hpp"
#include "chihat/bands/bands.hpp"
#include "chihat/mesh/mesh_io.hpp"
#include "chihat/recon/reconstruct.hpp"

namespace {

using namespace chihat;
using namespace chihat::client;

// Exit statuses (docs/client.md); every usage error, CLI11's included, is 2.
constexpr int kExitFailure = 1;       // refused by the server, a level that cannot be written
constexpr int kExitUsage = 2;
constexpr int kExitUnreachable = 3;
constexpr int kExitNotFound = 4;
constexpr int kExitBroken = 5;
constexpr int kExitProtocol = 6;

int exit_code(FailureKind kind) {
  switch (kind) {
    case FailureKind::kUnreachable: return kExitUnreachable;
    case FailureKind::kNotFound: return kExitNotFound;
    case FailureKind::kBroken: return kExitBroken;
    case FailureKind::kProtocol: return kExitProtocol;
    case FailureKind::kInvalidArgument: return kExitUsage;
    default: return kExitFailure;
  }
}

struct Args {
  std::string url;
  std::string model;
  std::string bands = "0:32";
  std::string selection = "all";
  std::string encoding = "quantized16";  // same levels as float32 at half the bytes: docs/PERFORMANCE.md
  std::string out;
  bool json = false;
  int reconnect = 0;
  std::string format = "ply";
  std::string window = to_string(kDefaultWindow);
  double window_parameter = 0;
  std::vector<int> levels;
  double growth = 2.0;
  int first_level = LodScheduleOptions{}.first_level;
  double connect_timeout = 5;
  double read_timeout = 120;
  std::uint64_t rate = 0;
  double tolerance = 0;
  bool no_simplify = false;
  std::size_t max_triangles = 0;
  bool no_normals = false;
  bool final_mesh = false;
  int final_mesh_bits = 0;
};

void usage_error(const std::string& message) {
  std::fprintf(stderr, "chihat-client: %s\n", message.c_str());
}

std::chrono::milliseconds ms(double seconds) {
  return std::chrono::milliseconds(static_cast<long long>(seconds * 1000.0));
}

void emit_error(bool json, const StreamSnapshot& s) {
  std::fprintf(stderr, "chihat-client: %s\n", s.message.c_str());
  if (json) {
    nlohmann::json j = {{"event", "error"}, {"failure", to_string(s.failure)}, {"message", s.message},
                        {"complete_band", s.complete_band}, {"bytes_received", s.bytes_received},
                        {"seconds_since_connect", s.seconds_since_connect}};
    std::cout << j.dump() << std::endl;
  }
}

void add_options(CLI::App& app, Args& a) {
  app.add_option("URL", a.url, "Server base: ws://HOST:PORT or http://HOST:PORT")->required();
  app.add_option("MODEL", a.model, "Model id on the server")->required();
  app.add_option("--bands", a.bands, "Band range A:B (inclusive), A: (to the model's max band) or B (0..B)")
      ->capture_default_str();
  app.add_option("--selection", a.selection,
                 "all | indices:a..b,c | box:x0,y0,z0,x1,y1,z1 | sphere:cx,cy,cz,r | "
                 "frustum:eye(3),dir(3),up(3),fov,aspect,near,far[,front=0|1]")
      ->capture_default_str();
  app.add_option("--encoding", a.encoding, "Band encoding on the wire (quantized16: float32's levels at half the bytes)")
      ->check(CLI::IsMember({"float64", "float32", "quantized16"}))
      ->capture_default_str();
  app.add_option("--out", a.out,
                 "Directory for the level files MODEL-bBBB.EXT and MODEL-final.EXT (created; none: not written)");
  app.add_flag("--json", a.json, "One JSON object per line instead of text");
  app.add_option("--reconnect", a.reconnect, "Reconnect and resume up to N times when the stream breaks")
      ->check(CLI::Range(0, 1000))
      ->capture_default_str();
  app.add_option("--format", a.format, "Level file format")->check(CLI::IsMember({"ply", "obj"}))->capture_default_str();
  app.add_option("--window", a.window, "Reconstruction window")
      ->check(CLI::IsMember({"lanczos", "gaussian", "none"}))
      ->capture_default_str();
  app.add_option("--window-parameter", a.window_parameter, "Lanczos exponent or Gaussian cutoff weight (0: default)")
      ->check(CLI::Range(0.0, 100.0));
  app.add_option("--levels", a.levels, "Reconstruct exactly these bands (comma-separated) instead of the schedule")
      ->delimiter(',');
  app.add_option("--growth", a.growth, "Ratio between scheduled levels")->check(CLI::Range(1.1, 16.0))->capture_default_str();
  app.add_option("--first-level", a.first_level, "Lowest scheduled level")
      ->check(CLI::Range(0, kMaxSupportedBand))
      ->capture_default_str();
  app.add_option("--connect-timeout", a.connect_timeout, "Seconds for resolve + connect + handshake")
      ->check(CLI::Range(0.01, 3600.0))
      ->capture_default_str();
  app.add_option("--read-timeout", a.read_timeout, "Seconds without any frame (pings included) before the stream is broken")
      ->check(CLI::Range(0.1, 86400.0))
      ->capture_default_str();
  app.add_option("--rate", a.rate, "Payload bytes per second asked of the server (0: unlimited)")->capture_default_str();
  app.add_option("--tolerance", a.tolerance,
                 "Error of full-spectrum bands asked of the server, relative to V/L^3 (0: the server's own, 1e-12; "
                 "up to 1e-4: faster cold bands, float32 shows ~6e-8)")
      ->check(CLI::Range(0.0, 1e-4))
      ->capture_default_str();
  app.add_flag("--no-simplify", a.no_simplify, "Write each level's isosurface as extracted (no simplification)");
  app.add_option("--max-triangles", a.max_triangles, "Simplify each level further, to at most N triangles (0: no cap)")
      ->capture_default_str();
  app.add_flag("--no-normals", a.no_normals, "Write no vertex normals (default: from the field's gradient)");
  app.add_flag("--final-mesh", a.final_mesh,
               "After the last band, ask for the exact mesh (the model's, or the selection's triangles; Draco) and "
               "write it as the final level MODEL-final.EXT");
  app.add_option("--final-mesh-bits", a.final_mesh_bits,
                 "Position bits of the final mesh: 0 lossless (every coordinate bit), 1..30 quantized (smaller)")
      ->check(CLI::Range(0, 30))
      ->capture_default_str();
}

// The final level's line (text or JSON).
void report_final_mesh(bool json, const FinalMeshInfo& info, double ready, const std::string& file) {
  const std::string bits = info.position_bits == 0 ? "lossless" : std::to_string(info.position_bits) + " bits";
  if (json) {
    nlohmann::json j = {{"event", "final_mesh"},         {"triangles", info.triangles},
                        {"vertices", info.vertices},       {"draco_bytes", info.draco_bytes},
                        {"position_bits", info.position_bits}, {"decode_seconds", info.decode_seconds},
                        {"seconds_since_connect", ready},  {"file", file}};
    std::cout << j.dump() << std::endl;
  } else {
    std::printf("final:    %zu triangles, %zu vertices, %llu Draco bytes (%s), decoded in %.3f s, %.3f s since connect%s%s\n",
                info.triangles, info.vertices, static_cast<unsigned long long>(info.draco_bytes), bits.c_str(),
                info.decode_seconds, ready, file.empty() ? "" : " -> ", file.c_str());
    std::fflush(stdout);
  }
}

// One line (text or JSON) for a level written.
void report_level(bool json, int band, std::size_t coefficients, const StreamSnapshot& s, double ready, double seconds,
                  const Reconstruction& level, const std::string& file) {
  if (json) {
    nlohmann::json j = {{"event", "level"},
                        {"band", band},
                        {"coefficients", coefficients},
                        {"bytes_received", s.bytes_received},
                        {"payload_bytes", s.payload_bytes},
                        {"seconds_since_connect", ready},
                        {"reconstruction_seconds", seconds},
                        {"fft_seconds", level.timings.fft_seconds},
                        {"window_seconds", level.timings.window_seconds},
                        {"isosurface_seconds", level.isosurface.seconds},
                        {"isosurface_triangles", level.isosurface_triangles},
                        {"simplify_seconds", level.simplify ? level.simplify->seconds : 0.0},
                        {"grid", level.timings.grid},
                        {"triangles", level.mesh.triangles.size()},
                        {"vertices", level.mesh.vertices.size()},
                        {"received_band", s.complete_band},
                        {"reconnects", s.reconnects},
                        {"file", file}};
    std::cout << j.dump() << std::endl;
  } else {
    std::printf("band %3d: %8zu coefficients, %10llu bytes received, %8.3f s since connect, reconstruction %.3f s "
                "(fft %.3f, window %.3f, isosurface %.3f, simplification %.3f), %zu triangles%s%s\n",
                band, coefficients, static_cast<unsigned long long>(s.bytes_received), ready,
                seconds, level.timings.fft_seconds, level.timings.window_seconds, level.isosurface.seconds,
                level.simplify ? level.simplify->seconds : 0.0, level.mesh.triangles.size(), file.empty() ? "" : " -> ",
                file.c_str());
    if (level.mesh.triangles.empty()) std::printf("          (empty: the band-limited indicator stays below 1/2)\n");
    std::fflush(stdout);
  }
}

void report_complete(bool json, const StreamSnapshot& s, int levels_written, double total) {
  if (json) {
    nlohmann::json j = {{"event", "complete"},        {"bands", {s.bands.first, s.bands.last}},
                        {"levels", levels_written},    {"coefficients", s.coefficients},
                        {"bytes_received", s.bytes_received}, {"payload_bytes", s.payload_bytes},
                        {"seconds_since_connect", total}, {"stream_seconds", s.seconds_since_connect},
                        {"reconnects", s.reconnects},
                        {"first_band_seconds", s.first_band_seconds.value_or(-1.0)}};
    std::cout << j.dump() << std::endl;
  } else {
    std::printf("complete: bands %d..%d, %zu coefficients, %llu bytes in %.3f s (stream %.3f s), %d levels, "
                "%d reconnects\n",
                s.bands.first, s.bands.last, s.coefficients, static_cast<unsigned long long>(s.bytes_received), total,
                s.seconds_since_connect, levels_written, s.reconnects);
  }
}

}  // namespace

int main(int argc, char** argv) {
  Args a;
  CLI::App app{"chihat-client: stream a model's coefficient bands from chihat-server and write its levels of detail"};
  app.set_version_flag("--version", std::string(CHIHAT_VERSION));
  add_options(app, a);
  try {
    app.parse(argc, argv);
  } catch (const CLI::ParseError& e) {
    // --help and --version are "errors" with status 0; every real usage error exits 2.
    const int status = app.exit(e);
    return status == 0 ? 0 : kExitUsage;
  }

  auto url = parse_server_url(a.url);
  if (!url) return usage_error(url.error().message), kExitUsage;
  auto range = parse_band_range(a.bands);
  if (!range) return usage_error(range.error().message), kExitUsage;
  auto selection = parse_selection_text(a.selection);
  if (!selection) return usage_error(selection.error().message), kExitUsage;
  auto encoding = parse_band_encoding(a.encoding);
  auto window = parse_window(a.window);
  if (!encoding || !window) return usage_error("bad --encoding or --window"), kExitUsage;
  for (int level : a.levels) {
    if (level < 0 || level > kMaxSupportedBand) {
      return usage_error("--levels: " + std::to_string(level) + " is not a band in 0.." + std::to_string(kMaxSupportedBand)),
             kExitUsage;
    }
  }
  const std::filesystem::path out_dir = a.out;
  if (!a.out.empty()) {
    std::error_code ec;
    std::filesystem::create_directories(out_dir, ec);
    if (ec || !std::filesystem::is_directory(out_dir)) {
      std::fprintf(stderr, "chihat-client: --out %s: cannot create the directory (%s)\n", a.out.c_str(),
                   ec ? ec.message().c_str() : "not a directory");
      return kExitFailure;
    }
  }

  ClientOptions options;
  options.url = *url;
  options.connect_timeout = ms(a.connect_timeout);
  options.read_timeout = ms(a.read_timeout);
  options.reconnect_attempts = a.reconnect;
  StreamClient client(options);
  StreamRequestOptions request;
  request.model_id = a.model;
  request.bands = *range;
  request.encoding = *encoding;
  request.selection = std::move(*selection);
  request.max_bytes_per_second = a.rate;
  request.tolerance = a.tolerance;
  if (a.final_mesh) request.final_mesh_bits = a.final_mesh_bits;
  // Levels report the time they were ready (written) since the request: the snapshot's clock
  // stops when the stream completes, and levels may still be built after that.
  const auto t0 = std::chrono::steady_clock::now();
  auto gen = client.request(std::move(request));
  if (!gen) return usage_error(gen.error().message), kExitUsage;

  LodScheduleOptions lod;
  lod.levels = a.levels;
  lod.growth = a.growth;
  lod.first_level = a.first_level;
  std::optional<LodScheduler> scheduler;
  std::uint64_t seen = 0;
  int levels_written = 0;
  bool did_work = false;
  for (;;) {
    // Poll without waiting after a level: more bands may have arrived while it was built.
    StreamSnapshot s = did_work ? client.snapshot() : client.wait_for_update(seen, std::chrono::milliseconds(500));
    did_work = false;
    seen = s.version;
    if (s.state == StreamState::kFailed || s.state == StreamState::kCancelled || s.state == StreamState::kStopped) {
      emit_error(a.json, s);
      return s.state == StreamState::kFailed ? exit_code(s.failure) : kExitFailure;
    }
    if (!scheduler && s.model && s.bands.last >= 0) {
      auto created = LodScheduler::create(s.bands.first, s.bands.last, lod);
      if (!created) return usage_error(created.error().message), kExitUsage;
      scheduler = std::move(*created);
    }
    if (!scheduler) continue;
    const bool finished = s.state == StreamState::kComplete;
    const auto next = scheduler->next(s.complete_band, finished);
    if (!next) {
      if (finished) break;  // nothing more can be built from what was received
      continue;
    }
    did_work = true;
    const int band = *next;
    const auto start = std::chrono::steady_clock::now();
    auto bands = client.bands_through(band);
    if (!bands) continue;  // cannot happen: band <= complete_band
    ReconstructOptions ro;
    ro.band = band;
    ro.window = *window;
    ro.window_parameter = a.window_parameter;
    if (!a.no_simplify) ro.simplify = SimplifyOptions{.max_triangles = a.max_triangles};
    ro.normals = !a.no_normals && !a.out.empty();
    auto level = reconstruct(*bands, ro);
    const double seconds = std::chrono::duration<double>(std::chrono::steady_clock::now() - start).count();
    if (!level) {
      std::fprintf(stderr, "chihat-client: band %d: %s\n", band, level.error().message.c_str());
      return kExitFailure;
    }
    std::string file;
    if (!a.out.empty()) {
      char name[96];
      std::snprintf(name, sizeof name, "-b%03d.%s", band, a.format.c_str());
      const std::filesystem::path path = out_dir / (a.model + name);
      auto written = write_mesh(level->mesh, level->normals, path);
      if (!written) {
        std::fprintf(stderr, "chihat-client: %s\n", written.error().message.c_str());
        return kExitFailure;
      }
      file = path.string();
    }
    scheduler->mark_done(band);
    ++levels_written;
    const double ready = std::chrono::duration<double>(std::chrono::steady_clock::now() - t0).count();
    const std::size_t coefficients = cumulative_size(band) - cumulative_size(s.bands.first - 1);
    report_level(a.json, band, coefficients, s, ready, seconds, *level, file);
    if (finished && scheduler->finished()) break;
  }
  const StreamSnapshot s = client.snapshot();
  if (s.final_mesh) {
    // The final level: the exact triangles, written after the reconstructed levels.
    std::string file;
    if (!a.out.empty()) {
      const std::filesystem::path path = out_dir / (a.model + "-final." + a.format);
      auto written = write_mesh(*client.final_mesh(), path);
      if (!written) {
        std::fprintf(stderr, "chihat-client: %s\n", written.error().message.c_str());
        return kExitFailure;
      }
      file = path.string();
    }
    ++levels_written;
    report_final_mesh(a.json, *s.final_mesh, std::chrono::duration<double>(std::chrono::steady_clock::now() - t0).count(),
                      file);
  }
  const double total = std::chrono::duration<double>(std::chrono::steady_clock::now() - t0).count();
  report_complete(a.json, s, levels_written, total);
  client.stop();
  return 0;
}
