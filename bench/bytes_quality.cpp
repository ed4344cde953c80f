// bytes_quality: bytes against distance to the original, per level of detail, for chihat's
// Fourier stream and the mesh codecs it competes with, all measured in the same run on the same
// mesh (docs/PERFORMANCE.md, "Bytes against quality").
//
//   bytes_quality [--mesh FILE]... [--bands 1,2,3,4,6,8,12,16,24,32,48] [--draco-bits 4,...,14]
//                 [--ratios 0.5,...,0.0001] [--simplify-bits 10,12] [--targets 0.1,...,0.002]
//                 [--mean-targets 0.01,...,0.0005] [--svg FILE] [--svg-mean FILE] [--samples N]
//                 [--no-unsimplified]
//
// Per mesh, one row per level of detail:
//  - chihat: bands 0..b (from SpectrumEngine at the server's tolerance, in the server's frame) in
//    float32 and in quantized16, each encoded, decoded and reconstructed as the client does by
//    default (kDefaultWindow, the grid rule, the isosurface simplified with SimplifyOptions{}),
//    and the isosurface before simplification; bytes = the band payloads, and apart from them
//    the framing: one chihat.v1 Band message and its WebSocket frame per band.
//  - Draco on the original: quantized to each --draco-bits, and lossless.
//  - meshoptimizer's simplifier (meshopt_simplify, no error bound) to each --ratios of the
//    triangles, then Draco at each --simplify-bits; "chain": a level's bytes plus those of every
//    coarser level at the same bits, what a stream of separate meshes sends to reach it (chihat's
//    bytes for band b include bands 0..b).
// Distances: compare_meshes (symmetric Hausdorff, and the mean of the two one-sided mean
// distances, relative to the original's bounding-box diagonal). "solid": make_solid accepts the
// result (closed, consistently oriented, edge-manifold, positive volume), with its components
// and genus. Then, per target distance, the bytes each method needs: its Pareto front (fewest
// bytes per distance), interpolated linearly in log bytes against log distance between the two
// front points around the target ("≤" where the method's smallest output already meets it, "—"
// where none does; a subset such as "solids" never below its whole). Tables are Markdown; the
// SVGs (log-log, one panel per mesh) are written by this program, by hand.
#include <meshoptimizer.h>

#include <algorithm>
#include <chrono>
#include <cmath>
#include <complex>
#include <cstdint>
#include <cstdio>
#include <filesystem>
#include <functional>
#include <optional>
#include <span>
#include <string>
#include <vector>

#include "bench_cli.hpp"
#include "chihat/bands/band_codec.hpp"
#include "chihat/bands/bands.hpp"
#include "chihat/bands/model_bands.hpp"
#include "chihat/mesh/draco_codec.hpp"
#include "chihat/mesh/mesh_check.hpp"
#include "chihat/mesh/mesh_distance.hpp"
#include "chihat/recon/reconstruct.hpp"
#include "chihat/spectrum/spectrum_engine.hpp"
#include "chihat/store/band_planner.hpp"
#include "chihat/wire/band.hpp"

namespace {

using namespace chihat;
using Clock = std::chrono::steady_clock;

double seconds_since(Clock::time_point start) { return std::chrono::duration<double>(Clock::now() - start).count(); }

// One measured output of one method.
struct Point {
  double bytes = 0;
  double hausdorff = 0, mean = 0;  // relative to the original's bounding-box diagonal
  bool solid = false;              // make_solid accepts the decoded mesh
};

// The points of one method on one mesh, in the order measured; `plotted`: drawn in the SVG.
// `superset`: the series this one's points are a subset of, or whose bytes it adds to (its
// bytes needed are never below the superset's; interpolation across the gaps of a sparser subset
// could say otherwise).
struct Series {
  std::string name;
  bool plotted = true;
  std::vector<Point> points;
  std::string superset = {};
};

struct MeshResult {
  std::string name;
  std::size_t triangles = 0;
  std::vector<Series> series;

