// SpectrumRun's planning stages: the mesh's volume and area, the fine grid's parameters, the
// quadrature plan (split, bin and sort the triangle pieces) and the choice of the kernel width and
// the low band by the cost model. docs/spectrum-engine.md §2–3.
#include "spectrum_run.hpp"

#include <tbb/blocked_range.h>
#include <tbb/parallel_for.h>
#include <tbb/parallel_sort.h>
#include <tbb/task_arena.h>

#include <algorithm>
#include <cmath>
#include <complex>
#include <cstdint>
#include <functional>
#include <limits>
#include <numeric>
#include <span>
#include <string>
#include <utility>

namespace chihat::spectrum_detail {

namespace {
constexpr std::size_t kPlaneFields = 5;  // unit normal (3), offset in periods, area
}  // namespace

Result<bool> check_spectrum_input(const TriangleMesh& mesh, int K, const SpectrumOptions& options) {
  if (K < 0 || K > SpectrumEngine::kMaxBand) {
    return make_error(ErrorCode::kInvalidArgument, "spectrum: K must be in 0.." + std::to_string(SpectrumEngine::kMaxBand));
  }
  if (!(options.tolerance > 0) || !std::isfinite(options.tolerance) || !(options.sigma >= 1.25) ||
      !(options.sigma <= 4)) {
    return make_error(ErrorCode::kInvalidArgument, "spectrum: tolerance must be > 0, sigma in [1.25, 4]");
  }
  if (!(options.reference_volume >= 0) || !std::isfinite(options.reference_volume)) {
    return make_error(ErrorCode::kInvalidArgument, "spectrum: reference_volume must be finite and >= 0");
  }
  if (mesh.triangles.empty()) return make_error(ErrorCode::kInvalidMesh, "spectrum: mesh has no triangles");
  if (mesh.triangles.size() > std::numeric_limits<std::uint32_t>::max() / 2) {
    return make_error(ErrorCode::kLimit, "spectrum: too many triangles");
  }
  for (const Triangle& t : mesh.triangles) {
    for (std::uint32_t v : t) {
      if (v >= mesh.vertices.size()) return make_error(ErrorCode::kInvalidArgument, "spectrum: vertex index out of range");
    }
  }
  for (const Vec3& v : mesh.vertices) {
    if (!std::isfinite(v.x) || !std::isfinite(v.y) || !std::isfinite(v.z)) {
      return make_error(ErrorCode::kInvalidArgument, "spectrum: non-finite vertex");
    }
  }
  return true;
}

Result<bool> SpectrumRun::measure_mesh() {
  double vcomp = 0;
  // Per triangle: its unit normal, plane offset and area (kPlaneFields doubles), for the plane
  // grouping below.
  std::vector<double> planes;
  if (options_.error_sum == ErrorSum::kPlanes) planes.resize(kPlaneFields * T_);
  for (std::size_t t = 0; t < T_; ++t) {
    const Triangle& tri = mesh_.triangles[t];
    const Vec3 a = mesh_.vertices[tri[0]] - centre_, b = mesh_.vertices[tri[1]] - centre_,
               c = mesh_.vertices[tri[2]] - centre_;
    const double y = det(a, b, c) / 6 - vcomp;
    const double s = volume_ + y;
    vcomp = (s - volume_) - y;
    volume_ = s;
    const Vec3 normal = cross(b - a, c - a);
    const double twice_area = norm(normal);
    area_ += 0.5 * twice_area;
    if (!planes.empty() && twice_area > 0) {
      const Vec3 unit = (1.0 / twice_area) * normal;
      double* plane = &planes[kPlaneFields * t];
      plane[0] = unit.x, plane[1] = unit.y, plane[2] = unit.z;
      plane[3] = dot(unit, a) / L_;
      plane[4] = 0.5 * twice_area;
    }
  }
  stats_.volume = volume_;
  stats_.area = area_;
  error_area_ = area_;
  if (!planes.empty()) measure_planes(planes);
  stats_.error_area = error_area_;
  // The NUFFT's error bound, ε_w times this: √3·S, each component's strengths summing to <= S.
  // (The sharper ‖(S_x, S_y, S_z)‖, Σ_q|s_{q,c}| per component, was tried: on the axis-aligned
  // unit cube it chose w = 12 instead of 13 and the error rose from 4e−14 to 4.9e−13, half the
  // tolerance, so the error model's constant C, calibrated against √3·S, is not loose enough
  // for it.)
  nufft_mass_ = std::sqrt(3.0) * error_area_;
  // A part of a mesh (reference_volume set) may bound no volume; its budget is the whole's.
  if (options_.reference_volume > 0) {
    V_ = options_.reference_volume;
    return true;
  }
  if (!(std::abs(volume_) > 0)) return make_error(ErrorCode::kInvalidMesh, "spectrum: the mesh bounds no volume");
  V_ = std::abs(volume_);
  return true;
}

// ErrorSum::kPlanes: triangles whose planes agree to 1e−9 (unit normal, and offset in periods)
// form one group whose errors add in phase. Few groups can always be brought into phase by some
// wavenumber of the cube, so the z² largest groups are summed aligned; the rest add with
// independent phases, z times their root sum of squares. The error bounds then scale with
//   S_err = min(S, Σ_{z² largest} A_g + z·√(Σ_{others} A_g²))
// instead of the area S. A plane split across a rounding boundary of the key counts as two
// groups; two planes sharing a key merge (the sum rises: safe). O(T log T).
void SpectrumRun::measure_planes(const std::vector<double>& planes) {
  std::vector<std::pair<std::uint64_t, double>> keyed(T_);
  tbb::parallel_for(tbb::blocked_range<std::size_t>(0, T_, 4096), [&](const tbb::blocked_range<std::size_t>& r) {
    for (std::size_t t = r.begin(); t != r.end(); ++t) {
      const double* plane = &planes[kPlaneFields * t];
      std::uint64_t key = 0x9E3779B97F4A7C15ull;
      for (int j = 0; j < 4; ++j) {
        const auto q = static_cast<std::int64_t>(std::llround(plane[j] * 1e9));
        key ^= static_cast<std::uint64_t>(q) + 0x9E3779B97F4A7C15ull + (key << 6) + (key >> 2);
      }
      keyed[t] = {key, plane[4]};
    }
  });
  tbb::parallel_sort(keyed.begin(), keyed.end());
  std::vector<double> groups;
  for (std::size_t i = 0; i < keyed.size();) {
    double group = 0;
    std::size_t j = i;
    for (; j < keyed.size() && keyed[j].first == keyed[i].first; ++j) group += keyed[j].second;
    groups.push_back(group);
    i = j;
  }
  const double z = SpectrumEngine::kPhaseSafety;
  const std::size_t aligned = std::min(groups.size(), static_cast<std::size_t>(z * z));
  std::nth_element(groups.begin(), groups.begin() + static_cast<std::ptrdiff_t>(aligned), groups.end(), std::greater<>());
  double largest = 0, rest = 0;
  for (std::size_t g = 0; g < groups.size(); ++g) {
    if (g < aligned) {
      largest += groups[g];
    } else {
      rest += groups[g] * groups[g];
    }
  }
  stats_.plane_groups = groups.size();
  error_area_ = std::min(area_, largest + z * std::sqrt(rest));
}

void SpectrumRun::set_grid_parameters() {
  const int N = 2 * K_ + 1;
  n_ = nufft::fine_grid_size(N, options_.sigma, nufft::kMaxWidth);
  sigma_ = static_cast<double>(n_) / N;
  scale_ = n_ / L_;
  kappa_ = 2 * kPi * K_ / n_;
  // Bins of >= 2R + 16 + 1 cells: a piece's footprint reaches R + 16 cells at most past its bin
  // (its points within R, kernel rows of <= 16 cells), so bins two apart never share a cell
  // and the 8 parity classes can be spread in parallel without locks.
  nb_ = n_ / static_cast<int>(2 * kMaxPieceRadius + nufft::kPad + 1);
  nb_ -= nb_ % 2;
  if (nb_ < 2) nb_ = 1;
  bins_ = static_cast<std::size_t>(nb_) * nb_ * nb_;
}

// Quadrature: |ΔG| <= ε_q·S must give |ΔF| <= share·tol·V at the largest |k| (>= K) where the
// error concentrates (it grows like |k|^{2n}, the allowance only like |k|).
Result<bool> SpectrumRun::plan_quadrature(double share) {
  const double eps_quad = share * tol_ * V_ * 2 * kPi * K_ / (L_ * error_area_);
  chooser_.emplace(model_, 0.5 * eps_quad);
  const double cap = 0.9 * std::min(chooser_->max_line_span(), chooser_->max_ramp_span());
  split_triangles(cap);
  if (pieces_ > std::numeric_limits<std::uint32_t>::max()) {
    return make_error(ErrorCode::kLimit, "spectrum: too many triangle pieces");
  }
  std::vector<std::uint32_t> bin_of(pieces_), cell_of(pieces_);
  std::vector<std::uint16_t> points_of(pieces_);
  bin_pieces(*chooser_, bin_of, cell_of, points_of);
  sort_pieces_by_bin(bin_of, cell_of, points_of);
  return true;
}

// Pass 0: the split m of every triangle into m² pieces, small enough in cells and in phase span.
void SpectrumRun::split_triangles(double cap) {
  split_.assign(T_, 0);
  tbb::parallel_for(tbb::blocked_range<std::size_t>(0, T_, 4096), [&](const tbb::blocked_range<std::size_t>& r) {
    SpreadJob geometry;
    geometry.mesh = &mesh_;
    geometry.centre = centre_;
    geometry.scale = scale_;
    for (std::size_t t = r.begin(); t != r.end(); ++t) {
      double q[3][3];
      Vec3 normal;
      triangle_cells(geometry, static_cast<std::uint32_t>(t), q, normal);
      double radius = 0, longest = 0;
      for (int d = 0; d < 3; ++d) {
        const double g = (q[0][d] + q[1][d] + q[2][d]) / 3;
        for (int v = 0; v < 3; ++v) radius = std::max(radius, std::abs(q[v][d] - g));
      }
      longest = kappa_ * std::max({l1(q[0], q[1]), l1(q[1], q[2]), l1(q[2], q[0])});
      const double m = std::max({1.0, std::ceil(radius / kMaxPieceRadius), std::ceil(longest / cap)});
      split_[t] = static_cast<std::uint16_t>(std::min(m, 255.0));
    }
  });
  offset_.assign(T_ + 1, 0);
  for (std::size_t t = 0; t < T_; ++t) offset_[t + 1] = offset_[t] + std::uint64_t{split_[t]} * split_[t];
  pieces_ = static_cast<std::size_t>(offset_[T_]);
  stats_.pieces = pieces_;
}

// Pass 1: the bin (by centroid cell), batch cell and point count of every piece.
void SpectrumRun::bin_pieces(const DuffyRuleChooser& chooser, std::vector<std::uint32_t>& bin_of,
                             std::vector<std::uint32_t>& cell_of, std::vector<std::uint16_t>& points_of) {
  const int cells_per_axis = static_cast<int>(std::ceil(n_ / kBatchSpan));
  job_ = SpreadJob{};
  job_.mesh = &mesh_;
  job_.split = split_.data();
  job_.centre = centre_;
  job_.scale = scale_;
  job_.n = n_;
  job_.kappa = kappa_;
  job_.chooser = &chooser;
  job_.rules = &model_.rules();
  const int n = n_, nb = nb_;
  tbb::parallel_for(tbb::blocked_range<std::size_t>(0, T_, 1024), [&](const tbb::blocked_range<std::size_t>& r) {
    Piece piece;
    for (std::size_t t = r.begin(); t != r.end(); ++t) {
      double q[3][3];
      Vec3 normal;
      triangle_cells(job_, static_cast<std::uint32_t>(t), q, normal);
      const int m = split_[t];
      for (std::uint32_t sub = 0; sub < static_cast<std::uint32_t>(m * m); ++sub) {
        make_piece(q, normal, m, sub, n, piece);
        const std::size_t idx = static_cast<std::size_t>(offset_[t]) + sub;
        std::size_t b = 0;
        for (int d = 2; d >= 0; --d) {
          const int bd = std::min(nb - 1, static_cast<int>(piece.centroid[d] * nb / n));
          b = b * static_cast<std::size_t>(nb) + static_cast<std::size_t>(bd);
        }
        bin_of[idx] = static_cast<std::uint32_t>(b);
        std::uint32_t c = 0;
        for (int d = 2; d >= 0; --d) {
          const int cd = std::min(cells_per_axis - 1, static_cast<int>(piece.centroid[d] / kBatchSpan));
          c = c * static_cast<std::uint32_t>(cells_per_axis) + static_cast<std::uint32_t>(cd);
        }
        cell_of[idx] = c;
        if (piece.normal == Vec3{}) {
          points_of[idx] = 0;
        } else {
          const RuleChoice rule = choose_rule(piece.p, kappa_, chooser);
          points_of[idx] = static_cast<std::uint16_t>(rule.ns * rule.nt);
        }
      }
    }
  });
  M_ = 0;
  for (std::uint16_t p : points_of) M_ += p;
  stats_.points = M_;
}

// Counting sort of the pieces by bin (stable: mesh order inside a bin), then inside each bin by
// batch cell.
void SpectrumRun::sort_pieces_by_bin(const std::vector<std::uint32_t>& bin_of, const std::vector<std::uint32_t>& cell_of,
                                     const std::vector<std::uint16_t>& points_of) {
  bin_start_.assign(bins_ + 1, 0);
  for (std::uint32_t b : bin_of) ++bin_start_[b + 1];
  for (std::size_t b = 0; b < bins_; ++b) bin_start_[b + 1] += bin_start_[b];
  refs_.assign(pieces_, PieceRef{});
  piece_points_.assign(pieces_, 0);
  std::vector<std::uint32_t> slot_cell(pieces_);
  std::vector<std::size_t> cursor(bin_start_.begin(), bin_start_.end() - 1);
  for (std::size_t t = 0; t < T_; ++t) {
    for (std::uint64_t i = offset_[t]; i < offset_[t + 1]; ++i) {
      const std::size_t slot = cursor[bin_of[i]]++;
      refs_[slot] = {static_cast<std::uint32_t>(t), static_cast<std::uint32_t>(i - offset_[t])};
      piece_points_[slot] = points_of[i];
      slot_cell[slot] = cell_of[i];
    }
  }
  // Inside a bin, pieces in order of their batch-sized cell (stable, so deterministic): the
  // spreader batches consecutive pieces within kBatchSpan cells, and in mesh order those
  // batches averaged 70 points; sorted, they fill up (docs/spectrum-engine.md §4).
  tbb::parallel_for(tbb::blocked_range<std::size_t>(0, bins_, 8), [&](const tbb::blocked_range<std::size_t>& r) {
    std::vector<std::size_t> order;
    std::vector<PieceRef> refs_tmp;
    std::vector<std::uint32_t> points_tmp;
    for (std::size_t b = r.begin(); b != r.end(); ++b) {
      const std::size_t lo = bin_start_[b], hi = bin_start_[b + 1];
      if (hi - lo < 2) continue;
      order.resize(hi - lo);
      for (std::size_t i = 0; i < order.size(); ++i) order[i] = lo + i;
      std::stable_sort(order.begin(), order.end(), [&](std::size_t x, std::size_t y) { return slot_cell[x] < slot_cell[y]; });
      refs_tmp.resize(order.size());
      points_tmp.resize(order.size());
      for (std::size_t i = 0; i < order.size(); ++i) {
        refs_tmp[i] = refs_[order[i]];
        points_tmp[i] = piece_points_[order[i]];
      }
      std::copy(refs_tmp.begin(), refs_tmp.end(), refs_.begin() + static_cast<std::ptrdiff_t>(lo));
      std::copy(points_tmp.begin(), points_tmp.end(), piece_points_.begin() + static_cast<std::ptrdiff_t>(lo));
    }
  });
}

// Width and low band minimise the modelled cost. The NUFFT error |ΔG| <= √3·ε_w·S becomes
// |ΔF| <= √3·ε_w·S·L/(2π|k|): modes with |k| < k_req = √3·ε_w·S·L/(2π·share·tol·V) go to the
// low band (share = kNufftShare).
double SpectrumRun::low_radius(int w) const {
  return nufft::predicted_error(w, sigma_) * nufft_mass_ * L_ / (2 * kPi * kNufftShare * tol_ * V_);
}

double low_modes(double radius) { return radius <= 1 ? 0.0 : 2.0 / 3.0 * kPi * radius * radius * radius; }

// The points of a rule for `band` over the whole mesh, estimated from a sample of triangles.
double SpectrumRun::band_points(int band) const {
  const double eps_band = kQuadratureShare * tol_ * V_ * 2 * kPi * band / (L_ * error_area_);
  const DuffyRuleChooser band_chooser(model_, 0.5 * eps_band);
  const double kappa_band = 2 * kPi * band / L_;
  const double band_cap = 0.9 * std::min(band_chooser.max_line_span(), band_chooser.max_ramp_span());
  const std::size_t step = std::max<std::size_t>(1, T_ / 2000);
  double points = 0, samples = 0;
  for (std::size_t t = 0; t < T_; t += step, samples += 1) {
    const Triangle& tri = mesh_.triangles[t];
    double q[3][3];
    for (int j = 0; j < 3; ++j) {
      const Vec3 v = mesh_.vertices[tri[static_cast<std::size_t>(j)]] - centre_;
      q[j][0] = v.x, q[j][1] = v.y, q[j][2] = v.z;
    }
    const double longest = kappa_band * std::max({l1(q[0], q[1]), l1(q[1], q[2]), l1(q[2], q[0])});
    const double m = std::max(1.0, std::ceil(longest / band_cap));
    const RuleChoice rule = choose_rule(q, kappa_band / m, band_chooser);
    points += m * m * rule.ns * rule.nt;
  }
  return points / std::max(samples, 1.0) * static_cast<double>(T_);
}

// The low band's cost, three ways: direct sums over a coarse rule (~3 points per triangle), the
// exact frame engine's surface form, or (top level only) a second, small NUFFT of a rule for K' = ⌈r⌉ with w = 16,
// i.e. this engine on K'.
double SpectrumRun::low_cost(double r, LowMethod* method) const {
  const double modes = low_modes(r);
  if (modes == 0) {
    if (method) *method = LowMethod::kNone;
    return 0.0;
  }
  const int band = static_cast<int>(std::ceil(r));
  const double points = band_points(band);
  double best = points * (modes * SpectrumEngine::kLowNsPerPointMode + SpectrumEngine::kPointNs);
  LowMethod m = LowMethod::kDirect;
  // Not for a part of a mesh: the fan's share of a part differs from the surface form's, and the
  // parts' sum is right only if every part uses the same form for a mode.
  // The exact frame engine (its surface form for every mode): its construction, then each mode.
  const double exact = static_cast<double>(T_) * (SpectrumEngine::kFrameNsPerTriangle + modes * SpectrumEngine::kFrameNsPerPair);
  if (exact < best && !(options_.reference_volume > 0)) best = exact, m = LowMethod::kExact;
  if (depth_ == 0 && band >= 3 && band < K_) {
    const int nb_cells = nufft::fine_grid_size(2 * band + 1, options_.sigma, nufft::kMaxWidth);
    const double cells = std::pow(static_cast<double>(nb_cells), 3);
    const double nufft_cost = points * (SpectrumEngine::kSpreadNsPerCell * 4096 + SpectrumEngine::kPointNs) +
                              SpectrumEngine::kFftNsPerCellLog * cells * std::log2(cells) + 4 * cells;
    if (nufft_cost < best) best = nufft_cost, m = LowMethod::kNufft;
  }
  if (method) *method = m;
  return best;
}

WidthChoice SpectrumRun::choose_width() const {
  WidthChoice choice;
  double best_cost = std::numeric_limits<double>::infinity();
  for (int w : kSpreadWidths) {
    const double r = low_radius(w);
    if (r > 0.5 * K_ + 1) continue;  // the low band would be a large part of the spectrum
    const double cost = static_cast<double>(M_) * SpectrumEngine::kSpreadNsPerCell * w * w * w + low_cost(r, nullptr);
    if (cost < best_cost) {
      best_cost = cost;
      choice.width = w;
    }
  }
  choice.low_radius = low_radius(choice.width);
  (void)low_cost(choice.low_radius, &choice.low_method);
  return choice;
}

}  // namespace chihat::spectrum_detail
