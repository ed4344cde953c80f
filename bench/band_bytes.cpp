// band_bytes: bytes per band and reconstruction difference per encoding for bands 0..B of a real
// mesh: what each wire encoding costs and loses on actual model-frame coefficients.
//
// Usage: band_bytes [--bands B] [MESH]   (default: 32 and ../shared/meshes/knight-1k.ply)
// Prints, per band, the value count, the payload bytes of float64 / float32 / quantized16 and
// max |Δc| / max |c| over the band for float32 and quantized16 (float64 is exact), then totals.
#include <algorithm>
#include <complex>
#include <cstdio>
#include <cstdlib>
#include <filesystem>
#include <string>
#include <vector>

#include "bench_cli.hpp"
#include "chihat/bands/band_codec.hpp"
#include "chihat/bands/bands.hpp"
#include "chihat/exact/exact_transform.hpp"
#include "chihat/mesh/mesh_io.hpp"
#include "chihat/exact/model_frame.hpp"

namespace {

// max |decoded - c| / max |c| over the band; -1 when the round trip itself fails.
double relative_difference(const std::vector<std::complex<double>>& c, chihat::BandEncoding e,
                           int band, std::size_t& bytes) {
  auto payload = chihat::encode_band(c, e);
  if (!payload) return -1;
  bytes = payload->size();
  auto back = chihat::decode_band(*payload, e, band);
  if (!back) return -1;
  double worst = 0, largest = 0;
  for (std::size_t i = 0; i < c.size(); ++i) {
    worst = std::max(worst, std::abs((*back)[i] - c[i]));
    largest = std::max(largest, std::abs(c[i]));
  }
  return largest > 0 ? worst / largest : 0;
}

}  // namespace

int main(int argc, char** argv) {
  std::filesystem::path mesh_path =
      std::filesystem::path(CHIHAT_SOURCE_DIR) / ".." / "shared" / "meshes" / "knight-1k.ply";
  int last_band = 32;
  CLI::App app{"band_bytes: bytes per band and max |dc|/max |c| per encoding for bands 0..B"};
  app.add_option("--bands", last_band, "Last band B")->capture_default_str();
  app.add_option("mesh", mesh_path, "The mesh (default: shared/meshes/knight-1k.ply)");
  if (const auto status = chihat::bench::parse_command_line(app, argc, argv)) return *status;
  if (last_band < 0 || last_band > chihat::kMaxSupportedBand) {
    std::fprintf(stderr, "band_bytes: --bands must be in 0..%d\n", chihat::kMaxSupportedBand);
    return 2;
  }
  auto mesh = chihat::read_mesh(mesh_path);
  if (!mesh) {
    std::fprintf(stderr, "band_bytes: %s\n", mesh.error().message.c_str());
    return 1;
  }
  auto frame = chihat::ModelFrame::around(chihat::bounding_box(*mesh));
  if (!frame) {
    std::fprintf(stderr, "band_bytes: %s\n", frame.error().message.c_str());
    return 1;
  }
  const chihat::ExactTransform transform(*mesh);
  std::printf("mesh %s: %zu triangles, frame period %.6g, bands 0..%d\n",
              mesh_path.filename().string().c_str(), transform.triangle_count(), frame->period(),
              last_band);
  std::printf("%5s %8s %10s %10s %10s %12s %12s\n", "band", "values", "f64 bytes", "f32 bytes",
              "q16 bytes", "f32 rel", "q16 rel");
  std::size_t total[3] = {0, 0, 0};
  double worst32 = 0, worst16 = 0;
  for (int b = 0; b <= last_band; ++b) {
    const std::vector<chihat::Wavenumber> ks = chihat::band_wavenumbers(b);
    const std::vector<std::complex<double>> c = chihat::fourier_coefficients(transform, *frame, ks);
    std::size_t bytes[3] = {0, 0, 0};
    const double d64 = relative_difference(c, chihat::BandEncoding::kFloat64, b, bytes[0]);
    const double d32 = relative_difference(c, chihat::BandEncoding::kFloat32, b, bytes[1]);
    const double d16 = relative_difference(c, chihat::BandEncoding::kQuantized16, b, bytes[2]);
    if (d64 != 0 || d32 < 0 || d16 < 0) {
      std::fprintf(stderr, "band_bytes: band %d: round trip failed\n", b);
      return 1;
    }
    for (int e = 0; e < 3; ++e) total[e] += bytes[e];
    worst32 = std::max(worst32, d32);
    worst16 = std::max(worst16, d16);
    std::printf("%5d %8zu %10zu %10zu %10zu %12.3e %12.3e\n", b, c.size(), bytes[0], bytes[1],
                bytes[2], d32, d16);
  }
  std::printf("total %8zu %10zu %10zu %10zu %12.3e %12.3e  (worst band)\n",
              chihat::cumulative_size(last_band), total[0], total[1], total[2], worst32, worst16);
  std::printf(
      "bound              per component: f32 2^-24 relative, q16 s/65534 (<= %.3e in modulus)\n",
      1.4142135623730951 / 65534);
  return 0;
}