  const Series& find(const std::string& series_name) const {
    return *std::find_if(series.begin(), series.end(), [&](const Series& s) { return s.name == series_name; });
  }
};

// The series every mesh has, by name (the summary and the plots look them up).
constexpr const char* kChihat32 = "chihat float32";
constexpr const char* kChihat16 = "chihat quantized16";
constexpr const char* kDraco = "Draco";
constexpr const char* kMeshopt = "meshopt + Draco";                // every ratio and bit depth
constexpr const char* kMeshoptSolid = "meshopt + Draco, solids";   // those make_solid accepts
// Each simplified level's bytes plus those of every coarser one at the same bit depth: what a
// stream of separate meshes sends to reach it, as chihat's bytes for band b include bands 0..b.
constexpr const char* kMeshoptChain = "meshopt + Draco, chain";

struct Flags {
  std::vector<std::string> meshes;
  std::vector<int> bands{1, 2, 3, 4, 6, 8, 12, 16, 24, 32, 48};
  std::vector<int> draco_bits{4, 5, 6, 7, 8, 9, 10, 11, 12, 14};
  std::vector<double> ratios{0.5, 0.25, 0.1, 0.05, 0.02, 0.01, 0.005, 0.002, 0.001, 0.0005, 0.0002, 0.0001};
  std::vector<int> simplify_bits{10, 12};
  std::vector<double> targets{0.1, 0.05, 0.02, 0.01, 0.005, 0.002};
  std::vector<double> mean_targets{0.01, 0.005, 0.002, 0.001, 0.0005};
  int draco_speed = 0;
  std::size_t samples = DistanceOptions{}.samples;
  bool unsimplified = true;
  std::string svg, svg_mean;
};

// "yes (c/g)" with components and genus when make_solid accepts the mesh, else "no".
std::string solid_summary(const TriangleMesh& mesh) {
  auto solid = make_solid(mesh, "level");
  if (!solid) return "no";
  return "yes (" + std::to_string(solid->report.components) + "/" + std::to_string(solid->report.genus) + ")";
}

// Bytes on a WebSocket connection for one binary message of `n` bytes from the server (RFC 6455:
// unmasked, 2-byte header, 2 or 8 more for the length beyond 125 or 65535).
std::size_t websocket_frame_bytes(std::size_t n) { return n + 2 + (n > 65535 ? 8 : n > 125 ? 2 : 0); }

// Framing of band b's message in a stream of `model_id`: the chihat.v1.ServerMessage carrying it
// and its WebSocket frame, less the payload itself.
Result<std::size_t> band_framing_bytes(const std::vector<std::complex<double>>& values, int b,
                                       BandEncoding encoding, const std::string& model_id) {
  v1::ServerMessage message;
  auto filled = wire::fill_band({.band = b, .values = values}, encoding, model_id, "", 1, *message.mutable_band());
  if (!filled) return filled.error();
  return websocket_frame_bytes(message.ByteSizeLong()) - message.band().payload().size();
}

// Bands 0..top of `solid` in the frame the server uses (ModelFrame::around its box), from the
// full-spectrum engine at the server's tolerance (SpectrumEngine, all |k|∞ <= top at once).
Result<ModelBands> spectrum_bands(const TriangleMesh& solid, int top) {
  auto frame = ModelFrame::around(bounding_box(solid));
  if (!frame) return frame.error();
  SpectrumOptions options;
  options.tolerance = PlannerOptions{}.spectrum_tolerance;
  const SpectrumEngine engine(options);
  auto grid = engine.coefficients(solid, *frame, top);
  if (!grid) return grid.error();
  ModelBands bands{.frame = *frame, .bands = {}};
  for (int b = 0; b <= top; ++b) {
    std::vector<std::complex<double>>& band = bands.bands.emplace_back();
    for (const Wavenumber& k : band_wavenumbers(b)) band.push_back(grid->at(k));
  }
  return bands;
}

// `bands` after a round trip through `encoding`: what a client holds.
Result<ModelBands> as_received(const ModelBands& bands, BandEncoding encoding) {
  ModelBands out{.frame = bands.frame, .bands = {}};
  for (int b = 0; b < bands.band_count(); ++b) {
    auto payload = encode_band(bands.bands[static_cast<std::size_t>(b)], encoding);
    if (!payload) return payload.error();
    auto values = decode_band(*payload, encoding, b);
    if (!values) return values.error();
    out.bands.push_back(std::move(*values));
  }
  return out;
}

// The distances of `approx` to `original`, and whether it is a solid (its components/genus in
// `solid_text`, when given).
Result<Point> measure(const TriangleMesh& approx, const TriangleMesh& original, double bytes,
                      const DistanceOptions& options, std::string* solid_text = nullptr) {
  auto c = compare_meshes(approx, original, options);
  if (!c) return c.error();
  const std::string solid = solid_summary(approx);
  if (solid_text) *solid_text = solid;
  return Point{.bytes = bytes, .hausdorff = c->hausdorff_relative, .mean = c->chamfer_relative,
               .solid = solid != "no"};
}

// meshoptimizer's simplifier on `mesh` down to about `ratio` of its triangles (no error bound;
// it stops short where it cannot collapse further), unused vertices dropped.
TriangleMesh meshopt_simplified(const TriangleMesh& mesh, double ratio) {
  std::vector<float> positions;
  positions.reserve(3 * mesh.vertices.size());
  for (const Vec3& v : mesh.vertices) {
    positions.insert(positions.end(), {static_cast<float>(v.x), static_cast<float>(v.y), static_cast<float>(v.z)});
  }
  std::vector<unsigned> indices;
  indices.reserve(3 * mesh.triangles.size());
  for (const Triangle& t : mesh.triangles) indices.insert(indices.end(), t.begin(), t.end());
  const std::size_t target = 3 * std::max<std::size_t>(4, static_cast<std::size_t>(ratio * mesh.triangles.size()));
  std::vector<unsigned> kept(indices.size());
  kept.resize(meshopt_simplify(kept.data(), indices.data(), indices.size(), positions.data(), mesh.vertices.size(),
                               3 * sizeof(float), target, 1.0f, 0, nullptr));
  std::vector<unsigned> remap(mesh.vertices.size());
  const std::size_t used = meshopt_optimizeVertexFetchRemap(remap.data(), kept.data(), kept.size(), mesh.vertices.size());
  TriangleMesh out;
  out.vertices.resize(used);
  meshopt_remapVertexBuffer(out.vertices.data(), mesh.vertices.data(), mesh.vertices.size(), sizeof(Vec3), remap.data());
  meshopt_remapIndexBuffer(kept.data(), kept.data(), kept.size(), remap.data());
  for (std::size_t i = 0; i + 2 < kept.size(); i += 3) out.triangles.push_back({kept[i], kept[i + 1], kept[i + 2]});
  return out;
}

std::string bytes_text(double bytes) {
  char s[32];
  if (bytes < 1e4) {
    std::snprintf(s, sizeof s, "%.0f", bytes);
  } else if (bytes < 1e6) {
    std::snprintf(s, sizeof s, "%.1f k", bytes / 1e3);
  } else {
    std::snprintf(s, sizeof s, "%.2f M", bytes / 1e6);
  }
  return s;
}

// The bytes `series` needs for `metric` <= target (see the header comment); `upper_bound` is set
// when its cheapest point already meets the target. nullopt when no point does.
std::optional<double> front_bytes(const Series& series, double Point::*metric, double target, bool& upper_bound) {
  std::vector<Point> sorted = series.points;
  std::sort(sorted.begin(), sorted.end(), [](const Point& a, const Point& b) { return a.bytes < b.bytes; });
  std::vector<Point> front;
  for (const Point& p : sorted) {
    if (front.empty() || p.*metric < front.back().*metric) front.push_back(p);
  }
  for (std::size_t i = 0; i < front.size(); ++i) {
    if (front[i].*metric > target) continue;
    upper_bound = i == 0;
    if (i == 0) return front[0].bytes;
    const Point& a = front[i - 1];
    const Point& b = front[i];
    const double t = std::log(target / a.*metric) / std::log(b.*metric / a.*metric);
    return std::exp(std::log(a.bytes) + t * std::log(b.bytes / a.bytes));
  }
  return std::nullopt;
}

// front_bytes of the series `name` of `mesh`, raised to its superset's where that is higher.
std::optional<double> bytes_needed(const MeshResult& mesh, const char* name, double Point::*metric, double target,
                                   bool& upper_bound) {
  const Series& series = mesh.find(name);
  auto bytes = front_bytes(series, metric, target, upper_bound);
  if (bytes && !series.superset.empty()) {
    bool superset_bound = false;
    const auto floor = front_bytes(mesh.find(series.superset), metric, target, superset_bound);
    if (floor && *floor > *bytes) bytes = floor, upper_bound = superset_bound;
  }
  return bytes;
}

std::string needed_text(const MeshResult& mesh, const char* name, double Point::*metric, double target) {
  bool bound = false;
  const auto bytes = bytes_needed(mesh, name, metric, target, bound);
  if (!bytes) return "—";
  return std::string(bound ? "≤ " : "").append(bytes_text(*bytes));
}

// "12×" or "0.31×" for the bytes of series a over those of series b; "—" when either is missing.
std::string ratio_text(const MeshResult& mesh, const char* a, const char* b, double Point::*metric, double target) {
  bool bound_a = false, bound_b = false;
  const auto x = bytes_needed(mesh, a, metric, target, bound_a);
  const auto y = bytes_needed(mesh, b, metric, target, bound_b);
  if (!x || !y) return "—";
  char s[48];
  const double r = *x / *y;
  std::snprintf(s, sizeof s, r >= 10 ? "%.0f×" : r >= 0.1 ? "%.2f×" : "%.3f×", r);
  // A bound on the numerator makes the ratio an upper bound; on the denominator, a lower one.
  if (bound_a && bound_b) return std::string("(").append(s).append(", both bounds)");
  return std::string(bound_a ? "≤ " : bound_b ? "≥ " : "").append(s);
}

// The bytes-needed columns for one target: every series, then chihat quantized16's ratios.
std::string needed_columns(const MeshResult& m, double Point::*metric, double target, bool with_float32) {
  std::string row;
  for (const char* name : {kChihat32, kChihat16, kDraco, kMeshopt, kMeshoptSolid, kMeshoptChain}) {
    if (std::string_view(name) == kChihat32 && !with_float32) continue;
    row.append(" ").append(needed_text(m, name, metric, target)).append(" |");
  }
  for (const char* name : {kDraco, kMeshopt, kMeshoptChain}) {
    row.append(" ").append(ratio_text(m, kChihat16, name, metric, target)).append(" |");
  }
  return row;
}

constexpr const char* kNeededHeader =
    " chihat quantized16 | Draco | meshopt + Draco | meshopt + Draco, solids | meshopt + Draco, chain | q16 / Draco | "
    "q16 / meshopt + Draco | q16 / chain |";

// The bytes-needed table of one mesh for one distance.
void print_needed(const MeshResult& m, double Point::*metric, const char* metric_name, const std::vector<double>& targets) {
  std::printf("\nBytes needed for a %s distance (Pareto fronts, log-log interpolation; meshopt + Draco over every ratio and bit "
              "depth; \"solids\": those that are closed solids; \"chain\": with every coarser level's bytes):\n\n"
              "| %s | chihat float32 |%s\n|---|---|---|---|---|---|---|---|---|---|\n",
              metric_name, metric_name, kNeededHeader);
  for (const double t : targets) std::printf("| %g |%s\n", t, needed_columns(m, metric, t, true).c_str());
}

std::span<const std::uint8_t> as_bytes(const std::string& s) {
  return {reinterpret_cast<const std::uint8_t*>(s.data()), s.size()};
}

// Everything for one mesh: prints its tables, returns its series for the summary and the plot.
std::optional<MeshResult> run_mesh(const std::string& path, const Flags& f) {
  const Clock::time_point start = Clock::now();
  auto solid = load_solid(path);
  if (!solid) {
    std::fprintf(stderr, "bytes_quality: %s\n", solid.error().message.c_str());
    return std::nullopt;
  }
  const TriangleMesh& original = solid->mesh;
  const std::string name = std::filesystem::path(path).stem().string();
  const DistanceOptions distance{.samples = f.samples, .seed = 1, .threads = 0};
  auto fail = [&](const Error& e) {
    std::fprintf(stderr, "bytes_quality: %s: %s\n", name.c_str(), e.message.c_str());
    return std::nullopt;
  };
  const int top = f.bands.back();
  auto exact = spectrum_bands(original, top);
  if (!exact) return fail(exact.error());
  const double spectrum_seconds = seconds_since(start);
  std::printf("\n### %s: %zu triangles, %zu vertices, %s bytes as its PLY file (float32)\n\n", name.c_str(),
              original.triangles.size(), original.vertices.size(),
              bytes_text(static_cast<double>(std::filesystem::file_size(path))).c_str());
  std::printf("Bands 0..%d from the full-spectrum engine in %.1f s (tolerance %.0e · V/L³).\n\n", top, spectrum_seconds,
              PlannerOptions{}.spectrum_tolerance);

  MeshResult result{.name = name, .triangles = original.triangles.size(), .series = {}};
  Series chihat[2] = {{kChihat32, true, {}}, {kChihat16, true, {}}};
  const BandEncoding encodings[2] = {BandEncoding::kFloat32, BandEncoding::kQuantized16};
  Result<ModelBands> received[2] = {as_received(*exact, encodings[0]), as_received(*exact, encodings[1])};
  for (const auto& r : received) {
    if (!r) return fail(r.error());
  }
  std::printf("chihat levels as the client builds them by default (window %s, the grid rule, the isosurface "
              "simplified with SimplifyOptions{}), and the isosurface before simplification. Bytes: the band payloads "
              "0..b; framing: what the quantized16 Band messages and their WebSocket frames add.\n\n"
              "| band | coefficients | float32 bytes | quantized16 bytes | framing | triangles | Hausdorff f32 | "
              "Hausdorff q16 | mean f32 | mean q16 | solid | isosurface triangles | isosurface Hausdorff f32 / q16 | "
              "isosurface mean f32 / q16 |\n|---|---|---|---|---|---|---|---|---|---|---|---|---|---|\n",
              to_string(kDefaultWindow));
  std::size_t payload[2] = {0, 0}, framing16 = 0;
  int counted = -1;
  for (const int b : f.bands) {
    for (int c = counted + 1; c <= b; ++c) {
      const auto& values = exact->bands[static_cast<std::size_t>(c)];
      for (int e = 0; e < 2; ++e) payload[e] += encoded_size(encodings[e], values.size());
      auto framing = band_framing_bytes(values, c, BandEncoding::kQuantized16, name);
      if (!framing) return fail(framing.error());
      framing16 += *framing;
    }
    counted = b;
    Point simplified_point[2], raw_point[2];
    std::size_t triangles = 0, raw_triangles = 0;
    std::string solid_text;
    bool empty = false;
    for (int e = 0; e < 2 && !empty; ++e) {
      ReconstructOptions o;
      o.band = b;
      o.normals = false;
      auto level = reconstruct(*received[e], o);
      if (!level) return fail(level.error());
      empty = level->mesh.triangles.empty();
      if (empty) break;
      const double bytes = static_cast<double>(payload[e]);
      if (f.unsimplified) {
        auto p = measure(level->mesh, original, bytes, distance);
        if (!p) return fail(p.error());
        raw_point[e] = *p;
        raw_triangles = level->mesh.triangles.size();
      }
      // As the client does by default: simplified at the level's grid spacing (reconstruct.cpp).
      auto simplified = simplify_level(level->mesh, exact->frame.period() / level->timings.grid, SimplifyOptions{});
      if (!simplified) return fail(simplified.error());
      auto p = measure(*simplified, original, bytes, distance, e == 1 ? &solid_text : nullptr);
      if (!p) return fail(p.error());
      chihat[e].points.push_back(*p);
      simplified_point[e] = *p;
      triangles = simplified->triangles.size();  // quantized16's
    }
    if (empty) {
      std::printf("| %d | %zu | %zu | %zu | %zu | 0 (empty level) | | | | | | | | |\n", b, cumulative_size(b), payload[0],
                  payload[1], framing16);
      continue;
    }
    char raw_text[160] = "— | — | —";
    if (f.unsimplified) {
      std::snprintf(raw_text, sizeof raw_text, "%zu | %.4g / %.4g | %.4g / %.4g", raw_triangles, raw_point[0].hausdorff,
                    raw_point[1].hausdorff, raw_point[0].mean, raw_point[1].mean);
    }
    std::printf("| %d | %zu | %zu | %zu | %zu | %zu | %.4g | %.4g | %.4g | %.4g | %s | %s |\n", b, cumulative_size(b),
                payload[0], payload[1], framing16, triangles, simplified_point[0].hausdorff, simplified_point[1].hausdorff,
                simplified_point[0].mean, simplified_point[1].mean, solid_text.c_str(), raw_text);
    std::fflush(stdout);
  }

  std::printf("\nMesh codecs on the original (Draco speed %d; meshoptimizer's simplifier without an error bound, "
              "then Draco):\n\n| method | setting | bytes | triangles | Hausdorff | mean | solid |\n"
              "|---|---|---|---|---|---|---|\n",
              f.draco_speed);
  Series draco{kDraco, true, {}};
  std::vector<int> bits = f.draco_bits;
  bits.push_back(0);  // lossless, last: distance 0, so in the table only
  for (const int q : bits) {
    auto encoded = encode_draco(original, {.position_bits = q, .speed = f.draco_speed});
    if (!encoded) return fail(encoded.error());
    auto decoded = decode_draco(as_bytes(*encoded), name);
    if (!decoded) return fail(decoded.error());
    std::string solid_text;
    auto p = measure(*decoded, original, static_cast<double>(encoded->size()), distance, &solid_text);
    if (!p) return fail(p.error());
    if (q != 0) draco.points.push_back(*p);
    std::printf("| Draco | %s | %zu | %zu | %.4g | %.4g | %s |\n",
                q == 0 ? "lossless (float64)" : (std::to_string(q) + " bits").c_str(), encoded->size(),
                decoded->triangles.size(), p->hausdorff, p->mean, solid_text.c_str());
  }
  std::vector<Series> by_bits;
  for (const int q : f.simplify_bits) by_bits.push_back({"meshopt + Draco " + std::to_string(q) + " bits", true, {}});
  struct Row {
    double ratio;
    std::size_t triangles;
    std::string solid;
  };
  std::vector<Row> rows;  // one per ratio; by_bits[i].points[r] is row r at bit depth i
  for (const double ratio : f.ratios) {
    const TriangleMesh reduced = meshopt_simplified(original, ratio);
    // Ratios run from fine to coarse; where the simplifier can go no further (a small mesh at
    // its smallest ratios) the output repeats and is measured once, so no chain counts it twice.
    if (reduced.triangles.empty() || (!rows.empty() && reduced.triangles.size() == rows.back().triangles)) continue;
    std::string solid_text;
    for (std::size_t i = 0; i < f.simplify_bits.size(); ++i) {
      auto encoded = encode_draco(reduced, {.position_bits = f.simplify_bits[i], .speed = f.draco_speed});
      if (!encoded) return fail(encoded.error());
      auto decoded = decode_draco(as_bytes(*encoded), name);
      if (!decoded) return fail(decoded.error());
      auto p = measure(*decoded, original, static_cast<double>(encoded->size()), distance, &solid_text);
      if (!p) return fail(p.error());
      by_bits[i].points.push_back(*p);
    }
    rows.push_back({ratio, reduced.triangles.size(), solid_text});
  }
  Series meshopt{kMeshopt, false, {}}, solids{kMeshoptSolid, false, {}, kMeshopt}, chain{kMeshoptChain, false, {}, kMeshopt};
  for (std::size_t i = 0; i < by_bits.size(); ++i) {
    for (std::size_t r = 0; r < rows.size(); ++r) {
      const Point& p = by_bits[i].points[r];
      Point chained = p;
      for (std::size_t c = 0; c < rows.size(); ++c) {
        if (rows[c].ratio < rows[r].ratio) chained.bytes += by_bits[i].points[c].bytes;
      }
      meshopt.points.push_back(p);
      if (p.solid) solids.points.push_back(p);
      chain.points.push_back(chained);
      std::printf("| meshopt + Draco | ratio %g, %d bits | %.0f (chain %.0f) | %zu | %.4g | %.4g | %s |\n", rows[r].ratio,
                  f.simplify_bits[i], p.bytes, chained.bytes, rows[r].triangles, p.hausdorff, p.mean,
                  rows[r].solid.c_str());
    }
  }
  result.series = {std::move(chihat[0]), std::move(chihat[1]), std::move(draco)};
  for (Series& s : by_bits) result.series.push_back(std::move(s));
  for (Series* s : {&meshopt, &solids, &chain}) result.series.push_back(std::move(*s));
  print_needed(result, &Point::hausdorff, "Hausdorff", f.targets);
  print_needed(result, &Point::mean, "mean", f.mean_targets);
  std::printf("\n%s: %.1f s in all\n", name.c_str(), seconds_since(start));
  std::fflush(stdout);
  return result;
}

// --- The plot: log-log, one panel per mesh, hand-written SVG. -------------------------------

constexpr double kPanelW = 540, kPanelH = 400, kLeft = 70, kRight = 20, kTop = 36, kBottom = 50;
constexpr const char* kColours[] = {"#1f77b4", "#d62728", "#2ca02c", "#9467bd", "#ff7f0e", "#8c564b", "#7f7f7f"};

std::string decade_label(int e, bool bytes) {
  if (bytes) {
    static const char* units[] = {"B", "kB", "MB", "GB"};
    const int u = std::clamp(e / 3, 0, 3);
    return std::to_string(static_cast<int>(std::lround(std::pow(10.0, e - 3 * u)))) + " " + units[u];
  }
  char s[16];
  std::snprintf(s, sizeof s, e >= -3 ? "%g" : "1e%.0f", e >= -3 ? std::pow(10.0, e) : static_cast<double>(e));
  return s;
}

void write_panel(std::FILE* out, const MeshResult& mesh, double Point::*metric, const char* metric_name, double x0,
                 double y0) {
  double bmin = 1e300, bmax = 0, dmin = 1e300, dmax = 0;
  for (const Series& s : mesh.series) {
    if (!s.plotted) continue;
    for (const Point& p : s.points) {
      bmin = std::min(bmin, p.bytes), bmax = std::max(bmax, p.bytes);
      dmin = std::min(dmin, p.*metric), dmax = std::max(dmax, p.*metric);
    }
  }
  if (!(bmax > 0) || !(dmin > 0)) return;
  const int ex0 = static_cast<int>(std::floor(std::log10(bmin))), ex1 = static_cast<int>(std::ceil(std::log10(bmax)));
  const int ey0 = static_cast<int>(std::floor(std::log10(dmin))), ey1 = static_cast<int>(std::ceil(std::log10(dmax)));
  const double w = kPanelW - kLeft - kRight, h = kPanelH - kTop - kBottom;
  auto px = [&](double bytes) { return x0 + kLeft + w * (std::log10(bytes) - ex0) / std::max(1, ex1 - ex0); };
  auto py = [&](double d) { return y0 + kTop + h * (ey1 - std::log10(d)) / std::max(1, ey1 - ey0); };
  std::fprintf(out, "<text x=\"%.1f\" y=\"%.1f\" font-size=\"15\" font-weight=\"bold\">%s (%zu triangles)</text>\n",
               x0 + kLeft, y0 + 22, mesh.name.c_str(), mesh.triangles);
  for (int e = ex0; e <= ex1; ++e) {
    for (int m = 1; m <= (e < ex1 ? 9 : 1); ++m) {
      const double x = px(m * std::pow(10.0, e));
      std::fprintf(out, "<line x1=\"%.1f\" y1=\"%.1f\" x2=\"%.1f\" y2=\"%.1f\" stroke=\"%s\"/>\n", x, y0 + kTop, x,
                   y0 + kTop + h, m == 1 ? "#aaa" : "#e6e6e6");
    }
    std::fprintf(out, "<text x=\"%.1f\" y=\"%.1f\" font-size=\"12\" text-anchor=\"middle\">%s</text>\n",
                 px(std::pow(10.0, e)), y0 + kTop + h + 16, decade_label(e, true).c_str());
  }
  for (int e = ey0; e <= ey1; ++e) {
    for (int m = 1; m <= (e < ey1 ? 9 : 1); ++m) {
      const double y = py(m * std::pow(10.0, e));
      std::fprintf(out, "<line x1=\"%.1f\" y1=\"%.1f\" x2=\"%.1f\" y2=\"%.1f\" stroke=\"%s\"/>\n", x0 + kLeft, y,
                   x0 + kLeft + w, y, m == 1 ? "#aaa" : "#e6e6e6");
    }
    std::fprintf(out, "<text x=\"%.1f\" y=\"%.1f\" font-size=\"12\" text-anchor=\"end\">%s</text>\n", x0 + kLeft - 6,
                 py(std::pow(10.0, e)) + 4, decade_label(e, false).c_str());
  }
  std::fprintf(out, "<rect x=\"%.1f\" y=\"%.1f\" width=\"%.1f\" height=\"%.1f\" fill=\"none\" stroke=\"#000\"/>\n",
               x0 + kLeft, y0 + kTop, w, h);
  std::fprintf(out, "<text x=\"%.1f\" y=\"%.1f\" font-size=\"13\" text-anchor=\"middle\">bytes</text>\n",
               x0 + kLeft + w / 2, y0 + kPanelH - 12);
  std::fprintf(out,
               "<text x=\"%.1f\" y=\"%.1f\" font-size=\"13\" text-anchor=\"middle\" transform=\"rotate(-90 %.1f %.1f)\">"
               "%s</text>\n",
               x0 + 16, y0 + kTop + h / 2, x0 + 16, y0 + kTop + h / 2, metric_name);
  std::size_t colour = 0;
  for (const Series& s : mesh.series) {
    if (!s.plotted) continue;
    std::vector<Point> pts = s.points;
    std::sort(pts.begin(), pts.end(), [](const Point& a, const Point& b) { return a.bytes < b.bytes; });
    const char* c = kColours[colour++ % std::size(kColours)];
    std::fprintf(out, "<polyline fill=\"none\" stroke=\"%s\" stroke-width=\"1.6\" points=\"", c);
    for (const Point& p : pts) std::fprintf(out, "%.1f,%.1f ", px(p.bytes), py(p.*metric));
    std::fprintf(out, "\"/>\n");
    // Filled markers for closed solids, hollow ones for the rest.
    for (const Point& p : pts) {
      std::fprintf(out, "<circle cx=\"%.1f\" cy=\"%.1f\" r=\"3\" fill=\"%s\" stroke=\"%s\"/>\n", px(p.bytes),
                   py(p.*metric), p.solid ? c : "#fff", c);
    }
  }
}

bool write_svg(const std::string& path, const std::vector<MeshResult>& meshes, double Point::*metric,
               const char* metric_name) {
  constexpr int kColumns = 2;
  const int rows = (static_cast<int>(meshes.size()) + kColumns - 1) / kColumns;
  const double legend_h = 70;
  const double width = kColumns * kPanelW, height = rows * kPanelH + legend_h;
  std::FILE* out = std::fopen(path.c_str(), "w");
  if (!out) {
    std::fprintf(stderr, "bytes_quality: %s: cannot write\n", path.c_str());
    return false;
  }
  std::fprintf(out,
               "<svg xmlns=\"http://www.w3.org/2000/svg\" width=\"%.0f\" height=\"%.0f\" viewBox=\"0 0 %.0f %.0f\" "
               "font-family=\"sans-serif\">\n<rect width=\"100%%\" height=\"100%%\" fill=\"#fff\"/>\n",
               width, height, width, height);
  for (std::size_t i = 0; i < meshes.size(); ++i) {
    write_panel(out, meshes[i], metric, metric_name, static_cast<double>(i % kColumns) * kPanelW,
                static_cast<double>(i / kColumns) * kPanelH);
  }
  // One legend for every panel (each has the same series in the same order), three to a row.
  if (!meshes.empty()) {
    std::size_t colour = 0, slot = 0;
    for (const Series& s : meshes.front().series) {
      if (!s.plotted) continue;
      const char* c = kColours[colour++ % std::size(kColours)];
      const double x = 30 + static_cast<double>(slot % 3) * 340, y = rows * kPanelH + 22 + static_cast<double>(slot / 3) * 22;
      ++slot;
      std::fprintf(out, "<line x1=\"%.1f\" y1=\"%.1f\" x2=\"%.1f\" y2=\"%.1f\" stroke=\"%s\" stroke-width=\"2\"/>\n", x,
                   y - 4, x + 24, y - 4, c);
      std::fprintf(out, "<circle cx=\"%.1f\" cy=\"%.1f\" r=\"3\" fill=\"%s\"/>\n", x + 12, y - 4, c);
      std::fprintf(out, "<text x=\"%.1f\" y=\"%.1f\" font-size=\"13\">%s</text>\n", x + 32, y, s.name.c_str());
    }
    std::fprintf(out,
                 "<text x=\"30\" y=\"%.1f\" font-size=\"12\" fill=\"#444\">filled: a closed solid (make_solid); hollow: "
                 "not. Draco lossless (distance 0) is in the tables only.</text>\n",
                 rows * kPanelH + legend_h - 8);
  }
  std::fprintf(out, "</svg>\n");
  return std::fclose(out) == 0;
}

// The cross-mesh summary for one distance: chihat quantized16 against the codecs.
void print_summary(const std::vector<MeshResult>& results, double Point::*metric, const char* metric_name,
                   const std::vector<double>& targets) {
  std::printf("\nSummary: bytes needed for a %s distance (as in the per-mesh tables):\n\n| mesh | %s |%s\n"
              "|---|---|---|---|---|---|---|---|---|---|\n",
              metric_name, metric_name, kNeededHeader);
  for (const MeshResult& m : results) {
    for (const double t : targets) {
      std::printf("| %s | %g |%s\n", m.name.c_str(), t, needed_columns(m, metric, t, false).c_str());
    }
  }
}

}  // namespace

