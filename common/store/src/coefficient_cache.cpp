#include "chihat/store/coefficient_cache.hpp"

#include <algorithm>
#include <cstdio>
#include <span>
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
  return s;
}

std::string ModelKey::digest() const { return sha1_hex(text()); }

ModelKey model_key(const ModelSource& source) {
  return ModelKey{source.content_hash, source.frame.centre(), source.frame.period(), source.selection_hash,
                  kCoefficientCacheFormatVersion};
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

Result<BandPtr> CoefficientCache::State::compute(const ModelSource& source, const ModelKey& key, int band,
                                                 TransformSlot& slot) {
  if (!slot.validated) {
    if (!source.mesh) return make_error(ErrorCode::kInvalidArgument, "coefficient cache: model source has no mesh");
    const TriangleMesh& mesh = *source.mesh;
    // Checked here so that bad input is a Result, not an out-of-range access: the triangles used.
    const std::size_t count = source.triangles ? source.triangles->size() : mesh.triangles.size();
    for (std::size_t i = 0; i < count; ++i) {
      const std::size_t t = source.triangles ? (*source.triangles)[i] : i;
      if (t >= mesh.triangles.size()) {
        return make_error(ErrorCode::kInvalidArgument,
                          "coefficient cache: selected triangle " + std::to_string(t) + " out of range");
      }
      for (std::uint32_t v : mesh.triangles[t]) {
        if (v >= mesh.vertices.size()) {
          return make_error(ErrorCode::kInvalidMesh, "coefficient cache: triangle " + std::to_string(t) +
                                                         " has a vertex index out of range");
        }
      }
    }
    slot.validated = true;
  }
  if (options.on_compute) options.on_compute(key, band);
  if (source.triangles && !slot.derivation_decided) plan_derivation(source, key, key.text(), slot);
  if (slot.derivation) {
    if (BandPtr derived = derive(source, band, slot)) return derived;
  }
  if (!source.triangles && !slot.spectrum_decided) consider_spectrum(source, key, band, slot);
  const bool from_grid = slot.grid && band <= slot.grid->K;
  if (!from_grid && (!slot.frame_engine || slot.frame_engine->max_band() < band)) {
    if (source.triangles && !slot.selection_surface) {
      // The selection closed by cone triangles from the frame centre: the same fan, and a closed
      // surface, so the vectorised frame engine computes it (2–3 ns per triangle·coefficient
      // instead of the scalar fan's ~300; docs/exact-engine.md §8).
      slot.selection_surface.emplace(close_selection(*source.mesh, *source.triangles, source.frame.centre()));
    }
    // Built only when needed: its phase tables cost O(V·max_band), wasted when a spectrum serves.
    slot.frame_engine.emplace(source.triangles ? *slot.selection_surface : *source.mesh, source.frame,
                              std::max(slot.max_band, band));
  }
  const std::vector<Wavenumber> ks = band_wavenumbers(band);
  auto values = std::make_shared<BandValues>();
  values->band = band;
  if (from_grid) {
    values->values.reserve(ks.size());
    for (const Wavenumber& k : ks) values->values.push_back(slot.grid->at(k));
  } else {
    values->values = slot.frame_engine->coefficients(ks, options.eval);
  }
  {
    std::lock_guard lock(mutex);
    ++stats.computed_bands;
    stats.computed_coefficients += ks.size();
  }
  return BandPtr(std::move(values));
}

const SpectrumEngine& CoefficientCache::State::spectrum_engine() {
  std::call_once(spectrum_once, [this] {
    SpectrumOptions o;
    o.tolerance = options.spectrum_tolerance;
    o.threads = options.eval.threads;
    o.fft_effort = options.spectrum_measure_fft ? nufft::FftEffort::kMeasure : nufft::FftEffort::kEstimate;
    // Fills are rare and a server should not hold a 0.5 GB grid between them.
    o.keep_fine_grids = false;
    // Planning a K = 64 grid with FFTW_MEASURE takes seconds; wisdom next to the bands makes
    // that a one-time cost per machine rather than per process.
    if (disk_enabled && options.spectrum_measure_fft) o.fftw_wisdom_file = (directory / ".fftw-wisdom").string();
    spectrum.emplace(std::move(o));
  });
  return *spectrum;
}

void CoefficientCache::State::consider_spectrum(const ModelSource& source, const ModelKey& key, int band,
                                                TransformSlot& slot) {
  slot.spectrum_decided = true;
  if (!(options.spectrum_tolerance > 0) || options.spectrum_max_band < 1) return;
  const int cap = std::min(options.spectrum_max_band, SpectrumEngine::kMaxBand);
  const int K = std::min(cap, slot.single ? lookahead_band(band) : slot.max_band);
  if (K < band) return;
  // What the exact engine would do: band alone for an isolated band(), band..K for bands() or a
  // walk (bands above K are computed exactly either way).
  std::size_t pairs_per_triangle = 0;
  for (int b = band; b <= (slot.single && !slot.walk ? band : K); ++b) pairs_per_triangle += band_size(b);
  const TriangleMesh& mesh = *source.mesh;
  const double exact =
      SpectrumEngine::estimated_frame_seconds(mesh.triangles.size(), pairs_per_triangle, options.eval.threads);
  // Cheap triage before the O(T) estimate: the spectrum costs at least its FFT.
  if (exact < SpectrumEngine::kMinSpectrumSeconds) return;
  const SpectrumEngine& engine = spectrum_engine();
  const double full = engine.estimated_seconds(mesh, source.frame, K, options.eval.threads);
  if (!(full * SpectrumEngine::kFillMargin < exact)) return;
  if (slot.single && slot.walk) {
    // A streaming client sees band b only after the whole fill: allow at most walk_latency times
    // band b's own exact time, so low bands stay quick and only expensive bands trigger fills.
    const double alone =
        SpectrumEngine::estimated_frame_seconds(mesh.triangles.size(), band_size(band), options.eval.threads);
    if (!(full * SpectrumEngine::kFillMargin < options.spectrum_walk_latency * alone)) return;
  }
  auto grid = engine.coefficients(mesh, source.frame, K);
  if (!grid) {
    // Out of memory for the fine grid, say: the exact engine still answers.
    report("coefficient cache: full-spectrum fill of K = " + std::to_string(K) + " failed (" + grid.error().message +
           "); computing bands exactly");
    return;
  }
  slot.grid.emplace(std::move(*grid));
  {
    std::lock_guard lock(mutex);
    ++stats.spectrum_fills;
  }
  if (slot.single) prefetch(key, band, *slot.grid);
}

void CoefficientCache::State::prefetch(const ModelKey& key, int asked, const CoefficientGrid& grid) {
  const std::string key_text = key.text();
  const std::string digest = sha1_hex(key_text);
  for (int b = 0; b <= grid.K; ++b) {
    if (b == asked) continue;
    const std::string id = key_text + '#' + std::to_string(b);
    bool on_disk = false;
    {
      std::lock_guard lock(mutex);
      if (memory.count(id)) continue;
      on_disk = disk.count(file_name(digest, b)) != 0;
    }
    auto values = std::make_shared<BandValues>();
    values->band = b;
    const std::vector<Wavenumber> ks = band_wavenumbers(b);
    values->values.reserve(ks.size());
    for (const Wavenumber& k : ks) values->values.push_back(grid.at(k));
    {
      std::lock_guard lock(mutex);
      memory_put_locked(id, values);
      ++stats.prefetched_bands;
    }
    if (disk_enabled && !on_disk) disk_store(key, key_text, digest, *values);
  }
}

Result<BandPtr> CoefficientCache::State::get(const ModelSource& source, const ModelKey& key,
                                             const std::string& key_text, const std::string& digest, int band,
                                             TransformSlot& slot, BandOrigin* origin) {
  const std::string id = key_text + '#' + std::to_string(band);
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
    } else {
      result.emplace(compute(source, key, band, slot));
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
  if (how == BandOrigin::kComputed && result->ok() && disk_enabled) disk_store(key, key_text, digest, *result->value());
  if (origin) *origin = how;
  return std::move(*result);
}

CoefficientCache::CoefficientCache(CacheOptions options) : state_(std::make_unique<State>(std::move(options))) {
  state_->open_directory();
}

CoefficientCache::~CoefficientCache() = default;

Result<BandPtr> CoefficientCache::band(const ModelSource& source, int b, BandOrigin* origin) {
  if (b < 0 || b > kMaxSupportedBand) {
    return make_error(ErrorCode::kInvalidArgument, "coefficient cache: band " + std::to_string(b) +
                                                       " outside 0.." + std::to_string(kMaxSupportedBand));
  }
  const ModelKey key = model_key(source);
  const std::string text = key.text();
  TransformSlot slot;
  slot.max_band = b;
  slot.single = true;
  {
    std::lock_guard lock(state_->mutex);
    // Bounded: forgetting a walk only costs one band computed the exact way.
    if (state_->last_single.size() > 4096) state_->last_single.clear();
    auto [it, inserted] = state_->last_single.try_emplace(text, b);
    slot.walk = !inserted && it->second == b - 1;
    it->second = b;
  }
  return state_->get(source, key, text, sha1_hex(text), b, slot, origin);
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
  TransformSlot slot;  // built on the first miss, shared by the rest of the range
  slot.max_band = to;
  std::vector<BandPtr> out;
  out.reserve(static_cast<std::size_t>(to - from + 1));
  for (int b = from; b <= to; ++b) {
    BandOrigin origin = BandOrigin::kComputed;
    auto r = state_->get(source, key, text, digest, b, slot, &origin);
    if (!r) return r.error();
    out.push_back(std::move(r.value()));
    if (progress) progress(b, origin);
  }
  return out;
}

Result<bool> CoefficientCache::put(const ModelKey& key, BandPtr values) {
  if (!values || values->band < 0 || values->band > kMaxSupportedBand ||
      values->values.size() != band_size(values->band)) {
    return make_error(ErrorCode::kInvalidArgument, "coefficient cache: put of a malformed band");
  }
  const std::string text = key.text();
  {
    std::lock_guard lock(state_->mutex);
    state_->memory_put_locked(text + '#' + std::to_string(values->band), values);
  }
  if (state_->disk_enabled) state_->disk_store(key, text, sha1_hex(text), *values);
  return true;
}

BandPtr CoefficientCache::find(const ModelKey& key, int b) {
  if (b < 0 || b > kMaxSupportedBand) return nullptr;
  const std::string text = key.text();
  const std::string id = text + '#' + std::to_string(b);
  {
    std::lock_guard lock(state_->mutex);
    if (BandPtr hit = state_->memory_get_locked(id)) {
      ++state_->stats.memory_hits;
      return hit;
    }
  }
  if (!state_->disk_enabled) return nullptr;
  BandPtr loaded = state_->disk_load(key, text, sha1_hex(text), b);
  if (loaded) {
    std::lock_guard lock(state_->mutex);
    ++state_->stats.disk_hits;
    state_->memory_put_locked(id, loaded);
  }
  return loaded;
}

void CoefficientCache::clear_memory() {
  std::lock_guard lock(state_->mutex);
  state_->lru.clear();
  state_->memory.clear();
  state_->memory_bytes = 0;
}

CacheStats CoefficientCache::stats() const {
  std::lock_guard lock(state_->mutex);
  CacheStats s = state_->stats;
  s.memory_entries = state_->memory.size();
  s.memory_bytes = state_->memory_bytes;
  s.disk_files = state_->disk.size();
  s.disk_bytes = state_->disk_bytes;
  s.disk_enabled = state_->disk_enabled;
  return s;
}

}  // namespace chihat
