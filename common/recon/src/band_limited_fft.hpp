#pragma once
// The inverse FFT of a band-limited half spectrum, pruned to the rows that hold coefficients
// (internal to chihat::recon; docs/reconstruction.md, "Inverse FFT").
//
// The half spectrum of FFTW's c2r (dimensions z, y, x; x halved to n/2 + 1) of band b is zero
// outside |k_a| <= b. The 3-D transform is separable: complex transforms along z, then y, then
// c2r along x. Along z only the (2b+1)(b+1) columns with |k_y| <= b, k_x <= b hold anything;
// along y only the n(b+1) columns with k_x <= b; the x pass is complete. At band 32 on 144³ that
// is a third of the complex transforms of a full 3-D c2r. Plans are made once per (n, b) with
// FFTW_ESTIMATE under the library's planner lock and executed on new arrays (FFTW's new-array
// execute, thread-safe), so a level of detail costs no planning.
//
// Ownership: the cache owns its plans (never freed: plans may be in use until process exit).
// Thread safety: get() and execute() may be called from any thread.

#include <fftw3.h>

#include <cstddef>
#include <memory>

#include "chihat/base/result.hpp"

namespace chihat::detail {

class BandLimitedC2r {
 public:
  // The plans for grid n (even) and band b (2(b+1) <= n), shared; kInternal if FFTW cannot plan.
  static Result<std::shared_ptr<const BandLimitedC2r>> get(int n, int band);

  // spectrum: n·n·(n/2+1) values, zero outside |k_a| <= b, destroyed; field: n³ samples (x
  // fastest). Both SIMD-aligned (fftw_malloc, or 64-byte aligned). O(n³ log n), one thread.
  void execute(fftw_complex* spectrum, double* field) const;

  ~BandLimitedC2r();
  BandLimitedC2r(const BandLimitedC2r&) = delete;
  BandLimitedC2r& operator=(const BandLimitedC2r&) = delete;

 private:
  BandLimitedC2r(int n, int band) : n_(n), band_(band) {}
  int n_, band_;
  fftw_plan z_low_ = nullptr;   // z columns with k_y in 0..b
  fftw_plan z_high_ = nullptr;  // z columns with k_y in −b..−1 (stored at n−b..n−1); none at b = 0
  fftw_plan y_ = nullptr;       // y columns with k_x in 0..b, every z
  fftw_plan x_ = nullptr;       // c2r along x, every (y, z)
};

}  // namespace chihat::detail
