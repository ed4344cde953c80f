// chihat-view end to end: a real chihat-server child process on an ephemeral port, the viewer
// under xvfb-run writing screenshots at two bands, the PNGs decoded and compared; the offline
// --mesh mode; the errors (no display, bad file, band out of range, timeout). Plus the viewer's
// window-free core (BandStore, LodWorker, camera frustum).

#include <gtest/gtest.h>

#include <stb_image.h>

#include <algorithm>
#include <array>
#include <chrono>
#include <cmath>
#include <cstdlib>
#include <filesystem>
#include <fstream>
#include <map>
#include <optional>
#include <memory>
#include <random>
#include <sstream>
#include <string>
#include <thread>
#include <vector>

#include "camera.hpp"
#include "chihat/bands/band_file.hpp"
#include "chihat/bands/bands.hpp"
#include "chihat/mesh/mesh_check.hpp"
#include "chihat/mesh/selection.hpp"
#include "lod.hpp"
#include "support/child_process.hpp"
#include "support/temp_dir.hpp"
#include "support/test_support.hpp"

namespace chihat::viewer {
namespace {

namespace fs = std::filesystem;
using namespace std::chrono_literals;
using Clock = std::chrono::steady_clock;

using chihat::test::data_dir;

using chihat::test::TempDir;

struct ProcessResult {
  int exit_code = -1;  // -1: killed after the timeout
  std::string output;  // stdout and stderr together
};

// Runs argv with `env_unset` removed from the environment, output captured, killed after
// `timeout`.
ProcessResult run_process(const std::vector<std::string>& args, std::chrono::seconds timeout,
                          const std::vector<std::string>& env_unset = {}) {
  std::vector<std::string> env_storage = chihat::test::environment_without(env_unset);
  // Under the sanitizer build, the OpenGL stack's allocations held until exit are not ours.
  std::string lsan = "LSAN_OPTIONS=suppressions=" CHIHAT_LSAN_SUPPRESSIONS ":print_suppressions=0";
  if (const char* existing = std::getenv("LSAN_OPTIONS")) lsan += std::string(":") + existing;
  env_storage.erase(std::remove_if(env_storage.begin(), env_storage.end(),
                                   [](const std::string& e) { return e.rfind("LSAN_OPTIONS=", 0) == 0; }),
                    env_storage.end());
  env_storage.push_back(lsan);
  // Mesa's llvmpipe leaves ~112 bytes that LeakSanitizer attributes to no module (the driver is
  // unloaded by then), so suppressions cannot name them: leak checking is off for the viewer
  // runs under Xvfb only (ASan and UBSan stay on); runs without a display are still checked.
  if (args[0] == CHIHAT_XVFB_RUN) {
    std::string asan = "ASAN_OPTIONS=detect_leaks=0";
    if (const char* existing = std::getenv("ASAN_OPTIONS")) asan = std::string("ASAN_OPTIONS=") + existing + ":detect_leaks=0";
    env_storage.erase(std::remove_if(env_storage.begin(), env_storage.end(),
                                     [](const std::string& e) { return e.rfind("ASAN_OPTIONS=", 0) == 0; }),
                      env_storage.end());
    env_storage.push_back(asan);
  }
  chihat::test::SpawnOptions options;
  options.stderr_on_stdout = true;
  options.environment = std::move(env_storage);
  chihat::test::ChildProcess process;
  ProcessResult result;
  if (!process.start(args, options)) {
    result.output = "cannot spawn " + args[0];
    return result;
  }
  // Reads until the child itself exits (a grandchild such as Xvfb may keep the pipe open for a
  // moment longer), then takes what is left in the pipe.
  result.exit_code = process.collect_until_exit(timeout);
  result.output = process.output();
  if (result.exit_code < 0) result.output += "\n[killed after the timeout]";
  return result;
}

// chihat-server on 127.0.0.1:0 serving a copy of spot-6k (round enough that band 2 already has
// an isosurface; knight-1k's band 2 stays below 1/2 everywhere).
class ServerProcess {
 public:
  ServerProcess() : models_("chihat-view-test-models-") {
    fs::copy_file(data_dir() / "reference" / "spot-6k.ply", models_.path() / "spot-6k.ply");
    child_ = std::make_unique<chihat::test::ChildProcess>(chihat::test::command_line(
        CHIHAT_SERVER_PATH, {"--models", models_.path().string(), "--port", "0", "--listen", "127.0.0.1", "--log-level",
                             "warn", "--workers", "2", "--shutdown-timeout", "1", "--no-calibrate"}));
    port_ = child_->wait_listening();
  }
  ~ServerProcess() { child_->terminate(std::chrono::seconds(10)); }
  int port() const { return port_; }
  std::string url() const { return "ws://127.0.0.1:" + std::to_string(port_); }

