#pragma once
// The one lock around FFTW's planner for all of chihat::common (internal header).
//
// FFTW's planner (plan creation and destruction, wisdom import/export, fftw_plan_with_nthreads)
// is process-global state and not thread-safe; executing an existing plan on new arrays is.
// Every planner call in this library happens while an FftwPlannerLock is held, so nufft.cpp's
// plan cache and reconstruction.cpp's one-shot plans never overlap. On first use it also turns on
// FFTW's own planner lock (fftw_make_planner_thread_safe), which covers FFTW users outside this
// library, and routes FFTW's threads through oneTBB (the caller's arena bounds FFT threads as it
// bounds everything else). Thread safety: construct from any thread; holding it blocks other
// planners. Cost: one mutex acquisition (plus a one-time FFTW threads initialisation).

#include <fftw3.h>
#include <tbb/parallel_for.h>

#include <cstddef>
#include <mutex>

namespace chihat::detail {

class FftwPlannerLock {
 public:
  // Locks the planner and sets the thread count of plans made while held (>= 1).
  explicit FftwPlannerLock(int plan_threads = 1) : lock_(mutex()) {
    if (!state().initialised) {
      state().threads_ok = fftw_init_threads() != 0;
      if (state().threads_ok) fftw_threads_set_callback(&tbb_parallel_loop, nullptr);
      fftw_make_planner_thread_safe();
      state().initialised = true;
    }
    if (state().threads_ok) fftw_plan_with_nthreads(plan_threads < 1 ? 1 : plan_threads);
  }
  FftwPlannerLock(const FftwPlannerLock&) = delete;
  FftwPlannerLock& operator=(const FftwPlannerLock&) = delete;

  // False when fftw_init_threads failed: plans are then single-threaded.
  bool threads_available() const { return state().threads_ok; }

 private:
  struct State {
    bool initialised = false;
    bool threads_ok = false;
  };
  // Inline functions: one mutex and one state per process whichever translation unit asks.
  static std::mutex& mutex() {
    static std::mutex m;
    return m;
  }
  static State& state() {
    static State s;
    return s;
  }
  static void tbb_parallel_loop(void* (*work)(char*), char* jobdata, std::size_t elsize, int njobs, void*) {
    tbb::parallel_for(0, njobs, [&](int i) { work(jobdata + elsize * static_cast<std::size_t>(i)); });
  }

  std::unique_lock<std::mutex> lock_;
};

}  // namespace chihat::detail
