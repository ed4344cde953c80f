// cache_bench: the coefficient cache on real meshes — time to compute bands 0..B, to serve them
// again from memory and from disk, and an incremental edit of ~1% of the triangles against a
// recomputation from scratch.
//
// Usage: cache_bench [--meshes DIR] [--budget S] [--bands B,B,...] [--edit-band B] [MESH.ply ...]
// Default meshes: knight-1k, bob-11k, armadillo-86k from ../shared/meshes; bands 8,16,32,64.
//
// The exact engine costs ~2-4 ns per triangle·coefficient per core, so large B on large meshes
// takes minutes to hours. Within --budget seconds of computing per mesh the bands are really
// computed; beyond it the time is extrapolated from the measured cost per triangle·coefficient
// and printed with a '~' (estimate). Serving times are always measured: for bands that were not
// computed, band-sized placeholder values are stored through CoefficientCache::put (serving cost
// does not depend on the values) and the row says so. Disk reads hit the OS page cache (files
// just written), so they measure the cache's decode + checksum path, not the device.
#include <unistd.h>

#include <tbb/task_arena.h>

#include <algorithm>
#include <chrono>
#include <cstdio>
#include <cstdlib>
#include <filesystem>
#include <limits>
#include <numeric>
#include <random>
#include <string>
#include <thread>
#include <vector>

#include "bench_cli.hpp"
#include "chihat/bands/bands.hpp"
#include "chihat/store/coefficient_cache.hpp"
#include "chihat/mesh/content_hash.hpp"
#include "chihat/exact/exact_frame_engine.hpp"
#include "chihat/mesh/mesh_check.hpp"
#include "chihat/store/model_edit.hpp"
#include "chihat/exact/model_frame.hpp"
#include "chihat/spectrum/spectrum_engine.hpp"
#include "support/temp_dir.hpp"