 private:
  TempDir models_;  // declared first: outlives the child
  std::unique_ptr<chihat::test::ChildProcess> child_;
  int port_ = 0;
};

std::vector<std::string> under_xvfb(std::vector<std::string> viewer_args) {
  // A 24-bit screen: xvfb-run's default 8-bit one has no visual for an RGBA8 GL context.
  // -noreset: without it Xvfb resets when the viewer disconnects and re-reads its auth file
  // while xvfb-run deletes it, which made xvfb-run exit 5 and leave Xvfb running.
  std::vector<std::string> args = {CHIHAT_XVFB_RUN, "-a", "-s", "-noreset -screen 0 1024x768x24", CHIHAT_VIEW_PATH};
  args.insert(args.end(), viewer_args.begin(), viewer_args.end());
  return args;
}

struct Image {
  int width = 0, height = 0;
  std::vector<unsigned char> rgb;
  std::array<int, 3> at(int x, int y) const {
    const std::size_t i = 3 * (static_cast<std::size_t>(y) * static_cast<std::size_t>(width) + static_cast<std::size_t>(x));
    return {rgb[i], rgb[i + 1], rgb[i + 2]};
  }
};

std::optional<Image> load_png(const fs::path& path) {
  int w = 0, h = 0, channels = 0;
  unsigned char* data = stbi_load(path.c_str(), &w, &h, &channels, 3);
  if (!data) return std::nullopt;
  Image image{w, h, std::vector<unsigned char>(data, data + static_cast<std::size_t>(w) * static_cast<std::size_t>(h) * 3)};
  stbi_image_free(data);
  return image;
}

int channel_distance(std::array<int, 3> a, std::array<int, 3> b) {
  return std::abs(a[0] - b[0]) + std::abs(a[1] - b[1]) + std::abs(a[2] - b[2]);
}

// Share of pixels that differ from the background (the corner pixel) by more than a little.
double foreground_share(const Image& image) {
  const auto background = image.at(0, 0);
  std::size_t n = 0;
  for (int y = 0; y < image.height; ++y) {
    for (int x = 0; x < image.width; ++x) n += channel_distance(image.at(x, y), background) > 12 ? 1 : 0;
  }
  return static_cast<double>(n) / (static_cast<double>(image.width) * image.height);
}

double difference_share(const Image& a, const Image& b) {
  std::size_t n = 0;
  for (int y = 0; y < a.height; ++y) {
    for (int x = 0; x < a.width; ++x) n += channel_distance(a.at(x, y), b.at(x, y)) > 12 ? 1 : 0;
  }
  return static_cast<double>(n) / (static_cast<double>(a.width) * a.height);
}

TEST(ViewerScreenshot, StreamedLevelsAreDrawnAndChangeAsBandsArrive) {
  ServerProcess server;
  ASSERT_GT(server.port(), 0) << "chihat-server did not print its port";
  TempDir out;
  const fs::path low = out.path() / "band2.png", high = out.path() / "band12.png";
  for (const auto& [png, band] : {std::pair{low, "2"}, std::pair{high, "12"}}) {
    const ProcessResult r = run_process(under_xvfb({server.url(), "spot-6k", "--bands", "0:12", "--screenshot",
                                                    png.string(), "--at-band", band, "--size", "320x240",
                                                    "--timeout", "30"}),
                                        60s);
    ASSERT_EQ(r.exit_code, 0) << r.output;
    EXPECT_NE(r.output.find("band " + std::string(band) + ","), std::string::npos) << r.output;
  }
  const std::optional<Image> a = load_png(low), b = load_png(high);
  ASSERT_TRUE(a && b) << "a screenshot does not decode as PNG";
  EXPECT_EQ(a->width, 320);
  EXPECT_EQ(a->height, 240);
  EXPECT_EQ(b->width, 320);
  // The cow fills a good part of the view at both levels, and band 12 shows it differently.
  EXPECT_GT(foreground_share(*a), 0.05);
  EXPECT_GT(foreground_share(*b), 0.05);
  EXPECT_GT(difference_share(*a, *b), 0.01);
  // Atomic write: nothing but the two images is left in the directory.
  std::size_t files = 0;
  for (const auto& entry : fs::directory_iterator(out.path())) files += entry.is_regular_file() ? 1 : 0;
  EXPECT_EQ(files, 2u);
}

// The final mesh (asked for by default) arrives after the last band and is shown as the last
// level: `--at-band final` waits for it and draws the model's own 5856 triangles, which differ
// from the last band's isosurface.
TEST(ViewerScreenshot, FinalMeshIsShownAsTheLastLevel) {
  ServerProcess server;
  ASSERT_GT(server.port(), 0) << "chihat-server did not print its port";
  TempDir out;
  const fs::path band = out.path() / "band4.png", exact = out.path() / "final.png";
  for (const auto& [png, at] : {std::pair{band, "4"}, std::pair{exact, "final"}}) {
    const ProcessResult r = run_process(under_xvfb({server.url(), "spot-6k", "--bands", "0:4", "--screenshot",
                                                    png.string(), "--at-band", at, "--size", "320x240",
                                                    "--timeout", "30"}),
                                        60s);
    ASSERT_EQ(r.exit_code, 0) << r.output;
    if (png == exact) {
      EXPECT_NE(r.output.find("final mesh after band 4, 5856 triangles (exact)"), std::string::npos) << r.output;
    }
  }
  const std::optional<Image> a = load_png(band), b = load_png(exact);
  ASSERT_TRUE(a && b);
  EXPECT_GT(foreground_share(*b), 0.05);
  EXPECT_GT(difference_share(*a, *b), 0.01) << "band 4 is a blob; the final mesh is the cow";
  const ProcessResult no_final = run_process(under_xvfb({server.url(), "spot-6k", "--no-final-mesh", "--screenshot",
                                                         exact.string(), "--at-band", "final"}),
                                             30s);
  EXPECT_EQ(no_final.exit_code, 2) << no_final.output;
}

// The view-dependent mode: the stream is re-requested with the frustum of the (zoomed-in) view
// or a box, the server answers with a selection, and the level differs from the whole model's.
TEST(ViewerScreenshot, ViewDependentStreamsCarryASelection) {
  ServerProcess server;
  ASSERT_GT(server.port(), 0) << "chihat-server did not print its port";
  TempDir out;
  std::map<std::string, Image> images;
  for (const std::string mode : {"whole", "frustum", "box"}) {
    const fs::path png = out.path() / (mode + ".png");
    // Bands 0..6 only: the server computes a selection's bands with the fan of its triangles
    // (~150 ns per triangle and coefficient), much slower than the whole model's.
    std::vector<std::string> args = {server.url(), "spot-6k", "--bands", "0:6", "--screenshot", png.string(),
                                     "--size", "200x150", "--zoom", "0.45", "--view-mode", mode, "--timeout", "30"};
    if (mode == "box") args.insert(args.end(), {"--box", "0,0,0,0.5,1,1"});
    const ProcessResult r = run_process(under_xvfb(args), 60s);
    ASSERT_EQ(r.exit_code, 0) << mode << ": " << r.output;
    EXPECT_EQ(r.output.find(", selection ") != std::string::npos, mode != "whole") << mode << ": " << r.output;
    std::optional<Image> image = load_png(png);
    ASSERT_TRUE(image) << mode;
    images[mode] = *image;
  }
  EXPECT_GT(difference_share(images["whole"], images["frustum"]), 0.01);
  EXPECT_GT(difference_share(images["whole"], images["box"]), 0.01);
  EXPECT_GT(foreground_share(images["box"]), 0.02);
}

// The tour (--tour): the camera orbits by itself in frustum mode, each settled view requests a
// new stream, and the summary line counts the frames drawn, the streams and the levels shown.
TEST(ViewerTour, OrbitsRequestsViewsAndReportsFrameTimes) {
  ServerProcess server;
  ASSERT_GT(server.port(), 0) << "chihat-server did not print its port";
  const ProcessResult r = run_process(under_xvfb({server.url(), "spot-6k", "--bands", "0:6", "--size", "200x150",
                                                  "--zoom", "0.45", "--view-mode", "frustum", "--tour", "10"}),
                                      60s);
  ASSERT_EQ(r.exit_code, 0) << r.output;
  unsigned long frames = 0, streams = 0, shown = 0;
  int levels = 0;
  double p50 = 0, p95 = 0, p99 = 0, worst = 0;
  const std::size_t at = r.output.find("tour: ");
  ASSERT_NE(at, std::string::npos) << r.output;
  ASSERT_EQ(std::sscanf(r.output.c_str() + at,
                        "tour: %*f s, %lu frames: frame time p50 %lf ms, p95 %lf ms, p99 %lf ms, max %lf ms; %lu streams, "
                        "%lu showed a level: first level p50 %*f s, max %*f s after the request; %d levels shown",
                        &frames, &p50, &p95, &p99, &worst, &streams, &shown, &levels),
            8)
      << r.output;
  EXPECT_GT(frames, 20u) << "drawn continuously for 9 s";
  EXPECT_LE(p50, p95);
  EXPECT_LE(p95, worst);
  // 10 s is three turns of the cycle (3 s each): the first stream and at least two views.
  EXPECT_GE(streams, 3u) << r.output;
  EXPECT_GE(shown, 2u) << r.output;
  EXPECT_GE(levels, static_cast<int>(shown)) << r.output;
  const ProcessResult both = run_process(under_xvfb({server.url(), "spot-6k", "--tour", "2", "--screenshot", "x.png"}), 60s);
  EXPECT_EQ(both.exit_code, 2) << both.output;
  EXPECT_NE(both.output.find("--tour and --screenshot exclude each other"), std::string::npos) << both.output;
}

TEST(ViewerScreenshot, OfflineMeshWithOverlay) {
  TempDir out;
  const fs::path plain = out.path() / "mesh.png", overlay = out.path() / "overlay.png";
  const fs::path mesh = data_dir() / "reference" / "knight-1k.ply";
  for (const auto& [png, extra] : {std::pair{plain, ""}, std::pair{overlay, "--overlay"}}) {
    std::vector<std::string> args = {"--mesh", mesh.string(), "--bands", "0:8", "--screenshot", png.string(),
                                     "--size", "256x256", "--timeout", "30"};
    if (*extra) args.push_back(extra);
    const ProcessResult r = run_process(under_xvfb(args), 60s);
    ASSERT_EQ(r.exit_code, 0) << r.output;
    EXPECT_NE(r.output.find("band 8,"), std::string::npos) << r.output;
  }
  const std::optional<Image> a = load_png(plain), b = load_png(overlay);
  ASSERT_TRUE(a && b);
  EXPECT_EQ(a->width, 256);
  EXPECT_GT(foreground_share(*a), 0.05);
  EXPECT_GT(difference_share(*a, *b), 0.005) << "the overlay of the original mesh changes the picture";
}

TEST(ViewerScreenshot, OfflineBandFile) {
  Result<SolidMesh> solid = load_solid(data_dir() / "reference" / "torus-32x16.off");
  ASSERT_TRUE(solid) << solid.error().message;
  Result<ModelFrame> frame = ModelFrame::around(solid->report.bbox);
  ASSERT_TRUE(frame);
  Result<ModelBands> bands = compute_bands(solid->mesh, *frame, 10);
  ASSERT_TRUE(bands) << bands.error().message;
  TempDir out;
  const fs::path file = out.path() / "torus.chb", png = out.path() / "torus.png";
  ASSERT_TRUE(save_bands(*bands, file));
  const ProcessResult r = run_process(
      under_xvfb({"--bands-file", file.string(), "--at-band", "6", "--screenshot", png.string(), "--size", "200x200"}),
      60s);
  ASSERT_EQ(r.exit_code, 0) << r.output;
  EXPECT_NE(r.output.find("band 6,"), std::string::npos) << r.output;
  const std::optional<Image> image = load_png(png);
  ASSERT_TRUE(image);
  EXPECT_GT(foreground_share(*image), 0.05);
}

TEST(ViewerErrors, NoDisplayIsOneLineAndExitOne) {
  const fs::path mesh = data_dir() / "reference" / "knight-1k.ply";
  TempDir out;
  const ProcessResult r = run_process({CHIHAT_VIEW_PATH, "--mesh", mesh.string(), "--screenshot",
                                       (out.path() / "x.png").string()},
                                      20s, {"DISPLAY", "WAYLAND_DISPLAY"});
  EXPECT_EQ(r.exit_code, 1) << r.output;
  EXPECT_NE(r.output.find("chihat-view: cannot open a display"), std::string::npos) << r.output;
  EXPECT_EQ(std::count(r.output.begin(), r.output.end(), '\n'), 1) << r.output;
  EXPECT_FALSE(fs::exists(out.path() / "x.png"));
}

TEST(ViewerErrors, BadInputNamesTheProblem) {
  const ProcessResult bad_mesh =
      run_process({CHIHAT_VIEW_PATH, "--mesh", (data_dir() / "bad" / "open-box.off").string()}, 20s);
  EXPECT_EQ(bad_mesh.exit_code, 1) << bad_mesh.output;
  EXPECT_NE(bad_mesh.output.find("open-box.off"), std::string::npos) << bad_mesh.output;

  const ProcessResult missing = run_process({CHIHAT_VIEW_PATH, "--bands-file", "/nonexistent/x.chb"}, 20s);
  EXPECT_EQ(missing.exit_code, 1) << missing.output;
  EXPECT_NE(missing.output.find("/nonexistent/x.chb"), std::string::npos) << missing.output;

  const ProcessResult both = run_process({CHIHAT_VIEW_PATH, "ws://127.0.0.1:1", "m", "--mesh", "x.ply"}, 20s);
  EXPECT_EQ(both.exit_code, 2) << both.output;

  const ProcessResult tls = run_process({CHIHAT_VIEW_PATH, "wss://example.org", "m"}, 20s);
  EXPECT_EQ(tls.exit_code, 2) << tls.output;
  EXPECT_NE(tls.output.find("TLS"), std::string::npos) << tls.output;

  TempDir out;
  const ProcessResult beyond = run_process(
      under_xvfb({"--mesh", (data_dir() / "reference" / "unit-cube.off").string(), "--bands", "0:4", "--at-band", "9",
                  "--screenshot", (out.path() / "x.png").string()}),
      30s);
  EXPECT_EQ(beyond.exit_code, 2) << beyond.output;
  EXPECT_NE(beyond.output.find("--at-band 9"), std::string::npos) << beyond.output;
}

TEST(ViewerErrors, ScreenshotTimeoutExitsThree) {
  TempDir out;
  // Bands 0..60 of a 1000-triangle mesh take many seconds on two cores: far beyond 0.5 s.
  const ProcessResult r = run_process(
      under_xvfb({"--mesh", (data_dir() / "reference" / "knight-1k.ply").string(), "--bands", "0:60", "--screenshot",
                  (out.path() / "x.png").string(), "--timeout", "0.5"}),
      30s);
  EXPECT_EQ(r.exit_code, 3) << r.output;
  EXPECT_NE(r.output.find("timed out after"), std::string::npos) << r.output;
  EXPECT_FALSE(fs::exists(out.path() / "x.png"));
}

TEST(ViewerServer, UnknownModelFailsWithTheServersReason) {
  ServerProcess server;
  ASSERT_GT(server.port(), 0);
  TempDir out;
  const ProcessResult r = run_process(under_xvfb({server.url(), "no-such-model", "--screenshot",
                                                  (out.path() / "x.png").string(), "--timeout", "20"}),
                                      40s);
  EXPECT_EQ(r.exit_code, 1) << r.output;
  EXPECT_NE(r.output.find("no-such-model"), std::string::npos) << r.output;
}

// The window-free core: bands published into a BandStore are reconstructed by the LodWorker
// in the background, newest band first, and cached per band.
TEST(ViewerCore, LodWorkerFollowsTheStoreAndCachesLevels) {
  Result<SolidMesh> solid = load_solid(data_dir() / "reference" / "icosphere2.off");
  ASSERT_TRUE(solid) << solid.error().message;
  Result<ModelFrame> frame = ModelFrame::around(solid->report.bbox);
  ASSERT_TRUE(frame);
  Result<ModelBands> bands = compute_bands(solid->mesh, *frame, 8);
  ASSERT_TRUE(bands) << bands.error().message;

  BandStore store;
  const std::uint64_t g = store.reset(*frame, 0, 8, "test");
  LodWorker worker(store, ReconstructOptions{});
  worker.want(-1);
  for (int b = 0; b <= 4; ++b) store.add_band(g, b, bands->bands[static_cast<std::size_t>(b)], 100);
  EXPECT_EQ(store.contiguous_band(), 4);
  store.add_band(g, 6, bands->bands[6], 100);  // a gap: band 5 missing
  EXPECT_EQ(store.contiguous_band(), 4);
  const StreamFigures f = store.figures();
  EXPECT_EQ(f.bands_received, 6);
  EXPECT_EQ(f.bytes, 600u);

  auto wait_for_band = [&](int band) {
    const auto deadline = Clock::now() + 20s;
    while (Clock::now() < deadline) {
      auto lod = worker.latest();
      if (lod && lod->band == band) return lod;
      std::this_thread::sleep_for(5ms);
    }
    return std::shared_ptr<const LodMesh>{};
  };
  auto level4 = wait_for_band(4);
  ASSERT_TRUE(level4);
  EXPECT_GT(level4->triangles(), 100u);
  EXPECT_EQ(level4->coefficients, cumulative_size(4));
  EXPECT_EQ(level4->positions.size(), level4->normals.size());
  for (std::size_t i = 0; i < level4->normals.size(); i += 3) {
    const double len = std::hypot(level4->normals[i], level4->normals[i + 1], level4->normals[i + 2]);
    ASSERT_NEAR(len, 1.0, 1e-5);
  }
  store.add_band(g, 5, bands->bands[5], 100);
  auto level6 = wait_for_band(6);
  ASSERT_TRUE(level6) << "the worker follows to the newest contiguous band";
  worker.want(4);
  EXPECT_EQ(wait_for_band(4), level4) << "a level seen before comes from the cache";

  // A new generation (another selection) drops the old levels.
  store.reset(*frame, 0, 8, "second");
  EXPECT_EQ(worker.cached(4), nullptr);
  EXPECT_EQ(store.contiguous_band(), -1);
  store.add_band(g, 0, bands->bands[0], 1);  // an old generation's band is ignored
  EXPECT_EQ(store.contiguous_band(), -1);
}

TEST(ViewerCore, CameraFrustumSelectsWhatIsInView) {
  OrbitCamera camera;
  camera.frame(glm::vec3(0), 1.0f);
  const Vec3 origin{10, 20, 30};
  const FrustumSelection f = camera.frustum(origin, 1.5);
  EXPECT_TRUE(validate(Selection::frustum(f)).ok());
  // The eye is outside the framed sphere, looking at its centre.
  const Vec3 to_centre = origin - f.eye;
  EXPECT_GT(norm(to_centre), 1.0);
  EXPECT_NEAR(dot(to_centre, f.direction) / (norm(to_centre) * norm(f.direction)), 1.0, 1e-6);
  EXPECT_LT(f.near, norm(to_centre) - 1.0);
  EXPECT_GT(f.far, norm(to_centre) + 1.0);
  OrbitCamera moved = camera;
  EXPECT_TRUE(moved.same_pose(camera));
  moved.orbit(0.2f, 0);
  EXPECT_FALSE(moved.same_pose(camera));
}

}  // namespace
}  // namespace chihat::viewer
