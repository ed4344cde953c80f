#include "chihat/store/coefficient_cache.hpp"

#include <algorithm>
#include <cstdio>
#include <chrono>
#include <span>
#include <thread>
#include <utility>

#include "cache_entry_file.hpp"
#include "cache_state.hpp"
#include "chihat/bands/bands.hpp"
#include "chihat/base/sha1.hpp"
#include "chihat/mesh/content_hash.hpp"

namespace chihat {

namespace {

using namespace store_detail;

void append_number(std::string& s, double v) {
  char buffer[40];
  std::snprintf(buffer, sizeof buffer, "%.17g", v + 0.0);  // + 0.0 turns -0 into +0
  s += buffer;
}

}  // namespace

std::string ModelKey::text() const {
  std::string s = "chihat-bands v" + std::to_string(format_version) + " mesh=" + content_hash + " centre=";
  append_number(s, centre.x);
  s += ',';
  append_number(s, centre.y);
  s += ',';
  append_number(s, centre.z);
  s += " period=";
  append_number(s, period);
  s += " selection=" + selection_hash;
  if (fill_tolerance > 0) {
    s += " fill-tolerance=";
    append_number(s, fill_tolerance);
  }
  return s;
}

ModelKey ModelKey::default_tolerance() const {
  ModelKey k = *this;
  k.fill_tolerance = 0;
  return k;
}

std::string ModelKey::digest() const { return sha1_hex(text()); }

ModelKey model_key(const ModelSource& source) {
  return ModelKey{source.content_hash, source.frame.centre(), source.frame.period(), source.selection_hash,
                  kCoefficientCacheFormatVersion, source.fill_tolerance > 0 ? source.fill_tolerance : 0.0};
}

Result<ModelSource> make_model_source(std::shared_ptr<const TriangleMesh> mesh, const ModelFrame& frame,
                                      const Selection& selection, const SelectionOptions& options) {
  if (!mesh) return make_error(ErrorCode::kInvalidArgument, "model source: no mesh");
  std::shared_ptr<const std::vector<std::uint32_t>> triangles;
  std::string selection_key = "all";
  if (!selection.is_all()) {
    auto picked = select_triangles(*mesh, selection, options);
    if (!picked) return picked.error();
    // Sorted and unique, so as many as the mesh has means all of them.
    if (picked->size() != mesh->triangles.size()) {
      selection_key = selection_hash(selection);
      triangles = std::make_shared<const std::vector<std::uint32_t>>(std::move(*picked));
    }
  }
  std::string hash = content_hash(*mesh);
  return ModelSource{std::move(mesh), std::move(hash), frame, std::move(triangles), std::move(selection_key)};
}

BandPtr CoefficientCache::State::memory_get_locked(const std::string& id) {
  auto it = memory.find(id);
  if (it == memory.end()) return nullptr;
  lru.splice(lru.end(), lru, it->second);
  return it->second->values;
}

void CoefficientCache::State::memory_put_locked(const std::string& id, BandPtr values) {
  if (auto it = memory.find(id); it != memory.end()) {
    memory_bytes -= it->second->bytes;
    lru.erase(it->second);
    memory.erase(it);
  }
  const std::size_t bytes = values->bytes() + id.size() + kMemoryEntryOverhead;
  // An entry larger than the whole budget is not kept: admitting it would flush everything else.
  if (bytes > options.memory_budget_bytes) return;
  lru.push_back({id, std::move(values), bytes});
  memory.emplace(id, std::prev(lru.end()));
  memory_bytes += bytes;
  while (memory_bytes > options.memory_budget_bytes) {
    memory_bytes -= lru.front().bytes;
    memory.erase(lru.front().id);
    lru.pop_front();
    ++stats.memory_evictions;
  }
}

BandStoreView CoefficientCache::State::store_view() {
  BandStoreView made;
  made.contains = [this](const ModelKey& key, int b) {
    auto stored = [&](const std::string& text) {
      std::lock_guard lock(mutex);
      return memory.count(text + '#' + std::to_string(b)) != 0 ||
             (disk_enabled && disk.count(file_name(sha1_hex(text), b)) != 0);
    };
    return stored(key.text()) || (key.fill_tolerance > 0 && stored(key.default_tolerance().text()));
  };
  // No hit counts: the planner's look-ups (a derivation's base, a fill's race) are not requests.
  made.find = [this](const ModelKey& key, int b) { return lookup(key, b, false); };
  made.put = [this](const ModelKey& key, BandPtr values) { store(key, values, true); };
  return made;
}

Result<BandPtr> CoefficientCache::State::compute(const ModelSource& source, const ModelKey& key, int band,
                                                 const PlanStep* step) {
  if (options.on_compute) options.on_compute(key, band);
  auto values = planner->compute(source, key, band, step, view);
  if (values) {
    std::lock_guard lock(mutex);
    ++stats.computed_bands;
    stats.computed_coefficients += (*values)->values.size();
  }
  return values;
}

Result<BandPtr> CoefficientCache::State::get(const ModelSource& source, const ModelKey& key,
                                             const std::string& key_text, const std::string& digest, int band,
                                             const PlanStep* step, BandOrigin* origin) {
  const std::string id = key_text + '#' + std::to_string(band);
  // A loose fill tolerance is served by the default key's band when that one is stored.
  if (key.fill_tolerance > 0) {
    if (BandPtr tight = lookup_exactly(key.default_tolerance(), band, true, origin)) return tight;
  }
  std::shared_ptr<Flight> flight;
  bool leader = false;
  {
    std::lock_guard lock(mutex);
    if (BandPtr hit = memory_get_locked(id)) {
      ++stats.memory_hits;
      if (origin) *origin = BandOrigin::kMemory;
      return hit;
    }
    auto [it, inserted] = flights.try_emplace(id);
    if (inserted) {
      it->second = std::make_shared<Flight>();
      it->second->future = it->second->promise.get_future().share();
      leader = true;
    } else {
      ++stats.shared_waits;
    }
    flight = it->second;
  }
  if (!leader) {
    if (origin) *origin = BandOrigin::kShared;
    return flight->future.get();
  }
  BandOrigin how = BandOrigin::kComputed;
  std::optional<Result<BandPtr>> result;
  try {
    if (BandPtr loaded = disk_enabled ? disk_load(key, key_text, digest, band) : nullptr) {
      how = BandOrigin::kDisk;
      result.emplace(std::move(loaded));
    } else if (options.shared_store) {
      result.emplace(shared_get(source, key, key_text, digest, band, step, how));
    } else {
      result.emplace(compute(source, key, band, step));
    }
  } catch (...) {
    // Waiters must not hang on a leader that failed by exception (out of memory).
    {
      std::lock_guard lock(mutex);
      flights.erase(id);
    }
    flight->promise.set_exception(std::current_exception());
    throw;
  }
  {
    std::lock_guard lock(mutex);
    if (result->ok()) {
      memory_put_locked(id, result->value());
      if (how == BandOrigin::kDisk) ++stats.disk_hits;
      if (how == BandOrigin::kSharedStore) ++stats.shared_hits;
    }
  }
  flight->promise.set_value(*result);
  // Waiters are released before the file is written (they need not wait for the fsyncs), but
  // the flight stays registered until it is: a request arriving after a memory eviction and
  // before the rename gets the finished value instead of computing it again.
  struct Unregister {
    State& state;
    const std::string& id;
    ~Unregister() {
      std::lock_guard lock(state.mutex);
      state.flights.erase(id);
    }
  } unregister{*this, id};
  if ((how == BandOrigin::kComputed || how == BandOrigin::kSharedStore) && result->ok() && disk_enabled) {
    disk_store(key, key_text, digest, *result->value());
  }
  if (origin) *origin = how;
  return std::move(*result);
}

BandPtr CoefficientCache::State::shared_load(const ModelKey& key, const std::string& key_text,
                                             const std::string& digest, int band) {
  const std::string name = file_name(digest, band);
  const std::optional<std::string> bytes = options.shared_store->load(name);
  if (!bytes) return nullptr;
  EntryProblem problem = EntryProblem::kDamaged;
  std::string reason;
  std::optional<BandValues> decoded = decode(*bytes, key, key_text, band, options.band_key.get(), problem, reason);
  if (!decoded) {
    {
      std::lock_guard lock(mutex);
      ++stats.shared_damaged;
    }
    report("coefficient cache: shared store entry " + name + " refused (" + reason + "); computing it again");
    return nullptr;
  }
  return std::make_shared<const BandValues>(std::move(*decoded));
}

void CoefficientCache::State::shared_save(const ModelKey& key, const std::string& key_text, const std::string& digest,
                                          const BandValues& values) {
  const Result<std::string> encoded = encode(key, key_text, values, options.band_key.get());
  if (!encoded) return;  // the disk tier reports values a band file refuses
  options.shared_store->save(file_name(digest, values.band), *encoded);
  std::lock_guard lock(mutex);
  ++stats.shared_writes;
}

Result<BandPtr> CoefficientCache::State::shared_get(const ModelSource& source, const ModelKey& key,
                                                    const std::string& key_text, const std::string& digest, int band,
                                                    const PlanStep* step, BandOrigin& how) {
  SharedBandStore& shared = *options.shared_store;
  const std::string name = file_name(digest, band);
  // A holder computing past its lease (leases are not renewed) is not waited for any longer:
  // the band is then computed here too, which costs work, never correctness.
  const auto give_up = std::chrono::steady_clock::now() + shared.lease_duration() + std::chrono::seconds(1);
  auto pause = std::chrono::milliseconds(5);
  bool waited = false;
  for (;;) {
    if (BandPtr hit = shared_load(key, key_text, digest, band)) {
      how = BandOrigin::kSharedStore;
      return hit;
    }
    const SharedBandStore::Lease lease = std::chrono::steady_clock::now() < give_up
                                             ? shared.try_lease(name)
                                             : SharedBandStore::Lease::kUnavailable;
    if (lease != SharedBandStore::Lease::kHeldElsewhere) {
      // Saved by a holder that released between the load above and this lease.
      if (lease == SharedBandStore::Lease::kTaken) {
        if (BandPtr hit = shared_load(key, key_text, digest, band)) {
          shared.release(name);
          how = BandOrigin::kSharedStore;
          return hit;
        }
      }
      struct Release {
        SharedBandStore* store;
        const std::string& name;
        ~Release() {
          if (store) store->release(name);
        }
      } release{lease == SharedBandStore::Lease::kTaken ? &shared : nullptr, name};
      how = BandOrigin::kComputed;
      Result<BandPtr> values = compute(source, key, band, step);
      if (values) shared_save(key, key_text, digest, *values.value());
      return values;
    }
    if (!waited) {
      waited = true;
      std::lock_guard lock(mutex);
      ++stats.shared_lease_waits;
    }
    std::this_thread::sleep_for(pause);
    pause = std::min(pause * 2, std::chrono::milliseconds(100));
  }
}

namespace {

PlannerOptions planner_options(const CacheOptions& options) {
  PlannerOptions o = options.planner;
  if (!o.diagnostics) o.diagnostics = options.diagnostics;
  // Planning a K = 64 grid with FFTW_MEASURE takes seconds; wisdom next to the bands makes that a
  // one-time cost per machine rather than per process.
  if (o.spectrum_measure_fft && o.fftw_wisdom_file.empty() && !options.disk_directory.empty()) {
    o.fftw_wisdom_file = (options.disk_directory / ".fftw-wisdom").string();
  }
  return o;
}

}  // namespace

CoefficientCache::CoefficientCache(CacheOptions options, std::shared_ptr<BandPlanner> planner)
    : state_(std::make_unique<State>(std::move(options))) {
  state_->planner = planner ? std::move(planner) : std::make_shared<BandPlanner>(planner_options(state_->options));
  state_->view = state_->store_view();
  state_->open_directory();
}

CoefficientCache::~CoefficientCache() = default;

BandPlanner& CoefficientCache::planner() { return *state_->planner; }

Result<BandPlan> CoefficientCache::plan(const ModelSource& source, int from, int to) {
  return state_->planner->plan(source, model_key(source), from, to, state_->view);
}

Result<BandPtr> CoefficientCache::band(const ModelSource& source, int b, BandOrigin* origin, const PlanStep* step) {
  if (b < 0 || b > kMaxSupportedBand) {
    return make_error(ErrorCode::kInvalidArgument, "coefficient cache: band " + std::to_string(b) +
                                                       " outside 0.." + std::to_string(kMaxSupportedBand));
  }
  const ModelKey key = model_key(source);
  const std::string text = key.text();
  return state_->get(source, key, text, sha1_hex(text), b, step, origin);
}

Result<std::vector<BandPtr>> CoefficientCache::bands(const ModelSource& source, int from, int to,
                                                     const CacheProgress& progress) {
  if (from < 0 || to > kMaxSupportedBand || from > to) {
    return make_error(ErrorCode::kInvalidArgument, "coefficient cache: band range " + std::to_string(from) + ".." +
                                                       std::to_string(to) + " invalid (0 <= from <= to <= " +
                                                       std::to_string(kMaxSupportedBand) + ")");
  }
  const ModelKey key = model_key(source);
  const std::string text = key.text();
  const std::string digest = sha1_hex(text);
  // Planned once for the range (fills where they pay), then each band as its step says.
  auto plan = state_->planner->plan(source, key, from, to, state_->view);
  if (!plan) return plan.error();
  std::vector<BandPtr> out;
  out.reserve(static_cast<std::size_t>(to - from + 1));
  for (int b = from; b <= to; ++b) {
    BandOrigin origin = BandOrigin::kComputed;
    auto r = state_->get(source, key, text, digest, b, plan->step_for(b), &origin);
    if (!r) return r.error();
    out.push_back(std::move(r.value()));
    if (progress) progress(b, origin);
  }
  return out;
}

BandPtr CoefficientCache::State::lookup(const ModelKey& key, int b, bool count_hits) {
  // A loose tolerance's request is served by the default key's (tighter) band too.
  if (BandPtr own = lookup_exactly(key, b, count_hits)) return own;
  return key.fill_tolerance > 0 ? lookup_exactly(key.default_tolerance(), b, count_hits) : nullptr;
}

BandPtr CoefficientCache::State::lookup_exactly(const ModelKey& key, int b, bool count_hits, BandOrigin* origin) {
  const std::string text = key.text();
  const std::string id = text + '#' + std::to_string(b);
  {
    std::lock_guard lock(mutex);
    if (BandPtr hit = memory_get_locked(id)) {
      if (count_hits) ++stats.memory_hits;
      if (origin) *origin = BandOrigin::kMemory;
      return hit;
    }
  }
  const std::string digest = sha1_hex(text);
  BandPtr loaded = disk_enabled ? disk_load(key, text, digest, b) : nullptr;
  if (loaded) {
    std::lock_guard lock(mutex);
    if (count_hits) ++stats.disk_hits;
    memory_put_locked(id, loaded);
    if (origin) *origin = BandOrigin::kDisk;
    return loaded;
  }
  if (!options.shared_store) return nullptr;
  loaded = shared_load(key, text, digest, b);
  if (!loaded) return nullptr;
  {
    std::lock_guard lock(mutex);
    if (count_hits) ++stats.shared_hits;
    memory_put_locked(id, loaded);
  }
  if (origin) *origin = BandOrigin::kSharedStore;
  if (disk_enabled) disk_store(key, text, digest, *loaded);
  return loaded;
}

void CoefficientCache::State::store(const ModelKey& key, const BandPtr& values, bool keep_written_file) {
  const std::string text = key.text();
  const std::string digest = sha1_hex(text);
  bool on_disk = false;
  {
    std::lock_guard lock(mutex);
    memory_put_locked(text + '#' + std::to_string(values->band), values);
    on_disk = keep_written_file && disk.count(file_name(digest, values->band)) != 0;
  }
  if (disk_enabled && !on_disk) disk_store(key, text, digest, *values);
  if (options.shared_store && !on_disk) shared_save(key, text, digest, *values);
}

Result<bool> CoefficientCache::put(const ModelKey& key, BandPtr values) {
  if (!values || values->band < 0 || values->band > kMaxSupportedBand ||
      values->values.size() != band_size(values->band)) {
    return make_error(ErrorCode::kInvalidArgument, "coefficient cache: put of a malformed band");
  }
  state_->store(key, values, false);
  return true;
}

BandPtr CoefficientCache::find(const ModelKey& key, int b) {
  if (b < 0 || b > kMaxSupportedBand) return nullptr;
  return state_->lookup(key, b, true);
}

void CoefficientCache::clear_memory() {
  std::lock_guard lock(state_->mutex);
  state_->lru.clear();
  state_->memory.clear();
  state_->memory_bytes = 0;
}

CacheStats CoefficientCache::stats() const {
  const PlannerStats planned = state_->planner->stats();
  std::lock_guard lock(state_->mutex);
  CacheStats s = state_->stats;
  s.memory_entries = state_->memory.size();
  s.memory_bytes = state_->memory_bytes;
  s.disk_files = state_->disk.size();
  s.disk_bytes = state_->disk_bytes;
  s.disk_enabled = state_->disk_enabled;
  s.spectrum_fills = planned.spectrum_fills;
  s.prefetched_bands = planned.prefetched_bands;
  s.derived_bands = planned.derived_bands;
  return s;
}

}  // namespace chihat
