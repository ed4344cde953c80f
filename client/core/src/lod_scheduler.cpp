// The level-of-detail schedule (stream_client.hpp, docs/client.md).

#include <algorithm>
#include <cmath>
#include <string>

#include "chihat/client/stream_client.hpp"
#include "chihat/bands/bands.hpp"

namespace chihat::client {

Result<LodScheduler> LodScheduler::create(int first_band, int last_band, const LodScheduleOptions& options) {
  if (first_band < 0 || last_band < first_band || last_band > kMaxSupportedBand) {
    return make_error(ErrorCode::kInvalidArgument, "LOD schedule: band range " + std::to_string(first_band) + ".." +
                                                       std::to_string(last_band) + " is not within 0.." +
                                                       std::to_string(kMaxSupportedBand));
  }
  LodScheduler s;
  if (!options.levels.empty()) {
    s.explicit_levels_ = true;
    for (int level : options.levels) {
      if (level < 0 || level > kMaxSupportedBand) {
        return make_error(ErrorCode::kInvalidArgument,
                          "LOD schedule: level " + std::to_string(level) + " outside 0.." + std::to_string(kMaxSupportedBand));
      }
      // Levels outside the streamed range can never be built from it: clamp them onto it.
      s.planned_.push_back(std::clamp(level, first_band, last_band));
    }
  } else {
    if (!(options.growth >= 1.1) || !std::isfinite(options.growth)) {
      return make_error(ErrorCode::kInvalidArgument, "LOD schedule: growth must be a finite number >= 1.1");
    }
    if (options.first_level < 0) {
      return make_error(ErrorCode::kInvalidArgument, "LOD schedule: first level must be >= 0");
    }
    double level = std::max(options.first_level, first_band);
    while (level < last_band) {
      const int b = static_cast<int>(std::lround(level));
      if (s.planned_.empty() || b > s.planned_.back()) s.planned_.push_back(b);
      level = std::max(level * options.growth, level + 1);
    }
  }
  s.planned_.push_back(last_band);
  std::sort(s.planned_.begin(), s.planned_.end());
  s.planned_.erase(std::unique(s.planned_.begin(), s.planned_.end()), s.planned_.end());
  if (options.levels.empty() == false) {
    // Explicit levels: the final one is the largest asked for, not necessarily last_band.
    const int top = *std::max_element(options.levels.begin(), options.levels.end());
    const int final_level = std::clamp(top, first_band, last_band);
    s.planned_.erase(std::remove_if(s.planned_.begin(), s.planned_.end(), [&](int b) { return b > final_level; }),
                     s.planned_.end());
  }
  return s;
}

std::optional<int> LodScheduler::next(int complete_band, bool stream_finished) const {
  if (finished() || complete_band <= last_done_) return std::nullopt;
  // The newest planned level that is held: older ones are overtaken and skipped (explicit
  // levels: the oldest not yet built).
  std::optional<int> pick;
  for (int level : planned_) {
    if (level > last_done_ && level <= complete_band) {
      pick = level;
      if (explicit_levels_) break;
    }
  }
  if (stream_finished && !pick && complete_band >= planned_.front()) {
    // The stream ended below the next planned level (cancelled, or ended early): the best held
    // band is the final level.
    pick = std::min(complete_band, planned_.back());
  }
  return pick;
}

void LodScheduler::mark_done(int band) { last_done_ = std::max(last_done_, band); }

bool LodScheduler::finished() const { return last_done_ >= planned_.back(); }

}  // namespace chihat::client
