#pragma once
// Private to chihat::store: the state behind BandPlanner (band_planner.cpp: plans, engines,
// fills; planner_derivation.cpp: incremental views). Members after `mutex` are guarded by it;
// a Prepared model's members by its own mutex once it is shared.

#include <cstdint>
#include <list>
#include <map>
#include <memory>
#include <mutex>
#include <optional>
#include <string>
#include <unordered_map>
#include <utility>
#include <vector>

#include "chihat/exact/exact_frame_engine.hpp"
#include "chihat/mesh/mesh.hpp"
#include "chihat/spectrum/spectrum_engine.hpp"
#include "chihat/store/band_planner.hpp"
#include "chihat/store/coefficient_cache.hpp"

namespace chihat {
namespace planner_detail {

// Recently planned selections kept as bases for nearby ones (a viewer's next view): at most this
// many, and a base is used only while its changes to the new selection are at most this share of
// the new selection's triangles (below it, the two difference sets cost less than the selection).
inline constexpr std::size_t kRecentSelections = 16;
inline constexpr double kMaxDerivationShare = 0.5;
// A derived selection's values carry its base's rounding plus their own (~1e-16·V/L³ a step);
// chains longer than this start again from a direct computation.
inline constexpr int kMaxDerivationDepth = 32;
// Bytes a prepared model is charged per triangle of its surface: for its exact engine (the
// engine's ~110 and its fan's copy, ~24 per vertex and 20 per triangle), and for a surface of its
// own (a closed selection: ~12 bytes of indices and ~24 of vertices per triangle, with slack).
inline constexpr std::size_t kPreparedBytesPerTriangle = 160;
inline constexpr std::size_t kSurfaceBytesPerTriangle = 48;

struct RecentSelection {
  ModelKey key;
  std::string key_text;
  std::shared_ptr<const std::vector<std::uint32_t>> triangles;  // sorted, unique
  int depth = 0;  // derivations between it and a direct computation
};

// A selection's bands as a base's bands plus the fan of the added triangles minus the fan of the
// removed ones, each difference closed by cone triangles and run through the frame engine.
struct Derivation {
  RecentSelection base;
  std::optional<ExactFrameEngine> added, removed;  // absent: that difference is empty
  std::size_t triangles = 0;                       // of both closed differences
};

// What one source keeps between bands: its closed surface, its exact engine, the spectrum
// estimates per K, its derivation. Built under `mutex`, then read concurrently.
struct Prepared {
  std::string key_text;
  std::string content_hash;  // of the mesh (ModelKey::content_hash): what forget() matches
  std::mutex mutex;       // building the surface, the engine and the derivation; the estimates
  std::mutex fill_mutex;  // one full-spectrum fill at a time
  bool validated = false;
  std::shared_ptr<const TriangleMesh> surface;  // closed: the mesh itself or the closed selection
  std::optional<ExactFrameEngine> engine;
  std::map<std::pair<double, int>, double> spectrum_estimates;  // (tolerance, K) -> estimated_seconds (unscaled)
  bool derivation_decided = false;
  std::optional<Derivation> derivation;
  std::size_t bytes = 0;
};

}  // namespace planner_detail

struct BandPlanner::State {
  explicit State(PlannerOptions o) : options(std::move(o)) {}

  const PlannerOptions options;
  std::mutex spectrum_mutex;  // guards `spectrum`; the engines themselves are immutable
  std::map<double, std::unique_ptr<const SpectrumEngine>> spectrum;  // by tolerance

  mutable std::mutex mutex;  // guards everything below
  CostModel cost;
  std::list<std::shared_ptr<planner_detail::Prepared>> lru;  // back: most recently used
  std::unordered_map<std::string, std::list<std::shared_ptr<planner_detail::Prepared>>::iterator> prepared;
  std::size_t prepared_bytes = 0;
  std::list<planner_detail::RecentSelection> recent_selections;  // back: most recent
  PlannerStats stats;

  // The fill engine of one tolerance (made on first use, kept: ~10 ms and a few KB each).
  const SpectrumEngine& spectrum_engine(double tolerance);
  // The tolerance of a key's fills: the options' spectrum_tolerance, or the key's looser one.
  double fill_tolerance(const ModelKey& key) const;
  int threads() const;
  void observe(PlanEngine engine, double estimated, double measured);  // cost.observe under the lock
  std::shared_ptr<planner_detail::Prepared> prepare(const ModelSource& source, const ModelKey& key,
                                                    const std::string& key_text, Result<bool>& valid);
  void charge(planner_detail::Prepared& p, std::size_t bytes);
  double spectrum_seconds(planner_detail::Prepared& p, const ModelSource& source, int K, double tolerance);
  // planner_derivation.cpp: picks a base among the recent selections (once per prepared
  // selection, under p.mutex) and registers the selection as a future base.
  void plan_derivation(planner_detail::Prepared& p, const ModelSource& source, const ModelKey& key);
  // The derived band, or null when the base's band is not stored (the caller computes directly).
  BandPtr derive(planner_detail::Prepared& p, int band, const BandStoreView& store);
};

}  // namespace chihat
