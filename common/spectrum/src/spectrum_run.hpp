#pragma once
// Private to chihat::spectrum: one call of SpectrumEngine::compute as named stages
// (spectrum_plan.cpp: measure, plan the quadrature, choose the width and the low band;
// spectrum_run.cpp: the grid choice, the NUFFT plan with the pieces as its point source, low
// band, assembly).
// Ownership: borrows the mesh, frame, options and error model for its lifetime. Thread safety:
// one run per thread; its parallel stages use the caller's oneTBB arena.

#include <chrono>
#include <complex>
#include <cstddef>
#include <cstdint>
#include <functional>
#include <optional>
#include <span>
#include <vector>

#include "chihat/exact/model_frame.hpp"
#include "chihat/mesh/mesh.hpp"
#include "chihat/spectrum/nufft.hpp"
#include "chihat/spectrum/nufft_plan.hpp"
#include "chihat/spectrum/spectrum_engine.hpp"
#include "chihat/spectrum/triangle_quadrature.hpp"
#include "low_band.hpp"
#include "spread_pieces.hpp"

namespace chihat::spectrum_detail {

using Clock = std::chrono::steady_clock;
inline double since(Clock::time_point t0) { return std::chrono::duration<double>(Clock::now() - t0).count(); }

// Budget shares of the tolerance.
inline constexpr double kQuadratureShare = 0.25, kNufftShare = 0.5, kLowShare = 0.25;
// Per-thread fine grids are used (instead of colored bins) when the extra grids need at most this.
inline constexpr std::size_t kPrivateGridBudget = std::size_t{96} << 20;

// kInvalidArgument / kInvalidMesh / kLimit for what SpectrumEngine::coefficients refuses. O(V + T).
Result<bool> check_spectrum_input(const TriangleMesh& mesh, int K, const SpectrumOptions& options);

enum class LowMethod { kNone, kDirect, kExact, kNufft };

// The kernel width and the low band chosen for a run.
struct WidthChoice {
  int width = nufft::kMaxWidth;
  double low_radius = 0;  // k_req: modes with |k| below it go to the low band
  LowMethod low_method = LowMethod::kNone;
};

// The binned pieces of a run as the NUFFT plan's point source: their Duffy nodes are spread by
// the vectorised spreader (spread_function(), spreader.cpp). With several grids (private, one per
// thread), contiguous chunks of the bin-sorted pieces with equal point counts, chunk g into grid
// g; with one, the bins in 8 parity classes, the bins of one class in parallel (colored bins,
// disjoint cells). Borrows the job and the arrays; the job's kernel and strides come from the plan.
class PieceSource final : public nufft::PointSource {
 public:
  PieceSource(const SpreadJob& job, std::span<const PieceRef> refs, std::span<const std::uint32_t> piece_points,
              std::span<const std::size_t> bin_start, int nb, std::size_t points)
      : job_(job), refs_(refs), piece_points_(piece_points), bin_start_(bin_start), nb_(nb), points_(points) {}
  void spread(const nufft::SpreadTarget& target) const override;

 private:
  void spread_chunks(const SpreadJob& job, std::span<double* const> grids) const;
  void spread_colored(const SpreadJob& job, double* grid) const;
  const SpreadJob& job_;
  std::span<const PieceRef> refs_;
  std::span<const std::uint32_t> piece_points_;
  std::span<const std::size_t> bin_start_;
  int nb_;
  std::size_t points_;
};

// The spectrum of |k|∞ <= K on a smaller grid, for the low band (SpectrumEngine::compute one
// level down).
using InnerSpectrum = std::function<Result<CoefficientGrid>(int K, SpectrumStats* stats)>;

// One call of SpectrumEngine::compute as its stages (docs/spectrum-engine.md): measure the mesh,
// plan the quadrature for a share of the tolerance, choose the kernel width and the low band
// (and replan with the share left over), make the NUFFT plan (fine grids, FFT) and execute it
// on the pieces, sum the low band, assemble the coefficients. The members are what one stage hands to the next. Stages that run
// in parallel do so in the caller's oneTBB arena.
class SpectrumRun {
 public:
  SpectrumRun(const TriangleMesh& mesh, const ModelFrame& frame, int K, const SpectrumOptions& options,
              const QuadratureErrorModel& model, int depth, InnerSpectrum inner, SpectrumStats& stats)
      : mesh_(mesh), frame_(frame), K_(K), options_(options), model_(model), depth_(depth), inner_(std::move(inner)),
        stats_(stats), centre_(frame.centre()), L_(frame.period()), T_(mesh.triangles.size()), tol_(options.tolerance) {}

  // Volume (the k = 0 coefficient, about the centre: no cancellation from a far origin) and
  // area; kInvalidMesh for a mesh that bounds no volume.
  Result<bool> measure_mesh();
  double volume() const { return volume_; }

  // Every stage after measure_mesh, for K >= 1, filling `out` (already sized (2K + 1)³).
  Result<bool> run(Clock::time_point t_start, CoefficientGrid& out);

 private:
  void measure_planes(const std::vector<double>& normals);
  void set_grid_parameters();
  Result<bool> plan_quadrature(double share);
  void split_triangles(double cap);
  void bin_pieces(const DuffyRuleChooser& chooser, std::vector<std::uint32_t>& bin_of, std::vector<std::uint32_t>& cell_of,
                  std::vector<std::uint16_t>& points_of);
  void sort_pieces_by_bin(const std::vector<std::uint32_t>& bin_of, const std::vector<std::uint32_t>& cell_of,
                          const std::vector<std::uint16_t>& points_of);
  double low_radius(int w) const;
  double band_points(int band) const;
  double low_cost(double radius, LowMethod* method) const;
  WidthChoice choose_width() const;
  Result<nufft::GridOptions> choose_grids();
  Result<LowBand> low_band(const WidthChoice& choice);
  std::vector<std::complex<double>> direct_sums(std::span<const Wavenumber> modes, int box, std::size_t& points) const;
  void assemble(const nufft::Type1Modes& modes, const LowBand& low, double k_req, CoefficientGrid& out) const;

  const TriangleMesh& mesh_;
  const ModelFrame& frame_;
  const int K_;
  const SpectrumOptions& options_;
  const QuadratureErrorModel& model_;
  const int depth_;
  const InnerSpectrum inner_;
  SpectrumStats& stats_;
  const Vec3 centre_;
  const double L_;
  const std::size_t T_;
  const double tol_;
  // area_: the mesh's; error_area_: what the error bounds scale with (ErrorSum, measure_mesh).
  double volume_ = 0, area_ = 0, error_area_ = 0, V_ = 0, nufft_mass_ = 0;
  int threads_ = 1;
  // Grid parameters: n is fixed by σ (and a floor of 2·kMaxWidth cells), so the quadrature, which
  // depends on n only through the cell size, can be planned before the width is chosen.
  int n_ = 0;
  double sigma_ = 0, scale_ = 0, kappa_ = 0;
  int nb_ = 1;
  std::size_t bins_ = 1;
  // The quadrature plan (passes 0 and 1) for a share of the tolerance.
  double quad_share_ = kQuadratureShare;
  std::optional<DuffyRuleChooser> chooser_;
  std::vector<std::uint16_t> split_;
  std::vector<std::uint64_t> offset_;
  std::size_t pieces_ = 0, M_ = 0;
  std::vector<std::size_t> bin_start_;
  std::vector<PieceRef> refs_;
  std::vector<std::uint32_t> piece_points_;
  SpreadJob job_;
};

}  // namespace chihat::spectrum_detail
