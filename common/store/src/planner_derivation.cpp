// Incremental views (band_planner.hpp): a selection near one planned recently — a viewer's next
// frustum, a box moved a little — gets its bands as the recent selection's stored bands plus the
// fan of the triangles it adds minus the fan of those it drops. The fan is linear in the
// triangles, so this is exact to rounding; each difference set is closed by cone triangles from
// the frame centre and goes through the frame engine, like any selection.
#include <algorithm>
#include <iterator>

#include "chihat/bands/bands.hpp"
#include "chihat/mesh/selection.hpp"
#include "planner_state.hpp"

namespace chihat {

namespace {

using namespace planner_detail;

bool same_model(const ModelKey& a, const ModelKey& b) {
  return a.content_hash == b.content_hash && a.centre == b.centre && a.period == b.period &&
         a.format_version == b.format_version;
}

// |a Δ b| of two sorted, unique index lists.
std::size_t symmetric_difference_size(const std::vector<std::uint32_t>& a, const std::vector<std::uint32_t>& b) {
  std::size_t common = 0;
  for (auto i = a.begin(), j = b.begin(); i != a.end() && j != b.end();) {
    if (*i < *j) {
      ++i;
    } else if (*j < *i) {
      ++j;
    } else {
      ++common, ++i, ++j;
    }
  }
  return a.size() + b.size() - 2 * common;
}

// The frame engine of `triangles` of `mesh` closed by cones from the frame centre; none if empty.
std::optional<ExactFrameEngine> difference_engine(const TriangleMesh& mesh, const std::vector<std::uint32_t>& triangles,
                                                  const ModelFrame& frame, std::size_t& count) {
  if (triangles.empty()) return std::nullopt;
  const TriangleMesh closed = close_selection(mesh, triangles, frame.centre());
  count += closed.triangles.size();
  return ExactFrameEngine(closed, frame, kMaxSupportedBand);
}

}  // namespace

void BandPlanner::State::plan_derivation(Prepared& p, const ModelSource& source, const ModelKey& key) {
  p.derivation_decided = true;
  const std::vector<std::uint32_t>& mine = *source.triangles;
  // Candidates: the recent selections of this model. (Not the whole model: its bands may come
  // from a full-spectrum fill, within spectrum_tolerance rather than at rounding level.)
  std::vector<RecentSelection> candidates;
  {
    std::lock_guard lock(mutex);
    for (const RecentSelection& r : recent_selections) {
      if (same_model(r.key, key) && r.key_text != p.key_text && r.depth < kMaxDerivationDepth) candidates.push_back(r);
    }
  }
  // The nearest, if near enough; computed outside the lock (O(|S|) per candidate).
  const RecentSelection* best = nullptr;
  auto limit = static_cast<std::size_t>(kMaxDerivationShare * static_cast<double>(mine.size()));
  for (const RecentSelection& c : candidates) {
    const std::size_t delta = symmetric_difference_size(*c.triangles, mine);
    if (delta <= limit) best = &c, limit = delta;
  }
  int depth = 0;
  if (best) {
    Derivation d{*best, {}, {}, 0};
    const std::vector<std::uint32_t>& base = *best->triangles;
    std::vector<std::uint32_t> added, removed;
    std::set_difference(mine.begin(), mine.end(), base.begin(), base.end(), std::back_inserter(added));
    std::set_difference(base.begin(), base.end(), mine.begin(), mine.end(), std::back_inserter(removed));
    d.added = difference_engine(*source.mesh, added, source.frame, d.triangles);
    d.removed = difference_engine(*source.mesh, removed, source.frame, d.triangles);
    depth = best->depth + 1;
    p.derivation.emplace(std::move(d));
  }
  // This selection becomes a candidate for the next ones (its bands are checked for when used).
  std::lock_guard lock(mutex);
  recent_selections.remove_if([&](const RecentSelection& r) { return r.key_text == p.key_text; });
  recent_selections.push_back({key, p.key_text, source.triangles, depth});
  if (recent_selections.size() > kRecentSelections) recent_selections.pop_front();
}

BandPtr BandPlanner::State::derive(Prepared& p, int band, const BandStoreView& store) {
  if (!p.derivation) return nullptr;
  const Derivation& d = *p.derivation;  // immutable once the prepared model is validated
  BandPtr base = store.find(d.base.key, band);
  if (!base) return nullptr;
  const std::vector<Wavenumber> ks = band_wavenumbers(band);
  auto values = std::make_shared<BandValues>(BandValues{band, base->values});
  auto add = [&](const std::optional<ExactFrameEngine>& engine, double sign) {
    if (!engine) return;
    const auto c = engine->coefficients(ks, options.eval);
    for (std::size_t i = 0; i < values->values.size(); ++i) values->values[i] += sign * c[i];
  };
  add(d.added, 1.0);
  add(d.removed, -1.0);
  std::lock_guard lock(mutex);
  ++stats.derived_bands;
  return values;
}

}  // namespace chihat
