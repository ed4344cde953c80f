// chihat bands / reconstruct / filter / transfer.
#include "recon_commands.hpp"

#include <chrono>
#include <cmath>
#include <cstdio>
#include <filesystem>
#include <iostream>
#include <optional>
#include <string>

#include "chihat/bands/band_codec.hpp"
#include "chihat/bands/band_file.hpp"
#include "chihat/bands/bands.hpp"
#include "chihat/mesh/mesh_check.hpp"
#include "chihat/mesh/mesh_distance.hpp"
#include "chihat/mesh/mesh_io.hpp"
#include "chihat/recon/reconstruct.hpp"
#include "chihat/recon/transfer.hpp"

namespace chihat::tool {

namespace {

constexpr int kExitInvalidInput = 1;
constexpr int kExitUsage = 2;

using Clock = std::chrono::steady_clock;

int fail(const std::string& message, int code = kExitInvalidInput) {
  std::cerr << "chihat: " << message << "\n";
  return code;
}

double seconds_since(Clock::time_point start) { return std::chrono::duration<double>(Clock::now() - start).count(); }

Result<SolidMesh> load(const std::string& path) {
  auto solid = load_solid(path);
  if (solid) {
    for (const auto& warning : solid->report.warnings) std::cerr << "chihat: warning: " << path << ": " << warning << "\n";
  }
  return solid;
}

// write_mesh picks the format from the extension; refuse anything else before the work is done.
std::optional<std::string> check_output(const std::string& path) {
  const MeshFormat f = format_from_extension(path);
  if (f != MeshFormat::kPly && f != MeshFormat::kObj) {
    return path + ": output must end in .ply or .obj";
  }
  return std::nullopt;
}

struct LodOptions {
  std::string window = to_string(kDefaultWindow);
  double window_parameter = 0;
  int grid = 0;
  double oversampling = 2.0;
  std::size_t samples = 20000;
  int threads = 0;
  bool no_simplify = false;
  std::size_t max_triangles = 0;
  double simplify_error = kDefaultSimplifyError;
  bool no_normals = false;
};

void add_lod_options(CLI::App* cmd, LodOptions& o) {
  cmd->add_option("--window", o.window, "Window against Gibbs ringing: none, lanczos, gaussian")
      ->default_str(to_string(kDefaultWindow));
  cmd->add_option("--window-parameter", o.window_parameter,
                  "Lanczos: exponent p of sinc^p (default 0.25); Gaussian: weight at the cutoff (default 0.5)");
  cmd->add_option("--grid", o.grid, "Samples per axis (even, >= 2(band+1)); default: the grid rule")
      ->check(CLI::Range(0, kMaxGridSize));
  cmd->add_option("--oversampling", o.oversampling, "Grid rule: samples per axis >= 2(band+1) x this")
      ->default_str("2")
      ->check(CLI::Range(1.0, 8.0));
  cmd->add_option("--threads", o.threads, "Worker threads (0 = all cores)")->check(CLI::Range(0, 1024));
  cmd->add_flag("--no-simplify", o.no_simplify, "Write the isosurface as extracted (no simplification)");
  cmd->add_option("--max-triangles", o.max_triangles, "Simplify further, down to at most N triangles (0: no cap)");
  cmd->add_option("--simplify-error", o.simplify_error, "Simplification's error target, in grid spacings")
      ->capture_default_str()
      ->check(CLI::Range(1e-6, 100.0));
  cmd->add_flag("--no-normals", o.no_normals, "Write no vertex normals (default: from the field's gradient)");
}

Result<ReconstructOptions> reconstruct_options(const LodOptions& o, int band) {
  auto window = parse_window(o.window);
  if (!window) return window.error();
  if (o.grid != 0 && (o.grid % 2 != 0 || o.grid < 2 * (band + 1))) {
    return make_error(ErrorCode::kInvalidArgument, "--grid " + std::to_string(o.grid) + " for band " +
                                                       std::to_string(band) + ": must be even and >= " +
                                                       std::to_string(2 * (band + 1)));
  }
  ReconstructOptions r;
  r.band = band;
  r.window = *window;
  r.window_parameter = o.window_parameter;
  r.grid = o.grid;
  r.oversampling = o.oversampling;
  if (!o.no_simplify) r.simplify = SimplifyOptions{.error = o.simplify_error, .max_triangles = o.max_triangles};
  r.normals = !o.no_normals;
  return r;
}

void print_lod(const Reconstruction& r, const ReconstructOptions& options) {
  const int b = r.timings.band;
  const std::size_t count = cumulative_size(b);
  std::printf("band         %d (bands 0..%d: %zu coefficients; float32 %zu bytes, float64 %zu bytes)\n", b, b, count,
              count * encoded_size(BandEncoding::kFloat32, 1), count * encoded_size(BandEncoding::kFloat64, 1));
  std::printf("grid         %d^3, window %s", r.timings.grid, to_string(options.window));
  if (options.window != Window::kNone) {
    std::printf(" (parameter %g)", options.window_parameter > 0 ? options.window_parameter
                                                                : default_window_parameter(options.window));
  }
  std::printf("\n");
  std::printf("mesh         %zu triangles, %zu vertices%s\n", r.mesh.triangles.size(), r.mesh.vertices.size(),
              r.normals.empty() ? "" : " (with normals)");
  if (r.simplify) {
    std::printf("simplified   %zu -> %zu triangles, error target %g grid spacings, reached %.3g mesh units%s\n",
                r.simplify->triangles_in, r.simplify->triangles_out, options.simplify->error, r.simplify->error,
                r.simplify->unsimplified ? " (every attempt failed the solid check: kept unsimplified)" : "");
    if (!r.simplify->note.empty()) std::printf("note         %s\n", r.simplify->note.c_str());
  }
  std::printf("time         window %.3f s, fft %.3f s, isosurface %.3f s", r.timings.window_seconds,
              r.timings.fft_seconds, r.isosurface.seconds);
  if (r.simplify) std::printf(", simplification %.3f s", r.simplify->seconds);
  if (!r.normals.empty()) std::printf(", normals %.3f s", r.normal_seconds);
  std::printf("\n");
  if (r.isosurface.boundary_samples_clamped > 0) {
    std::printf("note         %zu samples on the frame boundary were inside; the surface was closed there\n",
                r.isosurface.boundary_samples_clamped);
  }
}

int print_comparison(const TriangleMesh& lod, const TriangleMesh& original, const LodOptions& o) {
  const Clock::time_point start = Clock::now();
  auto c = compare_meshes(lod, original, {.samples = o.samples, .seed = 1, .threads = o.threads});
  if (!c) return fail("compare: " + c.error().message);
  std::printf("hausdorff    %.6f of the bbox diagonal (%.6g mesh units)\n", c->hausdorff_relative, c->distance.hausdorff);
  std::printf("chamfer      %.6f of the bbox diagonal (%.6g mesh units)\n", c->chamfer_relative, c->distance.chamfer);
  std::printf("volume error %+.4f %% (%.6g vs %.6g)\n", 100 * c->volume_error, c->volume_approx, c->volume_reference);
  std::printf("area error   %+.4f %%\n", 100 * c->area_error);
  std::printf("compared     %zu + %zu samples in %.3f s\n", c->distance.samples_a, c->distance.samples_b,
              seconds_since(start));
  return 0;
}

// Reconstructs, checks and writes; prints the figures. Returns the exit code.
int reconstruct_and_write(const ModelBands& bands, const ReconstructOptions& options, const std::string& out,
                          const TriangleMesh* original, const LodOptions& o) {
  auto r = reconstruct(bands, options);
  if (!r) return fail(r.error().message);
  if (r->mesh.triangles.empty()) {
    return fail("the level of detail at band " + std::to_string(r->timings.band) +
                " is empty (the solid is thinner than the shortest wavelength there); use a higher band");
  }
  print_lod(*r, options);
  if (original) {
    if (const int rc = print_comparison(r->mesh, *original, o); rc != 0) return rc;
  }
  auto written = write_mesh(r->mesh, r->normals, out);
  if (!written) return fail(written.error().message);
  std::printf("wrote        %s\n", out.c_str());
  return std::fflush(stdout) == 0 ? 0 : fail("cannot write output");
}

Result<ModelBands> bands_of(const TriangleMesh& mesh, int band, int threads, bool progress) {
  auto frame = ModelFrame::around(bounding_box(mesh));
  if (!frame) return frame.error();
  const Clock::time_point start = Clock::now();
  ComputeProgress report;
  if (progress) {
    report = [band](int b, std::size_t values, double seconds) {
      std::fprintf(stderr, "chihat: band %d/%d: %zu coefficients, %.3f s\n", b, band, values, seconds);
    };
  }
  auto bands = compute_bands(mesh, *frame, band, {.threads = threads}, report);
  if (bands && !progress) {
    std::fprintf(stderr, "chihat: bands 0..%d (%zu coefficients) in %.3f s\n", band, bands->coefficient_count(),
                 seconds_since(start));
  }
  return bands;
}

}  // namespace

struct ReconCommands {
  CLI::App* bands = nullptr;
  CLI::App* reconstruct = nullptr;
  CLI::App* filter = nullptr;
  CLI::App* transfer = nullptr;

