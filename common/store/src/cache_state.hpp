#pragma once
// Private to chihat::store: the state behind CoefficientCache (its memory tier, disk tier and
// single flight) shared by coefficient_cache.cpp (lookup, computation, fills) and
// cache_disk_tier.cpp (the band files). Every member after `mutex` is guarded by it.

#include <chrono>
#include <cstdint>
#include <filesystem>
#include <future>
#include <list>
#include <memory>
#include <mutex>
#include <optional>
#include <string>
#include <string_view>
#include <unordered_map>
#include <vector>

#include "chihat/exact/exact_frame_engine.hpp"
#include "chihat/mesh/mesh.hpp"
#include "chihat/spectrum/spectrum_engine.hpp"
#include "chihat/store/coefficient_cache.hpp"

namespace chihat {
namespace store_detail {

// Temporaries younger than this may belong to a writer in another process sharing the directory.
inline constexpr auto kStaleTemporaryAge = std::chrono::minutes(10);
// Bookkeeping per memory entry beyond the values (list node, map node, id string).
inline constexpr std::size_t kMemoryEntryOverhead = 128;
// While band files cannot be written, how often the condition is logged again.
inline constexpr auto kFailureReportInterval = std::chrono::seconds(60);

// Recently computed selections kept as bases for nearby ones (a viewer's next view): at most
// this many, and a base is used only while its changes to the new selection are at most this
// share of the new selection's triangles (below it, the two difference sets cost less than the
// selection itself).
inline constexpr std::size_t kRecentSelections = 16;
inline constexpr double kMaxDerivationShare = 0.5;
// A derived selection's values carry its base's rounding plus their own (~1e-16·V/L³ a step);
// chains longer than this start again from a direct computation.
inline constexpr int kMaxDerivationDepth = 32;

// A selection computed recently: a candidate base.
struct RecentSelection {
  ModelKey key;
  std::string key_text;
  std::shared_ptr<const std::vector<std::uint32_t>> triangles;  // sorted, unique
  int depth = 0;  // derivations between it and a direct computation
};

// The bands of a selection as a base's bands plus the fan of the added triangles minus the fan
// of the removed ones, each difference closed by cone triangles (close_selection) and run
// through the frame engine: exact to rounding, O(|added| + |removed|) per coefficient.
struct Derivation {
  RecentSelection base;
  std::string base_digest;
  TriangleMesh added, removed;
  std::optional<ExactFrameEngine> added_engine, removed_engine;
};

// The evaluator of one call, built on its first miss: the vectorised surface-form engine for a
// whole (closed) model or a selection closed by cones — measured 10–180x faster than the fan on
// 1k–86k triangles (bench/exact_bench) — or, for a selection near a recent one, a Derivation.
struct TransformSlot {
  int max_band = 0;  // the highest band of the call, sizes the frame engine's phase tables
  bool single = false;  // band(): bands other than the one asked for are stored as a prefetch
  bool walk = false;    // band(b) right after band(b − 1) of the same model: a client walking up
  bool validated = false;  // the source's triangle and vertex indices were checked
  // A selection closed by cone triangles (close_selection), what its frame engine is built on.
  std::optional<TriangleMesh> selection_surface;
  std::optional<ExactFrameEngine> frame_engine;
  bool derivation_decided = false;  // plan_derivation ran for this call
  std::optional<Derivation> derivation;
  bool spectrum_decided = false;  // the cost model ran for this call
  std::optional<CoefficientGrid> grid;  // a full-spectrum fill, bands <= grid->K come from it
};

// K of a full-spectrum fill started by band(b) alone: the next of a few fixed sizes, so that a
// client walking up the bands one request at a time (the server) pays ~1.5x one final fill
// instead of one fill per band.
inline int lookahead_band(int b) {
  for (int k : {16, 32, 64, 96, 128}) {
    if (b <= k) return k;
  }
  return b;
}

}  // namespace store_detail

using store_detail::TransformSlot;

struct CoefficientCache::State {
  explicit State(CacheOptions o) : options(std::move(o)) {}

  struct MemoryEntry {
    std::string id;
    BandPtr values;
    std::size_t bytes = 0;
  };
  struct DiskEntry {
    std::string name;
    std::uint64_t bytes = 0;
  };
  struct Flight {
    std::promise<Result<BandPtr>> promise;
    std::shared_future<Result<BandPtr>> future;
  };

  const CacheOptions options;
  bool disk_enabled = false;  // fixed after construction
  std::filesystem::path directory;
  std::string nonce;

  mutable std::mutex mutex;  // guards everything below
  std::list<MemoryEntry> lru;  // front: least recently used
  std::unordered_map<std::string, std::list<MemoryEntry>::iterator> memory;
  std::size_t memory_bytes = 0;
  std::unordered_map<std::string, std::shared_ptr<Flight>> flights;
  std::list<DiskEntry> disk_lru;  // front: least recently used
  std::unordered_map<std::string, std::list<DiskEntry>::iterator> disk;
  std::uint64_t disk_bytes = 0;
  std::uint64_t temp_counter = 0;
  // Last band asked for through band() per model key text: a client streaming bands one request
  // at a time (the server) shows up as b − 1, b, b + 1, ..., which the cost model weighs as a range.
  std::unordered_map<std::string, int> last_single;
  std::list<store_detail::RecentSelection> recent_selections;  // back: most recent; at most kRecentSelections
  CacheStats stats;
  // Reporting of failed writes (disk_store): when the last line was logged, the failure count
  // then, and whether a logged failure still awaits its "written again" line.
  bool failure_reported = false;
  bool failure_unresolved = false;
  std::chrono::steady_clock::time_point last_failure_report{};
  std::uint64_t failures_at_last_report = 0;

  void report(std::string_view line) const {
    if (options.diagnostics) options.diagnostics(line);
  }

  void open_directory();
  BandPtr memory_get_locked(const std::string& id);
  void memory_put_locked(const std::string& id, BandPtr values);
  void disk_touch_locked(const std::string& name, std::uint64_t bytes);
  void disk_forget_locked(const std::string& name);
  std::vector<std::string> disk_evict_locked();
  BandPtr disk_load(const ModelKey& key, const std::string& key_text, const std::string& digest, int band);
  void disk_store(const ModelKey& key, const std::string& key_text, const std::string& digest,
                  const BandValues& values);
  Result<BandPtr> compute(const ModelSource& source, const ModelKey& key, int band, TransformSlot& slot);
  void consider_spectrum(const ModelSource& source, const ModelKey& key, int band, TransformSlot& slot);
  // cache_derivation.cpp: registers the selection as a future base and picks its own base, if a
  // recent selection of the same model is near enough; then per band, the derived values, or
  // null when the base's band is in neither tier (the caller computes directly).
  void plan_derivation(const ModelSource& source, const ModelKey& key, const std::string& key_text,
                       TransformSlot& slot);
  BandPtr derive(const ModelSource& source, int band, TransformSlot& slot);
  void prefetch(const ModelKey& key, int asked, const CoefficientGrid& grid);
  const SpectrumEngine& spectrum_engine();

  std::once_flag spectrum_once;
  std::optional<SpectrumEngine> spectrum;
  Result<BandPtr> get(const ModelSource& source, const ModelKey& key, const std::string& key_text,
                      const std::string& digest, int band, TransformSlot& slot, BandOrigin* origin);
};

}  // namespace chihat
