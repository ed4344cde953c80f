// Incremental view updates (coefficient_cache.hpp): a selection near one computed recently — a
// viewer's next frustum, a box moved a little — gets its bands as the recent selection's bands
// plus the fan of the triangles it adds minus the fan of those it drops. The fan is linear in
// the triangles, so this is exact to rounding; each difference set is closed by cone triangles
// from the frame centre and goes through the frame engine, like any selection.
#include <algorithm>
#include <iterator>

#include "cache_state.hpp"
#include "chihat/bands/bands.hpp"
#include "chihat/base/sha1.hpp"
#include "chihat/mesh/selection.hpp"

namespace chihat {

namespace {

using namespace store_detail;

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

// The coefficients of `part` (closed by cones) for ks, engine built on first use for max_band.
void add_part(const TriangleMesh& part, std::optional<ExactFrameEngine>& engine, const ModelFrame& frame,
              int max_band, std::span<const Wavenumber> ks, const EvalOptions& eval, double sign,
              std::vector<std::complex<double>>& values) {
  if (part.triangles.empty()) return;
  if (!engine || engine->max_band() < max_band) engine.emplace(part, frame, max_band);
  const auto c = engine->coefficients(ks, eval);
  for (std::size_t i = 0; i < values.size(); ++i) values[i] += sign * c[i];
}

}  // namespace

void CoefficientCache::State::plan_derivation(const ModelSource& source, const ModelKey& key,
                                              const std::string& key_text, TransformSlot& slot) {
  slot.derivation_decided = true;
  const std::vector<std::uint32_t>& mine = *source.triangles;
  // Candidates: the recent selections of this model. (Not the whole model: its bands may come
  // from a full-spectrum fill, within spectrum_tolerance rather than at rounding level.)
  std::vector<RecentSelection> candidates;
  {
    std::lock_guard lock(mutex);
    for (const RecentSelection& r : recent_selections) {
      if (same_model(r.key, key) && r.key_text != key_text && r.depth < kMaxDerivationDepth) candidates.push_back(r);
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
    Derivation d{*best, sha1_hex(best->key_text), {}, {}, {}, {}};
    const std::vector<std::uint32_t>& base = *best->triangles;
    std::vector<std::uint32_t> added, removed;
    std::set_difference(mine.begin(), mine.end(), base.begin(), base.end(), std::back_inserter(added));
    std::set_difference(base.begin(), base.end(), mine.begin(), mine.end(), std::back_inserter(removed));
    const Vec3 apex = source.frame.centre();
    d.added = close_selection(*source.mesh, added, apex);
    d.removed = close_selection(*source.mesh, removed, apex);
    depth = best->depth + 1;
    slot.derivation.emplace(std::move(d));
  }
  // This selection becomes a candidate for the next ones (its bands are checked for when used).
  std::lock_guard lock(mutex);
  recent_selections.remove_if([&](const RecentSelection& r) { return r.key_text == key_text; });
  recent_selections.push_back({key, key_text, source.triangles, depth});
  if (recent_selections.size() > kRecentSelections) recent_selections.pop_front();
}

BandPtr CoefficientCache::State::derive(const ModelSource& source, int band, TransformSlot& slot) {
  Derivation& d = *slot.derivation;
  const std::string id = d.base.key_text + '#' + std::to_string(band);
  BandPtr base;
  {
    std::lock_guard lock(mutex);
    base = memory_get_locked(id);
  }
  if (!base && disk_enabled) base = disk_load(d.base.key, d.base.key_text, d.base_digest, band);
  if (!base) return nullptr;
  const std::vector<Wavenumber> ks = band_wavenumbers(band);
  auto values = std::make_shared<BandValues>(BandValues{band, base->values});
  const int max_band = std::max(slot.max_band, band);
  add_part(d.added, d.added_engine, source.frame, max_band, ks, options.eval, 1.0, values->values);
  add_part(d.removed, d.removed_engine, source.frame, max_band, ks, options.eval, -1.0, values->values);
  std::lock_guard lock(mutex);
  ++stats.derived_bands;
  ++stats.computed_bands;
  stats.computed_coefficients += ks.size();
  return values;
}

}  // namespace chihat