  // bands
  std::string bands_mesh, bands_out, bands_encoding = "float64";
  int bands_to = 0, bands_threads = 0;

  // reconstruct
  std::string recon_mesh, recon_file, recon_out, recon_compare;
  int recon_band = 0;
  LodOptions recon;

  // filter
  std::string filter_mesh, filter_out;
  int filter_cutoff = 0;
  LodOptions filter_lod;

  // transfer
  std::string source, target, transfer_out, placement = "fit";
  int from_band = 0, to_band = -1;
  double gain = 1.0;
  LodOptions transfer_lod;
};

std::shared_ptr<ReconCommands> add_recon_commands(CLI::App& app) {
  auto c = std::make_shared<ReconCommands>();

  c->bands = app.add_subcommand("bands", "Compute the coefficient bands 0..B of a solid (exact) and save them.");
  c->bands->add_option("MESH", c->bands_mesh, "Mesh file (.obj .off .ply .stl)")->required();
  c->bands->add_option("--to", c->bands_to, "Last band B")->required()->check(CLI::Range(0, kMaxSupportedBand));
  c->bands->add_option("-o,--output", c->bands_out, "Band file to write (docs/reconstruction.md)")->required();
  c->bands->add_option("--encoding", c->bands_encoding, "float64 (exact), float32 or quantized16")
      ->default_str("float64");
  c->bands->add_option("--threads", c->bands_threads, "Worker threads (0 = all cores)")->check(CLI::Range(0, 1024));

  c->reconstruct = app.add_subcommand(
      "reconstruct", "Reconstruct the level of detail of band b (from a mesh or a band file) as a closed mesh.");
  auto* mesh_opt = c->reconstruct->add_option("MESH", c->recon_mesh, "Mesh file whose bands are computed first");
  auto* file_opt = c->reconstruct->add_option("--bands-file", c->recon_file, "Band file written by 'chihat bands'");
  mesh_opt->excludes(file_opt);
  c->reconstruct->add_option("--band", c->recon_band, "Reconstruct bands 0..b")
      ->required()
      ->check(CLI::Range(0, kMaxSupportedBand));
  c->reconstruct->add_option("-o,--output", c->recon_out, "Output mesh (.ply or .obj)")->required();
  c->reconstruct->add_option("--compare", c->recon_compare,
                             "Original mesh: print Hausdorff, Chamfer, volume and area error against it");
  c->reconstruct->add_option("--samples", c->recon.samples, "Random surface samples per mesh for --compare")
      ->default_str("20000");
  add_lod_options(c->reconstruct, c->recon);

  c->filter = app.add_subcommand("filter", "Low-pass filter a solid: its reconstruction at the cutoff band.");
  c->filter->add_option("MESH", c->filter_mesh, "Mesh file (.obj .off .ply .stl)")->required();
  c->filter->add_option("--cutoff", c->filter_cutoff, "Keep bands 0..BAND")
      ->required()
      ->check(CLI::Range(0, kMaxSupportedBand));
  c->filter->add_option("-o,--output", c->filter_out, "Output mesh (.ply or .obj)")->required();
  add_lod_options(c->filter, c->filter_lod);

  c->transfer = app.add_subcommand(
      "transfer", "Geometric texture transfer: target + gain x the source's bands B0..B1, reconstructed.");
  c->transfer->add_option("--source", c->source, "Solid whose detail bands are transferred")->required();
  c->transfer->add_option("--target", c->target, "Solid receiving the detail")->required();
  c->transfer->add_option("--from-band", c->from_band, "First transferred band B0")
      ->required()
      ->check(CLI::Range(0, kMaxSupportedBand));
  c->transfer->add_option("--to-band", c->to_band, "Last band B1 (also the reconstruction band); default max(B0, 32)")
      ->check(CLI::Range(0, kMaxSupportedBand));
  c->transfer->add_option("--gain", c->gain, "Gain G on the source's bands")->default_str("1");
  c->transfer->add_option("--placement", c->placement,
                          "fit: the source scaled into the target's box (each in its own frame); "
                          "as-given: both in the target's frame where they lie")
      ->default_str("fit");
  c->transfer->add_option("-o,--output", c->transfer_out, "Output mesh (.ply or .obj)")->required();
  add_lod_options(c->transfer, c->transfer_lod);
  return c;
}

namespace {

int run_bands(const ReconCommands& c) {
  auto encoding = parse_band_encoding(c.bands_encoding);
  if (!encoding) return fail("bands: " + encoding.error().message, kExitUsage);
  auto solid = load(c.bands_mesh);
  if (!solid) return fail(solid.error().message);
  auto bands = bands_of(solid->mesh, c.bands_to, c.bands_threads, true);
  if (!bands) return fail(c.bands_mesh + ": " + bands.error().message);
  auto saved = save_bands(*bands, c.bands_out, *encoding);
  if (!saved) return fail(saved.error().message);
  std::printf("wrote %s: bands 0..%d, %zu coefficients, %s, %ju bytes\n", c.bands_out.c_str(), c.bands_to,
              bands->coefficient_count(), to_string(*encoding),
              static_cast<std::uintmax_t>(std::filesystem::file_size(c.bands_out)));
  return std::fflush(stdout) == 0 ? 0 : fail("cannot write output");
}

int run_reconstruct(const ReconCommands& c) {
  if (c.recon_mesh.empty() == c.recon_file.empty()) {
    return fail("reconstruct: give either MESH or --bands-file FILE", kExitUsage);
  }
  if (auto bad = check_output(c.recon_out)) return fail(*bad, kExitUsage);
  auto options = reconstruct_options(c.recon, c.recon_band);
  if (!options) return fail("reconstruct: " + options.error().message, kExitUsage);
  std::optional<SolidMesh> original;
  if (!c.recon_compare.empty()) {
    auto loaded = load(c.recon_compare);
    if (!loaded) return fail(loaded.error().message);
    original = std::move(*loaded);
  }
  Result<ModelBands> bands = make_error(ErrorCode::kInternal, "no bands");
  if (!c.recon_file.empty()) {
    bands = load_bands(c.recon_file);
    if (!bands) return fail(bands.error().message);
    if (c.recon_band > bands->max_band()) {
      return fail(c.recon_file + ": holds bands 0.." + std::to_string(bands->max_band()) + ", band " +
                  std::to_string(c.recon_band) + " asked for");
    }
  } else {
    auto solid = load(c.recon_mesh);
    if (!solid) return fail(solid.error().message);
    bands = bands_of(solid->mesh, c.recon_band, c.recon.threads, false);
    if (!bands) return fail(c.recon_mesh + ": " + bands.error().message);
  }
  return reconstruct_and_write(*bands, *options, c.recon_out, original ? &original->mesh : nullptr, c.recon);
}

int run_filter(const ReconCommands& c) {
  if (auto bad = check_output(c.filter_out)) return fail(*bad, kExitUsage);
  auto options = reconstruct_options(c.filter_lod, c.filter_cutoff);
  if (!options) return fail("filter: " + options.error().message, kExitUsage);
  auto solid = load(c.filter_mesh);
  if (!solid) return fail(solid.error().message);
  auto bands = bands_of(solid->mesh, c.filter_cutoff, c.filter_lod.threads, false);
  if (!bands) return fail(c.filter_mesh + ": " + bands.error().message);
  return reconstruct_and_write(*bands, *options, c.filter_out, &solid->mesh, c.filter_lod);
}

int run_transfer(const ReconCommands& c) {
  if (auto bad = check_output(c.transfer_out)) return fail(*bad, kExitUsage);
  auto placement = parse_placement(c.placement);
  if (!placement) return fail("transfer: " + placement.error().message, kExitUsage);
  const int to_band = c.to_band >= 0 ? c.to_band : std::max(c.from_band, 32);
  if (to_band < c.from_band) {
    return fail("transfer: --to-band " + std::to_string(to_band) + " is below --from-band " +
                    std::to_string(c.from_band),
                kExitUsage);
  }
  if (!std::isfinite(c.gain)) return fail("transfer: --gain must be finite", kExitUsage);
  auto options = reconstruct_options(c.transfer_lod, to_band);
  if (!options) return fail("transfer: " + options.error().message, kExitUsage);
  auto source = load(c.source);
  if (!source) return fail(source.error().message);
  auto target = load(c.target);
  if (!target) return fail(target.error().message);
  const Clock::time_point start = Clock::now();
  auto bands = transfer(source->mesh, target->mesh,
                        {.from_band = c.from_band, .to_band = to_band, .gain = c.gain, .placement = *placement},
                        {.threads = c.transfer_lod.threads});
  if (!bands) return fail(c.source + " -> " + c.target + ": " + bands.error().message);
  std::fprintf(stderr, "chihat: bands 0..%d of both solids in %.3f s\n", to_band, seconds_since(start));
  std::printf("transfer     bands %d..%d of %s onto %s, gain %g, placement %s\n", c.from_band, to_band,
              c.source.c_str(), c.target.c_str(), c.gain, to_string(*placement));
  return reconstruct_and_write(*bands, *options, c.transfer_out, nullptr, c.transfer_lod);
}

}  // namespace

int run_recon_commands(const ReconCommands& c) {
  if (*c.bands) return run_bands(c);
  if (*c.reconstruct) return run_reconstruct(c);
  if (*c.filter) return run_filter(c);
  if (*c.transfer) return run_transfer(c);
  return -1;
}

}  // namespace chihat::tool
