// chihat: the command-line tool of the transform core (info, eval; bands, reconstruct, filter,
// transfer in recon_commands.cpp).
#include <CLI/CLI.hpp>

#include <charconv>
#include <cmath>
#include <cstdio>
#include <fstream>
#include <iostream>
#include <optional>
#include <sstream>
#include <string>
#include <vector>

#include "chihat/exact/exact_transform.hpp"
#include "chihat/mesh/mesh_check.hpp"
#include "chihat/mesh/mesh_io.hpp"
#include "chihat/mesh/solid_check.hpp"
#include "chihat/base/result.hpp"
#include "recon_commands.hpp"

namespace {

using chihat::Vec3;

constexpr int kExitInvalidInput = 1;
constexpr int kExitUsage = 2;

int fail(const std::string& message, int code = kExitInvalidInput) {
  std::cerr << "chihat: " << message << "\n";
  return code;
}

// Parses "wx wy wz" (whitespace separated, nothing else). Returns an error text or nothing.
std::optional<std::string> parse_frequency(std::string_view text, Vec3& w) {
  std::size_t pos = 0;
  for (int i = 0; i < 3; ++i) {
    while (pos < text.size() && (text[pos] == ' ' || text[pos] == '\t' || text[pos] == ',')) ++pos;
    if (pos == text.size()) return "expected 3 numbers \"wx wy wz\", got " + std::to_string(i);
    double value = 0;
    const char* begin = text.data() + pos;
    auto [end, ec] = std::from_chars(begin, text.data() + text.size(), value);
    if (ec != std::errc() || !std::isfinite(value)) {
      std::size_t len = 0;
      while (pos + len < text.size() && text[pos + len] != ' ' && text[pos + len] != '\t') ++len;
      return "not a finite number: '" + std::string(text.substr(pos, len)) + "'";
    }
    w[i] = value;
    pos = static_cast<std::size_t>(end - text.data());
  }
  while (pos < text.size() && (text[pos] == ' ' || text[pos] == '\t' || text[pos] == '\r')) ++pos;
  if (pos != text.size()) return "trailing text after 3 numbers: '" + std::string(text.substr(pos)) + "'";
  return std::nullopt;
}

std::optional<std::string> read_frequency_stream(std::istream& in, const std::string& name,
                                                 std::vector<Vec3>& out) {
  std::string line;
  for (std::size_t number = 1; std::getline(in, line); ++number) {
    std::size_t first = line.find_first_not_of(" \t\r");
    if (first == std::string::npos || line[first] == '#') continue;
    Vec3 w;
    if (auto err = parse_frequency(std::string_view(line).substr(first), w)) {
      return name + ": line " + std::to_string(number) + ": " + *err;
    }
    out.push_back(w);
  }
  if (in.bad()) return name + ": read error";
  return std::nullopt;
}

chihat::Result<chihat::SolidMesh> load(const std::string& path, bool quiet) {
  auto solid = chihat::load_solid(path);
  if (solid && !quiet) {
    for (const auto& warning : solid->report.warnings) std::cerr << "chihat: warning: " << path << ": " << warning << "\n";
  }
  return solid;
}

int run_info(const std::string& path, bool json, bool allow_overlaps) {
  auto solid = load(path, json);
  if (!solid) return fail(solid.error().message);
  // Closed and oriented is not enough: shells inside or through each other are refused too
  // (chihat/mesh/solid_check.hpp), unless --allow-overlaps accepts them with a warning.
  if (auto once = chihat::require_solid(solid->mesh, path); !once) {
    if (!allow_overlaps) return fail(once.error().message + " (--allow-overlaps accepts it anyway)");
    solid->report.warnings.push_back(once.error().message + " (accepted: --allow-overlaps)");
    std::cerr << "chihat: warning: " << solid->report.warnings.back() << "\n";
  }
  const chihat::MeshReport& r = solid->report;
  char buf[512];
  if (json) {
    std::ostringstream w;
    w << "{\"file\":\"" << path << "\",\"triangles\":" << r.triangles << ",\"vertices\":" << r.vertices
      << ",\"components\":" << r.components << ",\"genus\":" << r.genus;
    std::snprintf(buf, sizeof buf,
                  ",\"volume\":%.17g,\"area\":%.17g,\"bbox\":[[%.17g,%.17g,%.17g],[%.17g,%.17g,%.17g]]",
                  r.volume, r.area, r.bbox.min.x, r.bbox.min.y, r.bbox.min.z, r.bbox.max.x, r.bbox.max.y,
                  r.bbox.max.z);
    w << buf << ",\"flipped\":" << (r.flipped ? "true" : "false") << ",\"dropped_triangles\":" << r.dropped_triangles
      << ",\"zero_area_triangles\":" << r.zero_area_triangles
      << ",\"unreferenced_vertices\":" << r.unreferenced_vertices << ",\"warnings\":[";
    for (std::size_t i = 0; i < r.warnings.size(); ++i) {
      std::string escaped;
      for (char c : r.warnings[i]) {
        if (c == '"' || c == '\\') escaped += '\\';
        escaped += c;
      }
      w << (i ? "," : "") << '"' << escaped << '"';
    }
    w << "],\"valid\":true}";
    std::cout << w.str() << "\n";
    return 0;
  }
  std::printf("file        %s\n", path.c_str());
  std::printf("triangles   %zu\n", r.triangles);
  std::printf("vertices    %zu\n", r.vertices);
  std::printf("components  %zu\n", r.components);
  std::printf("genus       %ld\n", r.genus);
  std::printf("volume      %.17g\n", r.volume);
  std::printf("area        %.17g\n", r.area);
  std::printf("bbox min    %.17g %.17g %.17g\n", r.bbox.min.x, r.bbox.min.y, r.bbox.min.z);
  std::printf("bbox max    %.17g %.17g %.17g\n", r.bbox.max.x, r.bbox.max.y, r.bbox.max.z);
  std::printf("validation  closed, consistently oriented, edge-manifold%s\n",
              r.flipped ? "; was inside out and has been flipped" : "");
  if (r.dropped_triangles) std::printf("dropped     %zu triangles with a repeated vertex\n", r.dropped_triangles);
  if (r.zero_area_triangles) std::printf("zero-area   %zu triangles (kept; they add nothing)\n", r.zero_area_triangles);
  if (r.unreferenced_vertices) std::printf("unused      %zu vertices\n", r.unreferenced_vertices);
  return 0;
}

int run_eval(const std::string& path, const std::vector<std::string>& omegas, const std::string& omega_file,
             int threads) {
  std::vector<Vec3> w;
  for (std::size_t i = 0; i < omegas.size(); ++i) {
    Vec3 v;
    if (auto err = parse_frequency(omegas[i], v)) {
      return fail("--omega #" + std::to_string(i + 1) + ": " + *err, kExitUsage);
    }
    w.push_back(v);
  }
  if (!omega_file.empty()) {
    std::optional<std::string> err;
    if (omega_file == "-") {
      err = read_frequency_stream(std::cin, "<stdin>", w);
    } else {
      std::ifstream in(omega_file);
      if (!in) return fail(omega_file + ": cannot open frequency file");
      err = read_frequency_stream(in, omega_file, w);
    }
    if (err) return fail(*err);
  }
  if (w.empty()) return fail("eval: no frequencies given (use --omega \"wx wy wz\" or --omega-file)", kExitUsage);
  auto solid = load(path, false);
  if (!solid) return fail(solid.error().message);
  const chihat::ExactTransform transform(solid->mesh);
  const auto values = transform.evaluate(w, {.threads = threads});
  std::string out;
  out.reserve(w.size() * 120);
  char line[160];
  for (std::size_t i = 0; i < w.size(); ++i) {
    const int n = std::snprintf(line, sizeof line, "%.17g %.17g %.17g %.17g %.17g\n", w[i].x, w[i].y, w[i].z,
                                values[i].real(), values[i].imag());
    out.append(line, static_cast<std::size_t>(n));
  }
  std::fwrite(out.data(), 1, out.size(), stdout);
  return std::fflush(stdout) == 0 ? 0 : fail("cannot write output");
}

}  // namespace

