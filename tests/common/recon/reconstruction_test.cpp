// Levels of detail: grid rule, windows, the inverse FFT against the series summed directly, the
// isosurface's closedness and orientation, and the measured error against the original.
#include <gtest/gtest.h>

#include <cmath>
#include <complex>
#include <numbers>
#include <random>
#include <thread>

#include "chihat/bands/bands.hpp"
#include "chihat/mesh/mesh_check.hpp"
#include "chihat/mesh/mesh_distance.hpp"
#include "chihat/mesh/mesh_io.hpp"
#include "chihat/recon/reconstruct.hpp"
#include "support/test_support.hpp"

namespace chihat {
namespace {

using test::bands_of;
using test::reference_mesh;

ReconstructOptions at_band(int band, Window window = Window::kNone) {
  ReconstructOptions o;
  o.band = band;
  o.window = window;
  return o;
}

TEST(Reconstruction, GridRule) {
  EXPECT_EQ(*grid_size_for_band(0), 32);    // the minimum
  EXPECT_EQ(*grid_size_for_band(8), 36);    // 2·9·2 = 36 = 2²·3²
  EXPECT_EQ(*grid_size_for_band(16), 72);   // 68 -> 72
  EXPECT_EQ(*grid_size_for_band(32), 144);  // 132 -> 144
  EXPECT_EQ(*grid_size_for_band(64), 270);  // 260 -> 270
  EXPECT_EQ(*grid_size_for_band(16, 1.0), 36);
  EXPECT_EQ(grid_size_for_band(-1).error().code, ErrorCode::kInvalidArgument);
  EXPECT_EQ(grid_size_for_band(8, 0.5).error().code, ErrorCode::kInvalidArgument);
  EXPECT_EQ(grid_size_for_band(200).error().code, ErrorCode::kLimit);
  for (int b = 0; b <= 100; ++b) {
    const int n = *grid_size_for_band(b);
    EXPECT_EQ(n % 2, 0);
    EXPECT_GE(n, 4 * (b + 1));
  }
}

TEST(Reconstruction, WindowWeights) {
  EXPECT_EQ(window_weight(Window::kNone, 0.9), 1.0);
  EXPECT_EQ(window_weight(Window::kLanczos, 0), 1.0);
  EXPECT_NEAR(window_weight(Window::kLanczos, 0.5, 1), 2 / std::numbers::pi, 1e-15);
  EXPECT_NEAR(window_weight(Window::kLanczos, 0.5), std::pow(2 / std::numbers::pi, 0.25), 1e-15);  // default p
  EXPECT_NEAR(window_weight(Window::kLanczos, 0.5, 2), 4 / (std::numbers::pi * std::numbers::pi), 1e-15);
  EXPECT_NEAR(window_weight(Window::kGaussian, 1.0), 0.5, 1e-15);  // the default weight at the cutoff
  EXPECT_NEAR(window_weight(Window::kGaussian, 1.0, 0.1), 0.1, 1e-15);
  EXPECT_EQ(window_weight(Window::kGaussian, 0), 1.0);
  for (const Window w : {Window::kNone, Window::kLanczos, Window::kGaussian}) {
    EXPECT_EQ(*parse_window(to_string(w)), w);
  }
  EXPECT_FALSE(parse_window("hann").ok());
}

TEST(Reconstruction, CheckBandsNamesTheProblem) {
  const ModelFrame frame = *ModelFrame::from({0, 0, 0}, 1);
  EXPECT_FALSE(check_bands(ModelBands{frame, {}}).ok());
  ModelBands b{frame, {{{0.5, 0}}, std::vector<std::complex<double>>(band_size(1))}};
  EXPECT_TRUE(check_bands(b).ok());
  b.bands[1].pop_back();
  auto err = check_bands(b);
  ASSERT_FALSE(err.ok());
  EXPECT_NE(err.error().message.find("band 1"), std::string::npos) << err.error().message;
  b.bands[1].push_back({std::nan(""), 0});
  EXPECT_FALSE(check_bands(b).ok());
}

// The FFT's placement, sign and half-period shift against χ_b(x) = Σ c_k e^{2πi k·(x−c)/L}
// summed directly over the whole ball (both members of each ±k pair).
TEST(Reconstruction, FieldEqualsTheSeriesSummedDirectly) {
  const ModelBands bands = bands_of(test::make_box({0.1, -0.3, 2.0}, {0.9, 0.4, 2.5}), 6);
  ReconstructOptions o = at_band(6, Window::kLanczos);
  o.grid = 32;
  auto field = sample_indicator(bands, o);
  ASSERT_TRUE(field.ok()) << field.error().message;
  const Vec3 c = bands.frame.centre();
  const double L = bands.frame.period();
  std::mt19937 rng(3);
  std::uniform_int_distribution<int> pick(0, 31);
  for (int trial = 0; trial < 20; ++trial) {
    const int i = pick(rng), j = pick(rng), l = pick(rng);
    const Vec3 x = field->position(i, j, l);
    EXPECT_NEAR(x.x, c.x - L / 2 + i * L / 32, 1e-12);
    double direct = 0;
    for (int b = 0; b <= 6; ++b) {
      const auto ks = band_wavenumbers(b);
      for (std::size_t m = 0; m < ks.size(); ++m) {
        const Wavenumber& k = ks[m];
        const double r = std::sqrt(double(k[0] * k[0] + k[1] * k[1] + k[2] * k[2])) / 7.0;
        const double phase = 2 * std::numbers::pi * (k[0] * (x.x - c.x) + k[1] * (x.y - c.y) + k[2] * (x.z - c.z)) / L;
        const std::complex<double> term = bands.bands[b][m] * window_weight(Window::kLanczos, r) *
                                          std::exp(std::complex<double>(0, phase));
        direct += (k == Wavenumber{0, 0, 0}) ? term.real() : 2 * term.real();
      }
    }
    EXPECT_NEAR(field->at(i, j, l), direct, 1e-12) << i << " " << j << " " << l;
  }
}

TEST(Reconstruction, RefusesBadRequests) {
  const ModelBands bands = bands_of(test::make_box({0, 0, 0}, {1, 1, 1}), 4);
  EXPECT_EQ(reconstruct(bands, at_band(5)).error().code, ErrorCode::kInvalidArgument);
  ReconstructOptions o = at_band(4);
  o.grid = 9;  // odd
  EXPECT_FALSE(reconstruct(bands, o).ok());
  o.grid = 8;  // below 2·(4+1)
  auto err = reconstruct(bands, o);
  ASSERT_FALSE(err.ok());
  EXPECT_NE(err.error().message.find(">= 10"), std::string::npos) << err.error().message;
  o.grid = 10;
  EXPECT_TRUE(reconstruct(bands, o).ok());
}

// A hand-made field: a ball of radius 0.3 (value 1 − |x|/0.6, so 1/2 on the sphere).
Result<SampledField> ball_field(int n, double radius) {
  auto field = SampledField::create(n, {-0.5, -0.5, -0.5}, 1.0 / n);
  if (!field) return field;
  for (int z = 0; z < n; ++z) {
    for (int y = 0; y < n; ++y) {
      for (int x = 0; x < n; ++x) {
        const Vec3 p = field->position(x, y, z);
        field->data()[(std::size_t(z) * n + y) * n + x] = 1 - norm(p) / (2 * radius);
      }
    }
  }
  return field;
}

TEST(Reconstruction, IsosurfaceOfABallIsClosedOutwardAndRight) {
  auto field = ball_field(40, 0.3);
  ASSERT_TRUE(field.ok());
  IsosurfaceStats stats;
  const TriangleMesh mesh = extract_isosurface(*field, 0.5, &stats);
  auto solid = make_solid(mesh, "ball");
  ASSERT_TRUE(solid.ok()) << solid.error().message;
  EXPECT_FALSE(solid->report.flipped);  // outward as extracted
  EXPECT_EQ(solid->report.components, 1u);
  EXPECT_EQ(solid->report.genus, 0);
  EXPECT_EQ(stats.boundary_samples_clamped, 0u);
  const double exact = 4.0 / 3.0 * std::numbers::pi * 0.027;
  EXPECT_NEAR(solid->report.volume / exact, 1.0, 0.01);
  for (const Vec3& v : mesh.vertices) EXPECT_NEAR(norm(v), 0.3, 0.3 * 0.01);
}

TEST(Reconstruction, IsosurfaceStaysClosedWhenSamplesSitOnTheLevelOrTheBoundary) {
  // Quantized values: many samples exactly at 1/2 (degenerate crossings).
  auto field = ball_field(24, 0.3);
  ASSERT_TRUE(field.ok());
  for (std::size_t i = 0; i < field->size(); ++i) field->data()[i] = std::round(field->data()[i] * 4) / 4;
  auto solid = make_solid(extract_isosurface(*field, 0.5), "quantized");
  EXPECT_TRUE(solid.ok()) << solid.error().message;
  // A ball larger than the grid: cut by the frame boundary, still closed.
  auto big = ball_field(24, 0.7);
  ASSERT_TRUE(big.ok());
  IsosurfaceStats stats;
  auto cut = make_solid(extract_isosurface(*big, 0.5, &stats), "cut");
  EXPECT_TRUE(cut.ok()) << cut.error().message;
  EXPECT_GT(stats.boundary_samples_clamped, 0u);
  // Nothing inside: an empty mesh.
  for (std::size_t i = 0; i < big->size(); ++i) big->data()[i] = 0.25;
  EXPECT_TRUE(extract_isosurface(*big, 0.5).triangles.empty());
}

TEST(Reconstruction, RandomFieldsGiveValidSolids) {
  // Band-limited noise: many saddles and ambiguous cubes.
  std::mt19937_64 rng(11);
  std::normal_distribution<double> g;
  for (int trial = 0; trial < 6; ++trial) {
    ModelBands bands{*ModelFrame::from({1, 2, 3}, 2.0), {}};
    for (int b = 0; b <= 7; ++b) {
      std::vector<std::complex<double>> v(band_size(b));
      for (auto& c : v) c = {0.15 * g(rng), 0.15 * g(rng)};
      bands.bands.push_back(v);
    }
    bands.bands[0][0] = 0.5;
    ReconstructOptions o = at_band(7);
    o.grid = 16 + 2 * trial;
    auto r = reconstruct(bands, o);
    ASSERT_TRUE(r.ok());
    ASSERT_FALSE(r->mesh.triangles.empty());
    auto solid = make_solid(r->mesh, "noise");
    EXPECT_TRUE(solid.ok()) << "trial " << trial << ": " << solid.error().message;
  }
}

struct Level {
  int band;
  double hausdorff, chamfer, volume_error;
};

std::vector<Level> levels(const TriangleMesh& original, const ModelBands& bands, std::initializer_list<int> list,
                          Window window) {
  std::vector<Level> out;
  for (const int b : list) {
    auto r = reconstruct(bands, at_band(b, window));
    EXPECT_TRUE(r.ok());
    auto solid = make_solid(r->mesh, "lod");
    EXPECT_TRUE(solid.ok()) << "band " << b << ": " << solid.error().message;
    EXPECT_FALSE(solid->report.flipped);
    auto c = compare_meshes(r->mesh, original, {.samples = 4000});
    EXPECT_TRUE(c.ok());
    out.push_back({b, c->hausdorff_relative, c->chamfer_relative, c->volume_error});
    std::printf("  band %2d %-8s hausdorff %.5f chamfer %.5f volume %+.4f\n", b, to_string(window),
                c->hausdorff_relative, c->chamfer_relative, c->volume_error);
  }
  return out;
}

// Measured (docs/reconstruction.md), band 16 with the default window (Lanczos sinc^0.25):
// Hausdorff 0.0025, Chamfer 0.0004 of the diagonal, volume −0.36 %.
TEST(Reconstruction, SphereErrorDecreasesWithBandAndIsBounded) {
  const TriangleMesh sphere = reference_mesh("icosphere2.off");
  const ModelBands bands = bands_of(sphere, 16);
  for (const Window w : {kDefaultWindow, Window::kNone, Window::kGaussian}) {
    const auto l = levels(sphere, bands, {4, 8, 16}, w);
    for (std::size_t i = 1; i < l.size(); ++i) {
      EXPECT_LT(l[i].hausdorff, l[i - 1].hausdorff) << to_string(w);
      EXPECT_LT(l[i].chamfer, l[i - 1].chamfer) << to_string(w);
      EXPECT_LT(std::abs(l[i].volume_error), std::abs(l[i - 1].volume_error)) << to_string(w);
    }
    EXPECT_LT(l.back().hausdorff, 0.004) << to_string(w);
    EXPECT_LT(l.back().chamfer, 0.0006) << to_string(w);
    EXPECT_LT(std::abs(l.back().volume_error), 0.006) << to_string(w);
  }
}

// Measured: knight-1k at band 16, default window: Hausdorff 0.05, Chamfer 0.003, volume −7 %.
TEST(Reconstruction, RealMeshErrorDecreasesWithBandAndIsBounded) {
  const TriangleMesh knight = reference_mesh("knight-1k.ply");
  const ModelBands bands = bands_of(knight, 16);
  for (const Window w : {kDefaultWindow, Window::kNone}) {
    const auto l = levels(knight, bands, {6, 10, 16}, w);
    for (std::size_t i = 1; i < l.size(); ++i) {
      EXPECT_LT(l[i].hausdorff, l[i - 1].hausdorff) << to_string(w);
      EXPECT_LT(l[i].chamfer, l[i - 1].chamfer) << to_string(w);
      EXPECT_LT(std::abs(l[i].volume_error), std::abs(l[i - 1].volume_error)) << to_string(w);
    }
    EXPECT_LT(l.back().hausdorff, 0.07) << to_string(w);
    EXPECT_LT(l.back().chamfer, 0.005) << to_string(w);
    EXPECT_LT(std::abs(l.back().volume_error), 0.09) << to_string(w);
  }
}

// Pinsky's phenomenon: the spherical partial sums of a ball's indicator oscillate at its centre
// with amplitude 2/π (no window), so the level 1/2 gets a spurious cavity there at some bands
// (band 10 is one). The default window reaches 0 at the cutoff and keeps the centre inside.
TEST(Reconstruction, DefaultWindowRemovesThePinskyCavityOfABall) {
  const TriangleMesh sphere = reference_mesh("icosphere2.off");
  const ModelBands bands = bands_of(sphere, 12);
  auto centre_value = [&](const ReconstructOptions& o) {
    ReconstructOptions centred = o;
    centred.grid = 48;  // sample 24 is the frame centre, the sphere's centre
    auto field = sample_indicator(bands, centred);
    return field->at(24, 24, 24);
  };
  auto plain = reconstruct(bands, at_band(10, Window::kNone));
  ASSERT_TRUE(plain.ok());
  auto cavity = make_solid(plain->mesh, "none");
  ASSERT_TRUE(cavity.ok());
  EXPECT_EQ(cavity->report.components, 2u);  // the sphere and a cavity at its centre
  EXPECT_LT(centre_value(at_band(10, Window::kNone)), 0.5);
  for (int b = 4; b <= 12; ++b) {
    ReconstructOptions o;
    o.band = b;
    auto r = reconstruct(bands, o);
    ASSERT_TRUE(r.ok());
    auto solid = make_solid(r->mesh, "default");
    ASSERT_TRUE(solid.ok());
    EXPECT_EQ(solid->report.components, 1u) << "band " << b;
    EXPECT_GT(centre_value(o), 0.7) << "band " << b;
  }
}

TEST(Reconstruction, LevelLiesInTheOriginalCoordinates) {
  // A torus far from the origin: the level of detail must land where the original is.
  const TriangleMesh torus = test::map_vertices(reference_mesh("torus-32x16.off"),
                                                [](Vec3 v) { return Vec3{v.x + 1000, v.y - 250, 3 * v.z}; });
  const ModelBands bands = bands_of(torus, 12);
  auto r = reconstruct(bands, at_band(12));
  ASSERT_TRUE(r.ok());
  auto solid = make_solid(r->mesh, "torus");
  ASSERT_TRUE(solid.ok()) << solid.error().message;
  EXPECT_EQ(solid->report.genus, 1);
  const BoundingBox a = bounding_box(torus), b = solid->report.bbox;
  const double diagonal = norm(a.extent());
  for (int i = 0; i < 3; ++i) {
    EXPECT_NEAR(a.min[i], b.min[i], 0.02 * diagonal) << i;
    EXPECT_NEAR(a.max[i], b.max[i], 0.02 * diagonal) << i;
  }
}

// FFTW planning is serialised internally; concurrent reconstructions must agree bit for bit.
TEST(Reconstruction, ConcurrentCallsAgree) {
  const ModelBands bands = bands_of(test::make_box({0, 0, 0}, {1, 0.5, 0.25}), 8);
  auto reference = reconstruct(bands, at_band(8, kDefaultWindow));
  ASSERT_TRUE(reference.ok());
  std::vector<TriangleMesh> results(4);
  std::vector<std::thread> threads;
  for (int t = 0; t < 4; ++t) {
    threads.emplace_back([&, t] {
      ReconstructOptions o = at_band(8, kDefaultWindow);
      for (int repeat = 0; repeat < 3; ++repeat) {
        o.grid = 36 + 2 * ((t + repeat) % 2);  // two plan shapes in flight at once
        auto r = reconstruct(bands, o);
        if (r && o.grid == 36) results[static_cast<std::size_t>(t)] = r->mesh;
      }
    });
  }
  for (auto& th : threads) th.join();
  for (const auto& m : results) {
    EXPECT_EQ(m.vertices, reference->mesh.vertices);
    EXPECT_EQ(m.triangles, reference->mesh.triangles);
  }
}

TEST(Reconstruction, ThinSolidAtALowBandIsEmptyNotAnError) {
  // A plate 1/40 as thick as it is wide: below the shortest wavelength at band 2 it never
  // reaches the level 1/2.
  const ModelBands bands = bands_of(test::make_box({0, 0, 0}, {1, 1, 0.025}), 2);
  auto r = reconstruct(bands, at_band(2));
  ASSERT_TRUE(r.ok());
  EXPECT_TRUE(r->mesh.triangles.empty());
}

TEST(Reconstruction, ComputeBandsMatchesTheEngineAndReportsProgress) {
  const TriangleMesh box = test::make_box({0, 0, 0}, {1, 2, 3});
  auto frame = ModelFrame::around(bounding_box(box));
  int calls = 0;
  auto bands = compute_bands(box, *frame, 5, {}, [&](int b, std::size_t n, double s) {
    EXPECT_EQ(b, calls++);
    EXPECT_EQ(n, band_size(b));
    EXPECT_GE(s, 0);
  });
  ASSERT_TRUE(bands.ok());
  EXPECT_EQ(calls, 6);
  EXPECT_EQ(bands->max_band(), 5);
  EXPECT_EQ(bands->coefficient_count(), cumulative_size(5));
  EXPECT_NEAR(bands->bands[0][0].real(), 6 / std::pow(frame->period(), 3), 1e-15);
  EXPECT_FALSE(compute_bands(box, *frame, -1).ok());
  EXPECT_FALSE(compute_bands(box, *frame, kMaxSupportedBand + 1).ok());
}

}  // namespace
}  // namespace chihat
