// recon_bench: levels of detail, timed and measured.
//
//   recon_bench [--mesh FILE] [--bands 8,16,32,64] [--repeat R]
//       Reconstruction time per level (window + placement, FFT, isosurface, separately) on a real
//       mesh. Baseline, measured in the same run: computing those bands with ExactFrameEngine,
//       the cost a level of detail needs before any reconstruction.
//   recon_bench --quality [--mesh FILE]... [--bands 8,16,32,48]
//       The window comparison of docs/reconstruction.md: band x window -> Hausdorff, Chamfer
//       (relative to the bounding-box diagonal), volume and area error against the original;
//       every band 4..32 scanned for wrong component counts; the value at a ball's centre over
//       bands 4..64 (Pinsky's phenomenon). Several minutes.
//
// Tables are Markdown, ready for the docs. Times are wall clock, best of R runs.
#include <algorithm>
#include <chrono>
#include <cstdio>
#include <cstdlib>
#include <filesystem>
#include <string>
#include <vector>

#include "bench_cli.hpp"
#include "chihat/bands/bands.hpp"
#include "chihat/mesh/mesh_check.hpp"
#include "chihat/mesh/mesh_distance.hpp"
#include "chihat/recon/reconstruct.hpp"

namespace {

using namespace chihat;
using Clock = std::chrono::steady_clock;

double seconds_since(Clock::time_point start) { return std::chrono::duration<double>(Clock::now() - start).count(); }

int timing(const std::string& path, const std::vector<int>& levels, int repeat) {
  auto solid = load_solid(path);
  if (!solid) {
    std::fprintf(stderr, "recon_bench: %s\n", solid.error().message.c_str());
    return 1;
  }
  auto frame = ModelFrame::around(bounding_box(solid->mesh));
  const int top = *std::max_element(levels.begin(), levels.end());
  std::vector<double> band_seconds;
  const Clock::time_point start = Clock::now();
  auto bands = compute_bands(solid->mesh, *frame, top, {},
                             [&](int, std::size_t, double s) { band_seconds.push_back(s); });
  if (!bands) {
    std::fprintf(stderr, "recon_bench: %s\n", bands.error().message.c_str());
    return 1;
  }
  std::printf("mesh %s: %zu triangles; bands 0..%d computed in %.2f s (ExactFrameEngine, all threads)\n\n",
              path.c_str(), solid->mesh.triangles.size(), top, seconds_since(start));
  std::printf("| band | coefficients | grid | window+place (s) | FFT (s) | isosurface (s) | total (s) | triangles | "
              "bands 0..b exact (s) |\n|---|---|---|---|---|---|---|---|---|\n");
  for (const int b : levels) {
    double best_w = 1e30, best_f = 1e30, best_i = 1e30;
    std::size_t triangles = 0;
    int grid = 0;
    for (int r = 0; r < repeat; ++r) {
      ReconstructOptions o;
      o.band = b;
      auto rec = reconstruct(*bands, o);
      if (!rec) {
        std::fprintf(stderr, "recon_bench: %s\n", rec.error().message.c_str());
        return 1;
      }
      best_w = std::min(best_w, rec->timings.window_seconds);
      best_f = std::min(best_f, rec->timings.fft_seconds);
      best_i = std::min(best_i, rec->isosurface.seconds);
      triangles = rec->mesh.triangles.size();
      grid = rec->timings.grid;
    }
    double exact = 0;
    for (int i = 0; i <= b; ++i) exact += band_seconds[static_cast<std::size_t>(i)];
    std::printf("| %d | %zu | %d³ | %.4f | %.4f | %.4f | %.4f | %zu | %.2f |\n", b, cumulative_size(b), grid, best_w,
                best_f, best_i, best_w + best_f + best_i, triangles, exact);
  }
  return 0;
}

struct Variant {
  Window window;
  double parameter;
};

std::string variant_name(const Variant& v) {
  if (v.window == Window::kNone) return "none";
  char name[48];
  std::snprintf(name, sizeof name, "%s %g%s", to_string(v.window), v.parameter,
                v.window == kDefaultWindow && v.parameter == default_window_parameter(v.window) ? " (default)" : "");
  return name;
}

constexpr Variant kVariants[] = {{Window::kNone, 0},        {Window::kLanczos, 1},    {Window::kLanczos, 0.5},
                                 {Window::kLanczos, 0.25},  {Window::kGaussian, 0.5}, {Window::kGaussian, 0.7}};

Result<Reconstruction> reconstruct_with(const ModelBands& bands, int b, const Variant& v) {
  ReconstructOptions o;
  o.band = b;
  o.window = v.window;
  o.window_parameter = v.parameter;
  return reconstruct(bands, o);
}

int quality(const std::vector<std::string>& paths, const std::vector<int>& levels, int scan_to) {
  const int top = std::max(*std::max_element(levels.begin(), levels.end()), scan_to);
  std::string summary =
      "| mesh | window | bands 4..SCAN with a wrong component count | mean Chamfer, bands 8..SCAN | max Hausdorff, bands 8..SCAN |\n"
      "|---|---|---|---|---|\n";
  for (std::size_t at; (at = summary.find("SCAN")) != std::string::npos;) summary.replace(at, 4, std::to_string(scan_to));
  for (const auto& path : paths) {
    auto solid = load_solid(path);
    if (!solid) {
      std::fprintf(stderr, "recon_bench: %s\n", solid.error().message.c_str());
      return 1;
    }
    const std::string name = std::filesystem::path(path).filename().string();
    auto frame = ModelFrame::around(bounding_box(solid->mesh));
    const Clock::time_point start = Clock::now();
    auto bands = compute_bands(solid->mesh, *frame, top);
    if (!bands) return 1;
    std::printf("\n%s (%zu triangles, %zu components; bands 0..%d in %.1f s)\n\n", name.c_str(),
                solid->mesh.triangles.size(), solid->report.components, top, seconds_since(start));
    std::printf("| band | window | Hausdorff | Chamfer | volume error | area error | triangles | components |\n"
                "|---|---|---|---|---|---|---|---|\n");
    for (const int b : levels) {
      for (const Variant& v : kVariants) {
        auto rec = reconstruct_with(*bands, b, v);
        if (!rec) return 1;
        if (rec->mesh.triangles.empty()) {
          std::printf("| %d | %s | (empty) | | | | 0 | 0 |\n", b, variant_name(v).c_str());
          continue;
        }
        auto lod = make_solid(rec->mesh, "lod");
        auto c = compare_meshes(rec->mesh, solid->mesh);
        if (!c) return 1;
        std::printf("| %d | %s | %.5f | %.5f | %+.2f %% | %+.2f %% | %zu | %s |\n", b, variant_name(v).c_str(),
                    c->hausdorff_relative, c->chamfer_relative, 100 * c->volume_error, 100 * c->area_error,
                    rec->mesh.triangles.size(), lod ? std::to_string(lod->report.components).c_str() : "INVALID");
      }
    }
    std::fflush(stdout);
    // Every band of the scan range, fewer samples: topology changes and averages.
    for (const Variant& v : kVariants) {
      std::string wrong;
      double chamfer_sum = 0, hausdorff_max = 0;
      int counted = 0;
      for (int b = 4; b <= scan_to; ++b) {
        auto rec = reconstruct_with(*bands, b, v);
        if (!rec) return 1;
        if (rec->mesh.triangles.empty()) {
          wrong += " " + std::to_string(b) + "(empty)";
          continue;
        }
        auto lod = make_solid(rec->mesh, "lod");
        if (!lod || lod->report.components != solid->report.components) {
          wrong += " " + std::to_string(b) + (lod ? "(" + std::to_string(lod->report.components) + ")" : "(invalid)");
        }
        if (b >= 8) {
          auto c = compare_meshes(rec->mesh, solid->mesh, {.samples = 3000});
          if (!c) return 1;
          chamfer_sum += c->chamfer_relative;
          hausdorff_max = std::max(hausdorff_max, c->hausdorff_relative);
          ++counted;
        }
      }
      char line[512];
      std::snprintf(line, sizeof line, "| %s | %s | %s | %.5f | %.5f |\n", name.c_str(), variant_name(v).c_str(),
                    wrong.empty() ? "none" : wrong.c_str(), counted ? chamfer_sum / counted : 0.0, hausdorff_max);
      summary += line;
    }
  }
  std::printf("\nTopology and averages over every band (3000 samples per surface; component counts in "
              "parentheses):\n\n%s",
              summary.c_str());
  return 0;
}

// Pinsky's phenomenon on a ball: χ_b at the centre, per window, over bands 4..top.
int pinsky(const std::string& path, int top) {
  auto solid = load_solid(path);
  if (!solid) return 1;
  auto frame = ModelFrame::around(bounding_box(solid->mesh));
  auto bands = compute_bands(solid->mesh, *frame, top);
  if (!bands) return 1;
  const BoundingBox box = bounding_box(solid->mesh);
  std::printf("\nValue of chi_b at the centre of %s (1 inside; the level is 1/2), bands 4..%d:\n\n"
              "| window | min | at band | max | min over bands %d..%d |\n|---|---|---|---|---|\n",
              std::filesystem::path(path).filename().string().c_str(), top, top / 2, top);
  for (const Variant& v : kVariants) {
    double lo = 1e30, hi = -1e30, lo_high = 1e30;
    int at = 0;
    for (int b = 4; b <= top; ++b) {
      ReconstructOptions o;
      o.band = b;
      o.window = v.window;
      o.window_parameter = v.parameter;
      auto field = sample_indicator(*bands, o);
      if (!field) return 1;
      // Trilinear value at the solid's bounding-box centre.
      const Vec3 u = (1.0 / field->spacing()) * (box.centre() - field->origin());
      const int x = static_cast<int>(u.x), y = static_cast<int>(u.y), z = static_cast<int>(u.z);
      const double fx = u.x - x, fy = u.y - y, fz = u.z - z;
      double value = 0;
      for (int c = 0; c < 8; ++c) {
        const double w = ((c & 1) ? fx : 1 - fx) * ((c & 2) ? fy : 1 - fy) * ((c & 4) ? fz : 1 - fz);
        value += w * field->at(x + (c & 1), y + ((c >> 1) & 1), z + ((c >> 2) & 1));
      }
      if (value < lo) lo = value, at = b;
      hi = std::max(hi, value);
      if (b >= top / 2) lo_high = std::min(lo_high, value);
    }
    std::printf("| %s | %.3f | %d | %.3f | %.3f |\n", variant_name(v).c_str(), lo, at, hi, lo_high);
  }
  return 0;
}

}  // namespace