int main(int argc, char** argv) {
  Flags f;
  CLI::App app{"bytes_quality: bytes against Hausdorff and mean distance per level, chihat against Draco and "
               "meshoptimizer + Draco"};
  app.add_option("--mesh", f.meshes,
                 "A mesh (repeatable; default: spot-6k, bob-11k, rocker-arm-20k, armadillo-86k from ../shared/meshes)")
      ->expected(1)
      ->multi_option_policy(CLI::MultiOptionPolicy::TakeAll);
  app.add_option("--bands", f.bands, "chihat levels: last band b of bands 0..b")->delimiter(',')->capture_default_str();
  app.add_option("--draco-bits", f.draco_bits, "Draco position bits on the original (lossless is added)")
      ->delimiter(',')
      ->capture_default_str();
  app.add_option("--ratios", f.ratios, "meshoptimizer target triangle ratios")->delimiter(',')->capture_default_str();
  app.add_option("--simplify-bits", f.simplify_bits, "Draco position bits after meshoptimizer")
      ->delimiter(',')
      ->capture_default_str();
  app.add_option("--targets", f.targets, "Hausdorff distances (relative) of the bytes-needed tables")
      ->delimiter(',')
      ->capture_default_str();
  app.add_option("--mean-targets", f.mean_targets, "Mean distances (relative) of the bytes-needed tables")
      ->delimiter(',')
      ->capture_default_str();
  app.add_option("--draco-speed", f.draco_speed, "Draco encoder speed, 0 (smallest) .. 10")
      ->check(CLI::Range(0, 10))
      ->capture_default_str();
  app.add_option("--samples", f.samples, "Random samples per surface for the distances (plus its vertices)")
      ->check(CLI::Range(std::size_t{100}, std::size_t{10'000'000}))
      ->capture_default_str();
  bool no_unsimplified = false;
  app.add_flag("--no-unsimplified", no_unsimplified, "Skip the distances of the isosurface before simplification");
  app.add_option("--svg", f.svg, "Write the log-log plot of bytes against Hausdorff distance here");
  app.add_option("--svg-mean", f.svg_mean, "Write the plot of bytes against mean distance here");
  if (const auto status = chihat::bench::parse_command_line(app, argc, argv)) return *status;
  f.unsimplified = !no_unsimplified;
  auto usage = [](const std::string& message) {
    std::fprintf(stderr, "bytes_quality: %s\n", message.c_str());
    return chihat::bench::kExitUsage;
  };
  if (f.bands.empty() || f.targets.empty() || f.mean_targets.empty()) {
    return usage("--bands, --targets and --mean-targets need at least one value");
  }
  for (const int b : f.bands) {
    if (b < 0 || b > SpectrumEngine::kMaxBand) {
      return usage("--bands: " + std::to_string(b) + " is outside 0.." + std::to_string(SpectrumEngine::kMaxBand));
    }
  }
  for (const auto* list : {&f.draco_bits, &f.simplify_bits}) {
    for (const int q : *list) {
      if (q < 1 || q > 30) return usage("--draco-bits/--simplify-bits: " + std::to_string(q) + " is outside 1..30");
    }
  }
  for (const double r : f.ratios) {
    if (!(r > 0 && r < 1)) return usage("--ratios: " + std::to_string(r) + " is outside (0, 1)");
  }
  for (const auto* list : {&f.targets, &f.mean_targets}) {
    for (const double t : *list) {
      if (!(t > 0)) return usage("--targets/--mean-targets: " + std::to_string(t) + " is not positive");
    }
  }
  std::sort(f.bands.begin(), f.bands.end());
  std::sort(f.ratios.begin(), f.ratios.end(), std::greater<>());
  f.bands.erase(std::unique(f.bands.begin(), f.bands.end()), f.bands.end());
  if (f.meshes.empty()) {
    const std::filesystem::path shared = std::filesystem::path(CHIHAT_SOURCE_DIR) / ".." / "shared" / "meshes";
    for (const char* name : {"spot-6k.ply", "bob-11k.ply", "rocker-arm-20k.ply", "armadillo-86k.ply"}) {
      f.meshes.push_back((shared / name).lexically_normal().string());
    }
  }
  std::printf("bytes_quality: distances relative to the original's bounding-box diagonal, %zu random samples per "
              "surface plus its vertices (compare_meshes); bytes are encoded sizes, without any transport "
              "compression.\n",
              f.samples);
  std::vector<MeshResult> results;
  for (const std::string& path : f.meshes) {
    auto r = run_mesh(path, f);
    if (!r) return 1;
    results.push_back(std::move(*r));
  }
  print_summary(results, &Point::hausdorff, "Hausdorff", f.targets);
  print_summary(results, &Point::mean, "mean", f.mean_targets);
  if (!f.svg.empty() && !write_svg(f.svg, results, &Point::hausdorff, "Hausdorff / bounding-box diagonal")) return 1;
  if (!f.svg_mean.empty() && !write_svg(f.svg_mean, results, &Point::mean, "mean distance / bounding-box diagonal")) {
    return 1;
  }
  return 0;
}