int main(int argc, char** argv) {
  CLI::App app{"chihat: exact Fourier transform of solids bounded by closed triangle meshes.\n"
               "F(w) = integral over the solid of exp(-2 pi i w.x) dx, w in cycles per mesh unit."};
  app.require_subcommand(1);
  app.set_version_flag("--version", "chihat 0.1.0");

  std::string info_path;
  bool info_json = false;
  auto* info = app.add_subcommand("info", "Validate a mesh and print its statistics (exit 1 if invalid).");
  info->add_option("MESH", info_path, "Mesh file (.obj .off .ply .stl)")->required();
  info->add_flag("--json", info_json, "One JSON object instead of a table");
  bool info_allow_overlaps = false;
  info->add_flag("--allow-overlaps", info_allow_overlaps,
                 "Accept shells inside or through each other (a warning instead of exit 1)");

  std::string eval_path, omega_file;
  std::vector<std::string> omegas;
  int threads = 0;
  auto* eval = app.add_subcommand(
      "eval", "Evaluate F(w) at the given frequencies; prints 'wx wy wz re im' per frequency, %.17g.");
  eval->add_option("MESH", eval_path, "Mesh file (.obj .off .ply .stl)")->required();
  eval->add_option("--omega", omegas, "A frequency \"wx wy wz\" in cycles per mesh unit (repeatable)");
  eval->add_option("--omega-file", omega_file,
                   "File of 'wx wy wz' lines ('-' for stdin); blank lines and '#' lines are skipped");
  eval->add_option("--threads", threads, "Worker threads (0 = all cores)")->check(CLI::Range(0, 1024));
  const auto recon = chihat::tool::add_recon_commands(app);

  try {
    app.parse(argc, argv);
  } catch (const CLI::ParseError& e) {
    // --help and --version exit 0; every usage error exits 2, whatever CLI11's own code is.
    return app.exit(e) == 0 ? 0 : kExitUsage;
  }
  if (*info) return run_info(info_path, info_json, info_allow_overlaps);
  if (*eval) return run_eval(eval_path, omegas, omega_file, threads);
  if (const int rc = chihat::tool::run_recon_commands(*recon); rc >= 0) return rc;
  return kExitUsage;
}