int main(int argc, char** argv) {
  const std::string source = CHIHAT_SOURCE_DIR;
  std::vector<std::string> meshes;
  std::vector<int> levels;  // --bands; empty: the mode's default
  bool quality_mode = false;
  int repeat = 3;
  CLI::App app{"recon_bench: reconstruction time per level, or its quality (--quality)"};
  app.add_flag("--quality", quality_mode, "Quality tables instead of timings");
  app.add_option("--mesh", meshes, "A mesh (repeatable)")
      ->expected(1)
      ->multi_option_policy(CLI::MultiOptionPolicy::TakeAll);
  app.add_option("--bands", levels, "Comma-separated levels (default 8,16,32,64; --quality 8,16,32,48)")->delimiter(',');
  app.add_option("--repeat", repeat, "Timed runs per level (at least 1)")->capture_default_str();
  if (const auto status = chihat::bench::parse_command_line(app, argc, argv)) return *status;
  repeat = std::max(1, repeat);
  if (quality_mode) {
    if (meshes.empty()) {
      for (const char* name : {"icosphere2.off", "torus-32x16.off", "polycube-t.off", "knight-1k.ply",
                               "plate-holes-1k.ply", "spot-6k.ply"}) {
        meshes.push_back(source + "/tests/data/reference/" + name);
      }
    }
    if (const int rc = quality(meshes, levels.empty() ? std::vector<int>{8, 16, 32, 48} : levels, 32); rc != 0) {
      return rc;
    }
    return pinsky(source + "/tests/data/reference/icosphere2.off", 64);
  }
  if (meshes.empty()) meshes.push_back(source + "/tests/data/reference/knight-1k.ply");
  return timing(meshes.front(), levels.empty() ? std::vector<int>{8, 16, 32, 64} : levels, repeat);
}
