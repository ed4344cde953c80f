// The tour mode (--tour SECONDS): the measurement behind docs/viewer.md's "stays interactive".
// The camera orbits by itself in a fixed cycle — turning for kTurnSeconds, then still for
// kHoldSeconds, long enough for the view to settle (settle_seconds_) and, in frustum mode, for
// the new view's stream to be requested and its levels to arrive — while the main loop draws
// continuously. Every frame's time is kept, and per stream the time from its request to its first
// level on screen (a reconstructed level or the final mesh, whichever the view shows first). At the
// end one summary line goes to stdout.

#include <algorithm>
#include <cstdio>
#include <vector>

#include "app.hpp"

namespace chihat::viewer {

namespace {

constexpr float kTurnSeconds = 0.6f;
constexpr float kHoldSeconds = 2.4f;
constexpr float kTurnRadiansPerSecond = 0.7f;  // 24° per turn

// The q-quantile (0..1) of `values` (nearest rank); 0 for none.
double quantile(std::vector<double> values, double q) {
  if (values.empty()) return 0;
  const std::size_t i = std::min(values.size() - 1, static_cast<std::size_t>(q * static_cast<double>(values.size())));
  std::nth_element(values.begin(), values.begin() + static_cast<std::ptrdiff_t>(i), values.end());
  return values[i];
}

}  // namespace

void App::tour_move(float dt) {
  tour_clock_ += dt;
  if (tour_clock_ >= kTurnSeconds + kHoldSeconds) tour_clock_ = 0;
  if (tour_clock_ < kTurnSeconds) camera_.orbit(kTurnRadiansPerSecond * dt, 0.0f);
}

void App::tour_frame(double frame_seconds) {
  // The first frames open the window and compile shaders: not the interactive loop.
  if (std::chrono::duration<double>(Clock::now() - tour_start_).count() > 1.0) {
    tour_frame_seconds_.push_back(frame_seconds);
  }
}

void App::tour_level_shown() {
  const double at = std::chrono::duration<double>(Clock::now() - tour_start_).count();
  if (tour_streams_.empty() || tour_streams_.back().generation != shown_->generation) {
    // The first stream (opened with the source, before the loop) or one requested elsewhere.
    tour_streams_.push_back({shown_->generation, 0});
  }
  TourStream& s = tour_streams_.back();
  if (s.first_level < 0) s.first_level = at - s.requested;
  ++s.levels;
  s.last_band = shown_->band;
}

int App::tour_report() const {
  std::vector<double> to_first;
  int levels = 0;
  for (const TourStream& s : tour_streams_) {
    if (s.first_level >= 0) to_first.push_back(s.first_level);
    levels += s.levels;
  }
  const double worst_first = to_first.empty() ? 0 : *std::max_element(to_first.begin(), to_first.end());
  std::printf("tour: %.1f s, %zu frames: frame time p50 %.1f ms, p95 %.1f ms, p99 %.1f ms, max %.1f ms; "
              "%zu streams, %zu showed a level: first level p50 %.3f s, max %.3f s after the request; %d levels shown\n",
              opt_.tour, tour_frame_seconds_.size(), 1e3 * quantile(tour_frame_seconds_, 0.5),
              1e3 * quantile(tour_frame_seconds_, 0.95), 1e3 * quantile(tour_frame_seconds_, 0.99),
              tour_frame_seconds_.empty() ? 0.0 : 1e3 * *std::max_element(tour_frame_seconds_.begin(), tour_frame_seconds_.end()),
              tour_streams_.size(), to_first.size(), quantile(to_first, 0.5), worst_first, levels);
  if (tour_frame_seconds_.empty()) return fail("tour: no frame was drawn");
  return 0;
}

}  // namespace chihat::viewer
