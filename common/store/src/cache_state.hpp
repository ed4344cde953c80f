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

#include "chihat/store/band_planner.hpp"
#include "chihat/store/coefficient_cache.hpp"

namespace chihat {
namespace store_detail {

// Temporaries younger than this may belong to a writer in another process sharing the directory.
inline constexpr auto kStaleTemporaryAge = std::chrono::minutes(10);
// Bookkeeping per memory entry beyond the values (list node, map node, id string).
inline constexpr std::size_t kMemoryEntryOverhead = 128;
// While band files cannot be written, how often the condition is logged again.
inline constexpr auto kFailureReportInterval = std::chrono::seconds(60);

}  // namespace store_detail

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
  std::shared_ptr<BandPlanner> planner;  // fixed after construction
  BandStoreView view;                    // store_view(), made once

  mutable std::mutex mutex;  // guards everything below
  std::list<MemoryEntry> lru;  // front: least recently used
  std::unordered_map<std::string, std::list<MemoryEntry>::iterator> memory;
  std::size_t memory_bytes = 0;
  std::unordered_map<std::string, std::shared_ptr<Flight>> flights;
  std::list<DiskEntry> disk_lru;  // front: least recently used
  std::unordered_map<std::string, std::list<DiskEntry>::iterator> disk;
  std::uint64_t disk_bytes = 0;
  std::uint64_t temp_counter = 0;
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
  // disk_load's check of decoded values against the bound of a solid (false: `reason` says why).
  bool within_bound_of_solid(const ModelKey& key, const std::string& key_text, const BandValues& values,
                             std::string& reason);
  void disk_store(const ModelKey& key, const std::string& key_text, const std::string& digest,
                  const BandValues& values);
  // The shared store's entry of (key, band), checked like a disk file; nullptr when absent,
  // unreachable or damaged (reported).
  BandPtr shared_load(const ModelKey& key, const std::string& key_text, const std::string& digest, int band);
  void shared_save(const ModelKey& key, const std::string& key_text, const std::string& digest,
                   const BandValues& values);
  // A miss in memory and on disk with a shared store: its entry, or the band computed under
  // its lease (saved there before the lease is released), or — another process holding the
  // lease — its result once it appears (`how` says which).
  Result<BandPtr> shared_get(const ModelSource& source, const ModelKey& key, const std::string& key_text,
                             const std::string& digest, int band, const PlanStep* step, BandOrigin& how);
  // A miss: the planner computes band `band` as `step` says (nullptr: a plan of it alone).
  Result<BandPtr> compute(const ModelSource& source, const ModelKey& key, int band, const PlanStep* step);
  // Memory, then disk (read back into memory); never computes. Hits counted when `count_hits`.
  // A key with a loose fill_tolerance falls back to its default_tolerance() key.
  BandPtr lookup(const ModelKey& key, int b, bool count_hits);
  // That key only; `origin` (when found) says memory or disk.
  BandPtr lookup_exactly(const ModelKey& key, int b, bool count_hits, BandOrigin* origin = nullptr);
  // Into memory and disk; `keep_written_file`: an existing band file is left as it is (a fill's
  // other bands), else rewritten (put(), whose values may come from an edit).
  void store(const ModelKey& key, const BandPtr& values, bool keep_written_file);
  // What the planner sees of this store (presence, values, and a place for a fill's other bands).
  BandStoreView store_view();
  Result<BandPtr> get(const ModelSource& source, const ModelKey& key, const std::string& key_text,
                      const std::string& digest, int band, const PlanStep* step, BandOrigin* origin);
};

}  // namespace chihat
