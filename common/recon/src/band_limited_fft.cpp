#include "band_limited_fft.hpp"

#include <algorithm>
#include <mutex>
#include <string>
#include <utility>
#include <vector>

#include "chihat/spectrum/fftw_planner.hpp"

namespace chihat::detail {

namespace {

// Plans are kept per (n, b): a viewer walks through a few dozen levels, a server reconstructs a
// handful of bands. The oldest is dropped past this many (its plans stay valid while in use).
constexpr std::size_t kCachedPlans = 32;

struct PlanCache {
  std::mutex mutex;
  std::vector<std::pair<std::pair<int, int>, std::shared_ptr<const BandLimitedC2r>>> entries;  // newest last
};

PlanCache& cache() {
  // Never destroyed: a static destructor could run after the planner lock's mutex is gone.
  static auto* c = new PlanCache;
  return *c;
}

struct FftwBuffer {
  void* p;
  explicit FftwBuffer(std::size_t bytes) : p(fftw_malloc(bytes)) {}
  ~FftwBuffer() { fftw_free(p); }
  FftwBuffer(const FftwBuffer&) = delete;
  FftwBuffer& operator=(const FftwBuffer&) = delete;
};

}  // namespace

Result<std::shared_ptr<const BandLimitedC2r>> BandLimitedC2r::get(int n, int band) {
  const std::pair<int, int> key{n, band};
  {
    std::lock_guard lock(cache().mutex);
    for (const auto& [k, plans] : cache().entries) {
      if (k == key) return plans;
    }
  }
  std::shared_ptr<BandLimitedC2r> plans(new BandLimitedC2r(n, band));
  {
    const std::size_t half = static_cast<std::size_t>(n) / 2 + 1;
    const std::size_t nn = static_cast<std::size_t>(n);
    // FFTW_ESTIMATE never touches the arrays; scratch ones give the plans the alignment that every
    // later (fftw_malloc'ed or 64-byte aligned) array has. FFTW_MEASURE executes about twice as
    // fast at bands 32-48 but takes 0.4-0.8 s to plan each (n, b): too slow for a viewer's first
    // levels (docs/reconstruction.md, "Speed").
    FftwBuffer spectrum(nn * nn * half * sizeof(fftw_complex)), field(nn * nn * nn * sizeof(double));
    if (!spectrum.p || !field.p) return make_error(ErrorCode::kLimit, "reconstruct: cannot allocate the FFT's arrays");
    auto* s = static_cast<fftw_complex*>(spectrum.p);
    const int h = static_cast<int>(half);
    const int plane = n * h;
    const unsigned flags = FFTW_ESTIMATE | FFTW_DESTROY_INPUT;
    const detail::FftwPlannerLock planner(1);
    // Along z (stride one plane): howmany = k_x 0..b (stride 1) × k_y rows (stride h).
    const fftw_iodim z_dim{n, plane, plane};
    const fftw_iodim z_low[2] = {{band + 1, 1, 1}, {band + 1, h, h}};
    plans->z_low_ = fftw_plan_guru_dft(1, &z_dim, 2, z_low, s, s, FFTW_BACKWARD, flags);
    if (band > 0) {
      const fftw_iodim z_high[2] = {{band + 1, 1, 1}, {band, h, h}};
      fftw_complex* high = s + static_cast<std::size_t>(n - band) * half;
      plans->z_high_ = fftw_plan_guru_dft(1, &z_dim, 2, z_high, high, high, FFTW_BACKWARD, flags);
    }
    // Along y (stride h): k_x 0..b × every z plane.
    const fftw_iodim y_dim{n, h, h};
    const fftw_iodim y_many[2] = {{band + 1, 1, 1}, {n, plane, plane}};
    plans->y_ = fftw_plan_guru_dft(1, &y_dim, 2, y_many, s, s, FFTW_BACKWARD, flags);
    // Along x: n² rows of h complex values into n reals each.
    plans->x_ = fftw_plan_many_dft_c2r(1, &n, n * n, s, nullptr, 1, h, static_cast<double*>(field.p), nullptr, 1, n,
                                       flags);
  }
  if (!plans->z_low_ || (band > 0 && !plans->z_high_) || !plans->y_ || !plans->x_) {
    return make_error(ErrorCode::kInternal, "reconstruct: FFTW could not plan the " + std::to_string(n) +
                                                "^3 inverse transform of band " + std::to_string(band));
  }
  std::shared_ptr<const BandLimitedC2r> evicted;
  std::lock_guard lock(cache().mutex);
  auto& entries = cache().entries;
  for (const auto& [k, existing] : entries) {
    if (k == key) return existing;  // planned meanwhile by another thread; ours is dropped
  }
  if (entries.size() >= kCachedPlans) {
    evicted = std::move(entries.front().second);  // released after the lock (its destructor plans)
    entries.erase(entries.begin());
  }
  entries.emplace_back(key, plans);
  return std::shared_ptr<const BandLimitedC2r>(plans);
}

void BandLimitedC2r::execute(fftw_complex* spectrum, double* field) const {
  const std::size_t half = static_cast<std::size_t>(n_) / 2 + 1;
  fftw_execute_dft(z_low_, spectrum, spectrum);
  if (z_high_) {
    fftw_complex* high = spectrum + static_cast<std::size_t>(n_ - band_) * half;
    fftw_execute_dft(z_high_, high, high);
  }
  fftw_execute_dft(y_, spectrum, spectrum);
  fftw_execute_dft_c2r(x_, spectrum, field);
}

BandLimitedC2r::~BandLimitedC2r() {
  const detail::FftwPlannerLock planner(1);
  for (fftw_plan p : {z_low_, z_high_, y_, x_}) {
    if (p) fftw_destroy_plan(p);
  }
}

}  // namespace chihat::detail