namespace {

using Clock = std::chrono::steady_clock;
using namespace chihat;

// The solid in `path`, or nullptr after saying on stderr why it is skipped.
std::shared_ptr<const TriangleMesh> load_bench_solid(const std::filesystem::path& path) {
  auto solid = load_solid(path);
  if (!solid) {
    std::fprintf(stderr, "%s: %s\n", path.filename().c_str(), solid.error().message.c_str());
    return nullptr;
  }
  return std::make_shared<const TriangleMesh>(std::move(solid->mesh));
}

double seconds_since(Clock::time_point t0) { return std::chrono::duration<double>(Clock::now() - t0).count(); }

std::string format_seconds(double s, bool estimate) {
  char buffer[32];
  if (s < 1e-3) {
    std::snprintf(buffer, sizeof buffer, "%s%.0f us", estimate ? "~" : "", s * 1e6);
  } else if (s < 1) {
    std::snprintf(buffer, sizeof buffer, "%s%.1f ms", estimate ? "~" : "", s * 1e3);
  } else if (s < 600) {
    std::snprintf(buffer, sizeof buffer, "%s%.2f s", estimate ? "~" : "", s);
  } else {
    std::snprintf(buffer, sizeof buffer, "%s%.1f min", estimate ? "~" : "", s / 60);
  }
  return buffer;
}

// Seconds per triangle·coefficient of fourier_coefficients on this mesh, all threads, from a
// sample of wavenumbers spread over bands 0..max_band.
double sample_cost(const ExactTransform& transform, const ModelFrame& frame, int max_band, std::size_t triangles) {
  std::vector<Wavenumber> all;
  for (int b = max_band - 3; b <= max_band; ++b) {
    const auto ks = band_wavenumbers(b);
    all.insert(all.end(), ks.begin(), ks.end());
  }
  const std::size_t want = std::clamp<std::size_t>(30'000'000 / std::max<std::size_t>(triangles, 1), 64, 20'000);
  std::vector<Wavenumber> sample;
  std::mt19937_64 rng(7);
  std::uniform_int_distribution<std::size_t> pick(0, all.size() - 1);
  for (std::size_t i = 0; i < want; ++i) sample.push_back(all[pick(rng)]);
  const auto t0 = Clock::now();
  const auto values = fourier_coefficients(transform, frame, sample);
  const double s = seconds_since(t0);
  if (values.empty()) return 0;
  return s / (static_cast<double>(triangles) * static_cast<double>(sample.size()));
}

// Vertices spread over the mesh whose incident triangles make up ~fraction of all, each moved by
// a thousandth of its shortest edge (the solid stays valid).
MeshEdit one_percent_edit(const TriangleMesh& mesh, double fraction) {
  std::vector<double> shortest(mesh.vertices.size(), std::numeric_limits<double>::infinity());
  std::vector<int> valence(mesh.vertices.size(), 0);
  for (const Triangle& t : mesh.triangles) {
    for (int j = 0; j < 3; ++j) {
      const double e = norm(mesh.vertices[t[j]] - mesh.vertices[t[(j + 1) % 3]]);
      shortest[t[j]] = std::min(shortest[t[j]], e);
      shortest[t[(j + 1) % 3]] = std::min(shortest[t[(j + 1) % 3]], e);
      ++valence[t[j]];
    }
  }
  const std::size_t target = static_cast<std::size_t>(fraction * static_cast<double>(mesh.triangles.size()));
  const std::size_t stride = 13;  // spread out so neighbourhoods rarely overlap
  MeshEdit edit;
  std::size_t incident = 0;
  for (std::size_t v = 5; v < mesh.vertices.size() && incident < target; v += stride) {
    if (valence[v] == 0) continue;
    edit.moved_vertices.push_back({static_cast<std::uint32_t>(v), mesh.vertices[v] + 1e-3 * shortest[v] * Vec3{0.6, -0.48, 0.64}});
    incident += static_cast<std::size_t>(valence[v]);
  }
  return edit;
}

// One fill of bands 0..B of a whole model, two ways (the table of docs/PERFORMANCE.md §cache):
// "before" = the exact frame engine band by band (PlannerOptions::spectrum_tolerance = 0), measured
// when the sampled cost says it fits the budget, else extrapolated from a timed sample of band B
// (ns per pair there, times every pair of bands 0..B); "after" = the default cache, whose cost
// model picks the exact engine or one SpectrumEngine run. Max error of "after" against the exact
// engine on bands 0, 1, B/2 and B (a sample of 64..4000 wavenumbers each, ~2e7 pairs).
void fill_rows(const std::string& name, const ModelSource& source, const std::vector<int>& targets, double budget) {
  const TriangleMesh& mesh = *source.mesh;
  const std::size_t tris = mesh.triangles.size();
  for (int B : targets) {
    const ExactFrameEngine exact(mesh, source.frame, B);
    std::vector<Wavenumber> sample = band_wavenumbers(B);
    std::mt19937_64 rng(11);
    std::shuffle(sample.begin(), sample.end(), rng);
    sample.resize(std::min<std::size_t>(sample.size(), std::max<std::size_t>(64, 20'000'000 / std::max<std::size_t>(tris, 1))));
    auto t0 = Clock::now();
    (void)exact.coefficients(sample);
    const double per_pair = seconds_since(t0) / (static_cast<double>(tris) * static_cast<double>(sample.size()));
    double before = per_pair * static_cast<double>(tris) * static_cast<double>(cumulative_size(B));
    bool before_estimated = true;
    if (before <= budget) {
      CacheOptions o;
      o.planner.spectrum_tolerance = 0;
      CoefficientCache cache(o);
      t0 = Clock::now();
      auto r = cache.bands(source, 0, B);
      before = seconds_since(t0);
      before_estimated = !r;
    }
    CoefficientCache cache(CacheOptions{});
    t0 = Clock::now();
    auto after = cache.bands(source, 0, B);
    const double after_s = seconds_since(t0);
    if (!after) {
      std::fprintf(stderr, "%s: %s\n", name.c_str(), after.error().message.c_str());
      continue;
    }
    const CacheStats st = cache.stats();
    const double vf = exact.coefficients(band_wavenumbers(0))[0].real();
    double worst = 0;
    for (int b : {0, 1, B / 2, B}) {
      std::vector<Wavenumber> ks = band_wavenumbers(b);
      std::vector<std::size_t> idx(ks.size());
      std::iota(idx.begin(), idx.end(), std::size_t{0});
      std::shuffle(idx.begin(), idx.end(), rng);
      idx.resize(std::min<std::size_t>(idx.size(), std::clamp<std::size_t>(20'000'000 / std::max<std::size_t>(tris, 1), 64, 4000)));
      std::vector<Wavenumber> pick;
      for (std::size_t i : idx) pick.push_back(ks[i]);
      const auto want = exact.coefficients(pick);
      for (std::size_t j = 0; j < idx.size(); ++j) {
        worst = std::max(worst, std::abs((*after)[static_cast<std::size_t>(b)]->values[idx[j]] - want[j]) / vf);
      }
    }
    // The planner's cost model's view of the same choice (nominal constants, not calibrated).
    const CostModel cost;
    double model_exact = 1e-9 * static_cast<double>(tris) * cost.frame_build_ns_per_triangle;
    const int threads = tbb::this_task_arena::max_concurrency();
    for (int b = 1; b <= B; ++b) model_exact += cost.exact_band_seconds(tris, b, threads);
    const double model_spectrum = cost.spectrum_scale * SpectrumEngine().estimated_seconds(mesh, source.frame, B, 0);
    std::printf("%-18s %7zu %4d %8zu | %11s %11s %8.1fx | %-8s | %.1e | %5.1f ns/pair | %9s %9s\n", name.c_str(),
                tris, B, cumulative_size(B), format_seconds(before, before_estimated).c_str(),
                format_seconds(after_s, false).c_str(), before / after_s, st.spectrum_fills ? "spectrum" : "exact",
                worst, per_pair * 1e9, format_seconds(model_exact, false).c_str(),
                format_seconds(model_spectrum, false).c_str());
  }
}

void fill_placeholders(CoefficientCache& cache, const ModelKey& key, int from, int to) {
  for (int b = from; b <= to; ++b) {
    auto v = std::make_shared<BandValues>();
    v->band = b;
    v->values.assign(band_size(b), std::complex<double>(1e-3, -1e-3));
    if (auto r = cache.put(key, v); !r) std::fprintf(stderr, "put: %s\n", r.error().message.c_str());
  }
}

// --fill: the fill table of every mesh (bands 0..B, exact engine vs the cache's cost model).
int fill_table(const std::vector<std::string>& names, const std::filesystem::path& dir, const std::vector<int>& targets,
               double budget) {
  std::printf("fill bands 0..B of a whole model: exact frame engine (before) vs the cache's cost model (after); "
              "%u hardware threads, '~' = extrapolated\n",
              std::max(1u, std::thread::hardware_concurrency()));
  std::printf("%-18s %7s %4s %8s | %11s %11s %9s | %-8s | %-7s | %s | %s\n", "mesh", "tris", "B", "coefs", "before",
              "after", "speedup", "path", "max err", "exact/pair (band B)", "model: exact  spectrum");
  for (const std::string& name : names) {
    const auto mesh = load_bench_solid(dir / name);
    if (!mesh) continue;
    auto frame = ModelFrame::around(bounding_box(*mesh));
    if (!frame) continue;
    auto source = make_model_source(mesh, *frame);
    if (!source) continue;
    fill_rows(name, *source, targets, budget);
  }
  return 0;
}

}  // namespace

// Over 150 lines: one pass per mesh measures compute, memory, disk and the edit rows from the
// same cache directory and cost estimate, which a split would have to hand around as a dozen
// parameters.
int main(int argc, char** argv) {
  std::setvbuf(stdout, nullptr, _IOLBF, 0);  // rows appear as they are measured, also in a pipe
  std::filesystem::path dir = std::filesystem::path(CHIHAT_SOURCE_DIR) / ".." / "shared" / "meshes";
  double budget = 30;
  std::vector<int> targets{8, 16, 32, 64};
  int edit_band = 16;
  bool fill_only = false;
  std::vector<std::string> names;
  CLI::App app{"cache_bench: the coefficient cache's fills, hits and edits on real meshes"};
  app.add_option("--meshes", dir, "Directory of the meshes named")->capture_default_str();
  app.add_option("--budget", budget, "Seconds per measurement")->capture_default_str();
  app.add_option("--bands", targets, "Comma-separated target bands")->delimiter(',')->capture_default_str();
  app.add_option("--edit-band", edit_band, "Band of the edit rows")->capture_default_str();
  app.add_flag("--fill", fill_only, "Only the fill table (bands 0..B, exact engine vs the cache's cost model)");
  app.add_option("meshes", names, "MESH.ply files (default: knight-1k, bob-11k, armadillo-86k)");
  if (const auto status = chihat::bench::parse_command_line(app, argc, argv)) return *status;
  if (names.empty()) names = {"knight-1k.ply", "bob-11k.ply", "armadillo-86k.ply"};
  std::sort(targets.begin(), targets.end());
  if (targets.empty() || targets.front() < 0 || targets.back() > kMaxSupportedBand || edit_band < 0 ||
      edit_band > kMaxSupportedBand) {
    std::fprintf(stderr, "cache_bench: bands must lie in 0..%d\n", kMaxSupportedBand);
    return 2;
  }
  const int max_band = targets.back();
  const chihat::test::TempDir cache_root("chihat-cache-bench-");  // removed with its band files at exit
  if (fill_only) return fill_table(names, dir, targets, budget);

  std::printf("coefficient cache: %u hardware threads, compute budget %.0f s per mesh ('~' = extrapolated)\n",
              std::max(1u, std::thread::hardware_concurrency()), budget);
  std::printf("%-18s %7s %4s %8s | %11s %11s %11s | %9s | %s\n", "mesh", "tris", "B", "coefs", "compute", "memory",
              "disk", "disk MB", "note");

  struct EditRow {
    std::string name;
    std::size_t triangles, touched;
    double update, recompute, error;
    bool recompute_estimated;
  };
  std::vector<EditRow> edits;

  for (const std::string& name : names) {
    const auto mesh = load_bench_solid(dir / name);
    if (!mesh) continue;
    const std::size_t tris = mesh->triangles.size();
    auto frame = ModelFrame::around(bounding_box(*mesh));
    if (!frame) continue;
    auto t_hash = Clock::now();
    auto source = make_model_source(mesh, *frame);
    const double hash_seconds = seconds_since(t_hash);
    if (!source) continue;
    const ModelKey key = model_key(*source);

    std::vector<std::uint32_t> all(tris);
    for (std::size_t i = 0; i < tris; ++i) all[i] = static_cast<std::uint32_t>(i);
    const ExactTransform whole(*mesh, all, frame->centre());
    double cost = sample_cost(whole, *frame, max_band, tris);

    // The largest band whose cumulative cost fits the budget (by the sample), computed for real.
    int computed_to = -1;
    while (computed_to < max_band &&
           cost * static_cast<double>(tris) * static_cast<double>(cumulative_size(computed_to + 1)) <= budget) {
      ++computed_to;
    }
    const std::filesystem::path disk_dir = cache_root / name;
    CacheOptions options;
    options.disk_directory = disk_dir;
    options.memory_budget_bytes = std::size_t{2} << 30;
    options.disk_budget_bytes = std::uint64_t{16} << 30;
    std::vector<double> done_at(static_cast<std::size_t>(max_band) + 1, 0);
    {
      CoefficientCache cache(options);
      if (computed_to >= 0) {
        const auto t0 = Clock::now();
        auto r = cache.bands(*source, 0, computed_to,
                             [&](int b, BandOrigin) { done_at[static_cast<std::size_t>(b)] = seconds_since(t0); });
        if (!r) {
          std::fprintf(stderr, "%s: %s\n", name.c_str(), r.error().message.c_str());
          continue;
        }
        // The real run is a better cost than the sample (it includes the cache's own overheads).
        if (computed_to >= 8) {
          cost = done_at[static_cast<std::size_t>(computed_to)] /
                 (static_cast<double>(tris) * static_cast<double>(cumulative_size(computed_to)));
        }
      }
      fill_placeholders(cache, key, computed_to + 1, max_band);
    }
    const double measured_at = computed_to >= 0 ? done_at[static_cast<std::size_t>(computed_to)] : 0;
    auto compute_time = [&](int b, bool& estimated) {
      estimated = b > computed_to;
      if (!estimated) return done_at[static_cast<std::size_t>(b)];
      const double rest = static_cast<double>(cumulative_size(b)) -
                          (computed_to >= 0 ? static_cast<double>(cumulative_size(computed_to)) : 0.0);
      return measured_at + cost * static_cast<double>(tris) * rest;
    };

    for (int b : targets) {
      bool estimated = false;
      const double compute = compute_time(b, estimated);
      // Memory: a warm cache serving the range (the first pass loads it, the second is timed).
      double memory = 0, disk = 0;
      std::uint64_t disk_bytes = 0;
      {
        CoefficientCache cold(options);
        auto t0 = Clock::now();
        auto from_disk = cold.bands(*source, 0, b);
        disk = seconds_since(t0);
        const CacheStats st = cold.stats();
        if (!from_disk || st.computed_bands != 0) std::fprintf(stderr, "%s: disk pass computed or failed\n", name.c_str());
        t0 = Clock::now();
        auto from_memory = cold.bands(*source, 0, b);
        memory = seconds_since(t0);
        if (!from_memory) std::fprintf(stderr, "%s: memory pass failed\n", name.c_str());
        for (int i = 0; i <= b; ++i) {
          std::error_code ec;
          disk_bytes += std::filesystem::file_size(disk_dir / (key.digest() + "-" + std::to_string(i) + ".chb"), ec);
        }
      }
      std::string note;
      if (estimated) note = "compute extrapolated from bands 0.." + std::to_string(computed_to) + "; served values are placeholders";
      std::printf("%-18s %7zu %4d %8zu | %11s %11s %11s | %9.2f | %s\n", name.c_str(), tris, b, cumulative_size(b),
                  format_seconds(compute, estimated).c_str(), format_seconds(memory, false).c_str(),
                  format_seconds(disk, false).c_str(), static_cast<double>(disk_bytes) / 1e6, note.c_str());
    }
    std::printf("%-18s content hash %.1f ms, %.1f ns per triangle-coefficient (all threads)\n", "",
                hash_seconds * 1e3, cost * 1e9);

    // Incremental edit of ~1% of the triangles against recomputing bands 0..edit_band.
    const MeshEdit edit = one_percent_edit(*mesh, 0.01);
    auto edited = apply_edit(*mesh, edit);
    if (!edited) {
      std::fprintf(stderr, "%s: edit: %s\n", name.c_str(), edited.error().message.c_str());
      continue;
    }
    const std::size_t touched = touched_triangles(*mesh, edit).size();
    std::vector<BandPtr> old_bands;
    {
      CoefficientCache cache(options);
      auto r = cache.bands(*source, 0, edit_band);  // from disk: real values up to computed_to
      if (!r) continue;
      old_bands = *r;
    }
    auto t0 = Clock::now();
    auto updated = update_bands(*mesh, *edited, edit, *frame, old_bands);
    const double update = seconds_since(t0);
    if (!updated) {
      std::fprintf(stderr, "%s: update: %s\n", name.c_str(), updated.error().message.c_str());
      continue;
    }
    EditRow row{name, tris, touched, update, 0, -1, false};
    const double recompute_estimate = cost * static_cast<double>(edited->triangles.size()) *
                                      static_cast<double>(cumulative_size(edit_band));
    if (recompute_estimate <= budget && edit_band <= computed_to) {
      std::vector<std::uint32_t> all_new(edited->triangles.size());
      for (std::size_t i = 0; i < all_new.size(); ++i) all_new[i] = static_cast<std::uint32_t>(i);
      t0 = Clock::now();
      const ExactTransform fresh(*edited, all_new, frame->centre());
      double worst = 0;
      std::vector<std::vector<std::complex<double>>> scratch;
      for (int b = 0; b <= edit_band; ++b) scratch.push_back(fourier_coefficients(fresh, *frame, band_wavenumbers(b)));
      row.recompute = seconds_since(t0);
      for (int b = 0; b <= edit_band; ++b) {
        for (std::size_t i = 0; i < scratch[b].size(); ++i) {
          worst = std::max(worst, std::abs(scratch[b][i] - (*updated)[b]->values[i]));
        }
      }
      const double l = frame->period();
      row.error = worst / (whole.volume() / (l * l * l));
    } else {
      row.recompute = recompute_estimate;
      row.recompute_estimated = true;
    }
    edits.push_back(row);
  }

  std::printf("\nincremental edit: ~1%% of the triangles (moved vertices), bands 0..%d (%zu coefficients)\n", edit_band,
              cumulative_size(edit_band));
  std::printf("%-18s %7s %8s | %11s %11s %9s | %s\n", "mesh", "tris", "touched", "update", "recompute", "speedup",
              "max |update - scratch| / (V/L^3)");
  for (const EditRow& e : edits) {
    char error[32] = "n/a (not recomputed)";
    if (e.error >= 0) std::snprintf(error, sizeof error, "%.2e", e.error);
    std::printf("%-18s %7zu %8zu | %11s %11s %8.0fx | %s\n", e.name.c_str(), e.triangles, e.touched,
                format_seconds(e.update, false).c_str(), format_seconds(e.recompute, e.recompute_estimated).c_str(),
                e.recompute / e.update, error);
  }
  return 0;
}
