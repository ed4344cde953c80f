// recon_bench: levels of detail, timed and measured.
//
//   recon_bench [--mesh FILE] [--bands 8,16,32,64] [--repeat R] [--bands-file CACHE.chb]
//       Reconstruction time per level (window + placement, FFT, isosurface, separately) on a real
//       mesh, one thread: the reference transform (a full n³ c2r, planned per call) and the
//       pruned one (cached plans) alternately in the same run, the largest vertex difference
//       between their levels, then the simplification and the normals. When the bands are
//       computed (not read from CACHE), their ExactFrameEngine time is the last column.
//   recon_bench --simplify [--mesh FILE]... [--bands 16,32,48] [--errors 0.1,0.25,0.5] [--bands-file DIR]
//       The simplification's error target (docs/reconstruction.md, "Simplification"): per mesh,
//       band and target, triangles and the distances to the original against the unsimplified
//       level's.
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
#include <optional>
#include <string>
#include <vector>

#include "bench_cli.hpp"
#include "chihat/bands/band_file.hpp"
#include "chihat/bands/bands.hpp"
#include "chihat/mesh/mesh_check.hpp"
#include "chihat/mesh/mesh_distance.hpp"
#include "chihat/recon/reconstruct.hpp"

namespace {

using namespace chihat;
using Clock = std::chrono::steady_clock;

double seconds_since(Clock::time_point start) { return std::chrono::duration<double>(Clock::now() - start).count(); }

// The mesh as a solid, or nullopt after printing why not.
std::optional<SolidMesh> load_mesh(const std::string& path) {
  auto solid = load_solid(path);
  if (!solid) {
    std::fprintf(stderr, "recon_bench: %s\n", solid.error().message.c_str());
    return std::nullopt;
  }
  return std::move(*solid);
}

// Bands 0..top of a mesh: read from `cache` when it holds enough of them, else computed
// (ExactFrameEngine, all threads) and written there. `seconds_per_band` gets each band's time
// when computed (empty when read).
Result<ModelBands> bands_for(const TriangleMesh& mesh, int top, const std::string& cache,
                             std::vector<double>* seconds_per_band) {
  if (!cache.empty() && std::filesystem::exists(cache)) {
    auto loaded = load_bands(cache);
    if (loaded && loaded->max_band() >= top) return loaded;
  }
  auto frame = ModelFrame::around(bounding_box(mesh));
  if (!frame) return frame.error();
  auto bands = compute_bands(mesh, *frame, top, {}, [&](int, std::size_t, double s) {
    if (seconds_per_band) seconds_per_band->push_back(s);
  });
  if (bands && !cache.empty()) {
    if (auto saved = save_bands(*bands, cache, BandEncoding::kFloat64); !saved) return saved.error();
  }
  return bands;
}

// Where a mesh's bands 0..top are kept between runs: DIR/STEM-TOP.chb (none without a DIR).
std::string band_cache(const std::string& dir, const std::string& path, int top) {
  if (dir.empty()) return {};
  return dir + "/" + std::filesystem::path(path).stem().string() + "-" + std::to_string(top) + ".chb";
}

struct Timed {
  double window = 1e30, fft = 1e30, iso = 1e30;
  double total() const { return window + fft + iso; }
};

// Per level: the reference transform (one full n³ c2r per call) and the pruned one with cached
// plans, run alternately (best of R each, so the machine's load hits both alike); the geometry
// of the two must agree; then simplification and normals on the pruned level.
int timing(const std::string& path, const std::vector<int>& levels, int repeat, const std::string& cache) {
  auto solid = load_mesh(path);
  if (!solid) return 1;
  const int top = *std::max_element(levels.begin(), levels.end());
  std::vector<double> band_seconds;
  const Clock::time_point start = Clock::now();
  auto bands = bands_for(solid->mesh, top, cache, &band_seconds);
  if (!bands) {
    std::fprintf(stderr, "recon_bench: %s\n", bands.error().message.c_str());
    return 1;
  }
  std::printf("mesh %s: %zu triangles; bands 0..%d %s in %.2f s\n\n", path.c_str(), solid->mesh.triangles.size(), top,
              band_seconds.empty() ? "read" : "computed (ExactFrameEngine, all threads)", seconds_since(start));
  std::printf("One thread; best of %d, the two transforms alternating. Times in ms.\n\n", repeat);
  std::printf("| band | grid | full c2r: window / FFT / isosurface / total | pruned: window / FFT / isosurface / total "
              "| speed-up | max vertex difference (spacings) | triangles | simplified (ms) | triangles after | "
              "normals (ms) |%s\n|---|---|---|---|---|---|---|---|---|---|%s\n",
              band_seconds.empty() ? "" : " bands 0..b exact (s) |", band_seconds.empty() ? "" : "---|");
  for (const int b : levels) {
    Timed full, pruned;
    Result<Reconstruction> last_full = make_error(ErrorCode::kInternal, "not run");
    Result<Reconstruction> last_pruned = make_error(ErrorCode::kInternal, "not run");
    for (int r = 0; r < repeat; ++r) {
      for (const FieldTransform transform : {FieldTransform::kFull, FieldTransform::kPruned}) {
        ReconstructOptions o;
        o.band = b;
        o.transform = transform;
        o.normals = false;
        auto rec = reconstruct(*bands, o);
        if (!rec) {
          std::fprintf(stderr, "recon_bench: %s\n", rec.error().message.c_str());
          return 1;
        }
        Timed& t = transform == FieldTransform::kFull ? full : pruned;
        t.window = std::min(t.window, rec->timings.window_seconds);
        t.fft = std::min(t.fft, rec->timings.fft_seconds);
        t.iso = std::min(t.iso, rec->isosurface.seconds);
        (transform == FieldTransform::kFull ? last_full : last_pruned) = std::move(rec);
      }
    }
    // Same geometry: same triangles, vertices equal to rounding.
    double worst = 0;
    const TriangleMesh& a = last_full->mesh;
    const TriangleMesh& p = last_pruned->mesh;
    const bool same_topology = a.triangles == p.triangles && a.vertices.size() == p.vertices.size();
    if (same_topology) {
      for (std::size_t v = 0; v < a.vertices.size(); ++v) worst = std::max(worst, norm(a.vertices[v] - p.vertices[v]));
    }
    const double spacing = bands->frame.period() / last_pruned->timings.grid;
    double simplify_best = 1e30, normals_best = 1e30;
    std::size_t simplified_triangles = 0;
    for (int r = 0; r < repeat; ++r) {
      ReconstructOptions o;
      o.band = b;
      o.simplify = SimplifyOptions{};
      auto rec = reconstruct(*bands, o);
      if (!rec) {
        std::fprintf(stderr, "recon_bench: %s\n", rec.error().message.c_str());
        return 1;
      }
      simplify_best = std::min(simplify_best, rec->simplify->seconds);
      normals_best = std::min(normals_best, rec->normal_seconds);
      simplified_triangles = rec->mesh.triangles.size();
    }
    char exact[32] = "";
    if (!band_seconds.empty()) {
      double sum = 0;
      for (int i = 0; i <= b; ++i) sum += band_seconds[static_cast<std::size_t>(i)];
      std::snprintf(exact, sizeof exact, " %.2f |", sum);
    }
    char difference[32];
    if (same_topology) {
      std::snprintf(difference, sizeof difference, "%.1e", worst / spacing);
    } else {
      std::snprintf(difference, sizeof difference, "DIFFERENT MESH");
    }
    std::printf("| %d | %d³ | %.1f / %.1f / %.1f / **%.1f** | %.1f / %.1f / %.1f / **%.1f** | %.2f× | %s | %zu | %.1f | %zu | "
                "%.1f |%s\n",
                b, last_pruned->timings.grid, 1e3 * full.window, 1e3 * full.fft, 1e3 * full.iso, 1e3 * full.total(),
                1e3 * pruned.window, 1e3 * pruned.fft, 1e3 * pruned.iso, 1e3 * pruned.total(),
                full.total() / pruned.total(), difference, p.triangles.size(), 1e3 * simplify_best,
                simplified_triangles, 1e3 * normals_best, exact);
    std::fflush(stdout);
  }
  return 0;
}

// The simplification's error target by measurement: per mesh and band, the unsimplified
// level's Hausdorff and mean (Chamfer) distance to the original, then for each target (in grid
// spacings) the triangles left, both distances and their ratios to the unsimplified ones,
// whether the result passed the solid check at the first attempt, and its time.
int simplification(const std::vector<std::string>& paths, const std::vector<int>& levels,
                   const std::vector<double>& errors, const std::string& cache_dir) {
  const int top = *std::max_element(levels.begin(), levels.end());
  std::printf("| mesh | band | error target (h) | triangles | Hausdorff | mean distance | H / H₀ | mean / mean₀ | "
              "attempts | simplify (ms) | isosurface (ms) |\n|---|---|---|---|---|---|---|---|---|---|---|\n");
  for (const auto& path : paths) {
    auto solid = load_mesh(path);
    if (!solid) return 1;
    const std::string name = std::filesystem::path(path).stem().string();
    auto bands = bands_for(solid->mesh, top, band_cache(cache_dir, path, top), nullptr);
    if (!bands) return 1;
    for (const int b : levels) {
      ReconstructOptions o;
      o.band = b;
      o.normals = false;
      auto plain = reconstruct(*bands, o);
      if (!plain) return 1;
      auto c0 = compare_meshes(plain->mesh, solid->mesh, {.seed = 1});
      if (!c0) return 1;
      std::printf("| %s | %d | none | %zu | %.5f | %.6f | 1 | 1 | | | %.1f |\n", name.c_str(), b,
                  plain->mesh.triangles.size(), c0->hausdorff_relative, c0->chamfer_relative,
                  1e3 * plain->isosurface.seconds);
      for (const double e : errors) {
        o.simplify = SimplifyOptions{.error = e};
        auto r = reconstruct(*bands, o);
        if (!r) return 1;
        auto c = compare_meshes(r->mesh, solid->mesh, {.seed = 1});
        if (!c) return 1;
        std::printf("| %s | %d | %g | %zu | %.5f | %.6f | %.3f | %.3f | %d%s | %.1f | %.1f |\n", name.c_str(), b, e,
                    r->mesh.triangles.size(), c->hausdorff_relative, c->chamfer_relative,
                    c->hausdorff_relative / c0->hausdorff_relative, c->chamfer_relative / c0->chamfer_relative,
                    r->simplify->attempts, r->simplify->unsimplified ? " (unsimplified)" : "",
                    1e3 * r->simplify->seconds, 1e3 * r->isosurface.seconds);
      }
      std::fflush(stdout);
    }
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

int quality(const std::vector<std::string>& paths, const std::vector<int>& levels, int scan_to,
            const std::string& cache_dir) {
  const int top = std::max(*std::max_element(levels.begin(), levels.end()), scan_to);
  std::string summary =
      "| mesh | window | bands 4..SCAN with a wrong component count | mean Chamfer, bands 8..SCAN | max Hausdorff, bands 8..SCAN |\n"
      "|---|---|---|---|---|\n";
  for (std::size_t at; (at = summary.find("SCAN")) != std::string::npos;) summary.replace(at, 4, std::to_string(scan_to));
  for (const auto& path : paths) {
    auto solid = load_mesh(path);
    if (!solid) return 1;
    const std::string name = std::filesystem::path(path).filename().string();
    const Clock::time_point start = Clock::now();
    auto bands = bands_for(solid->mesh, top, band_cache(cache_dir, path, top), nullptr);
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
  bool quality_mode = false, simplify_mode = false;
  std::vector<double> errors{0.1, 0.2, 0.25, 0.35, 0.5};
  int repeat = 3;
  CLI::App app{"recon_bench: reconstruction time per level, or its quality (--quality)"};
  app.add_flag("--quality", quality_mode, "Quality tables instead of timings");
  app.add_flag("--simplify", simplify_mode, "Simplification: distances per error target instead of timings");
  app.add_option("--errors", errors, "--simplify: error targets in grid spacings")->delimiter(',');
  app.add_option("--mesh", meshes, "A mesh (repeatable)")
      ->expected(1)
      ->multi_option_policy(CLI::MultiOptionPolicy::TakeAll);
  app.add_option("--bands", levels, "Comma-separated levels (default 8,16,32,64; --quality 8,16,32,48)")->delimiter(',');
  app.add_option("--repeat", repeat, "Timed runs per level (at least 1)")->capture_default_str();
  std::string cache;
  app.add_option("--bands-file", cache,
                 "Timings: read the mesh's bands from this band file, or compute them and write it there");
  if (const auto status = chihat::bench::parse_command_line(app, argc, argv)) return *status;
  repeat = std::max(1, repeat);
  if (simplify_mode) {
    if (meshes.empty()) meshes.push_back(source + "/tests/data/reference/spot-6k.ply");
    // --bands-file names a directory of band files here (one per mesh, written when missing).
    return simplification(meshes, levels.empty() ? std::vector<int>{16, 32, 48} : levels, errors, cache);
  }
  if (quality_mode) {
    if (meshes.empty()) {
      for (const char* name : {"icosphere2.off", "torus-32x16.off", "polycube-t.off", "knight-1k.ply",
                               "plate-holes-1k.ply", "spot-6k.ply"}) {
        meshes.push_back(source + "/tests/data/reference/" + name);
      }
    }
    // --bands-file names a directory of band files here too.
    if (const int rc = quality(meshes, levels.empty() ? std::vector<int>{8, 16, 32, 48} : levels, 32, cache); rc != 0) {
      return rc;
    }
    return pinsky(source + "/tests/data/reference/icosphere2.off", 64);
  }
  if (meshes.empty()) meshes.push_back(source + "/tests/data/reference/knight-1k.ply");
  return timing(meshes.front(), levels.empty() ? std::vector<int>{8, 16, 32, 64} : levels, repeat, cache);
}
