#include "chihat/store/band_planner.hpp"

#include <tbb/task_arena.h>

#include <algorithm>
#include <chrono>
#include <cmath>
#include <cstdio>
#include <utility>

#include "chihat/base/sha1.hpp"
#include "chihat/mesh/selection.hpp"
#include "planner_state.hpp"

namespace chihat {

namespace {

using namespace planner_detail;
using Clock = std::chrono::steady_clock;

double seconds_since(Clock::time_point t0) { return std::chrono::duration<double>(Clock::now() - t0).count(); }

// A sphere of 8·4^levels triangles (subdivided octahedron, outward): the calibration probe, a
// closed mesh of typical scan-like triangles without any file.
TriangleMesh icosphere(int levels) {
  TriangleMesh m;
  m.vertices = {{1, 0, 0}, {-1, 0, 0}, {0, 1, 0}, {0, -1, 0}, {0, 0, 1}, {0, 0, -1}};
  m.triangles = {{0, 2, 4}, {2, 1, 4}, {1, 3, 4}, {3, 0, 4}, {2, 0, 5}, {1, 2, 5}, {3, 1, 5}, {0, 3, 5}};
  for (int level = 0; level < levels; ++level) {
    std::map<std::pair<std::uint32_t, std::uint32_t>, std::uint32_t> midpoints;
    auto midpoint = [&](std::uint32_t a, std::uint32_t b) {
      const auto edge = std::minmax(a, b);
      auto [it, inserted] = midpoints.try_emplace(edge, static_cast<std::uint32_t>(m.vertices.size()));
      if (inserted) {
        const Vec3 v = (m.vertices[a] + m.vertices[b]) * 0.5;
        m.vertices.push_back(v * (1.0 / norm(v)));
      }
      return it->second;
    };
    std::vector<Triangle> next;
    next.reserve(m.triangles.size() * 4);
    for (const Triangle& t : m.triangles) {
      const std::uint32_t ab = midpoint(t[0], t[1]), bc = midpoint(t[1], t[2]), ca = midpoint(t[2], t[0]);
      next.push_back({t[0], ab, ca});
      next.push_back({ab, t[1], bc});
      next.push_back({ca, bc, t[2]});
      next.push_back({ab, bc, ca});
    }
    m.triangles = std::move(next);
  }
  return m;
}

// Bytes a prepared model holds: its own closed surface (selections; a whole model shares the
// catalog's mesh) and, once built, its exact engine.
std::size_t prepared_size(const Prepared& p, bool own_surface) {
  const std::size_t t = p.surface ? p.surface->triangles.size() : 0;
  return (own_surface ? t * kSurfaceBytesPerTriangle : 0) + (p.engine ? t * kPreparedBytesPerTriangle : 0);
}

BandPtr make_band(int band, std::vector<std::complex<double>> values) {
  auto out = std::make_shared<BandValues>();
  out->band = band;
  out->values = std::move(values);
  return out;
}

void append(std::string& s, const char* format, double a, double b = 0, double c = 0) {
  char buffer[96];
  std::snprintf(buffer, sizeof buffer, format, a, b, c);
  s += buffer;
}

}  // namespace

const char* plan_engine_name(PlanEngine engine) {
  switch (engine) {
    case PlanEngine::kStored: return "stored";
    case PlanEngine::kVolume: return "volume";
    case PlanEngine::kExact: return "exact";
    case PlanEngine::kDerived: return "derived";
    case PlanEngine::kSpectrum: return "spectrum";
  }
  return "?";
}

const PlanStep* BandPlan::step_for(int band) const {
  for (const PlanStep& s : steps) {
    if (band >= s.first && band <= s.last) return &s;
  }
  return nullptr;
}

double BandPlan::seconds_until(int band) const {
  double t = 0;
  for (const PlanStep& s : steps) {
    if (band < s.first) break;
    if (s.engine == PlanEngine::kSpectrum || band >= s.last) {
      t += s.seconds;
    } else {  // band by band: the step's bands up to `band`, pro rata of their sizes
      std::size_t all = 0, upto = 0;
      for (int b = s.first; b <= s.last; ++b) all += band_size(b), upto += b <= band ? band_size(b) : 0;
      t += s.seconds * static_cast<double>(upto) / static_cast<double>(std::max<std::size_t>(all, 1));
    }
  }
  return t;
}

std::string BandPlan::describe() const {
  std::string s;
  for (const PlanStep& step : steps) {
    if (!s.empty()) s += "; ";
    if (step.first == step.last) {
      append(s, "%.0f", step.first);
    } else {
      append(s, "%.0f-%.0f", step.first, step.last);
    }
    s += ' ';
    s += plan_engine_name(step.engine);
    if (step.engine == PlanEngine::kSpectrum) append(s, " K=%.0f", step.K);
    if (step.engine != PlanEngine::kStored) append(s, " (%.3f s)", step.seconds);
  }
  append(s, "; ~%.3f s in all", seconds);
  return s;
}

double CostModel::exact_band_seconds(std::size_t triangles, int band, int threads) const {
  return 1e-9 * static_cast<double>(triangles) * static_cast<double>(band_size(band)) * frame_ns_per_pair /
         std::max(threads, 1);
}

double CostModel::volume_seconds(std::size_t triangles) const {
  return 1e-9 * static_cast<double>(triangles) * volume_ns_per_triangle;
}

void CostModel::observe(PlanEngine engine, double estimated_seconds, double measured_seconds) {
  // Tiny computations are dominated by overheads the model does not describe.
  if (!(estimated_seconds > 1e-3) || !(measured_seconds > 1e-3)) return;
  const double ratio = std::clamp(measured_seconds / estimated_seconds, 0.25, 4.0);
  const double step = std::pow(ratio, 0.25);  // a quarter of the way, geometrically
  if (engine == PlanEngine::kExact || engine == PlanEngine::kDerived) {
    frame_ns_per_pair *= step;
    volume_ns_per_triangle *= step;
  } else if (engine == PlanEngine::kSpectrum) {
    spectrum_scale *= step;
  } else {
    return;
  }
  ++observations;
}

CostModel CostModel::calibrate(const SpectrumEngine& spectrum, int threads) {
  const auto t0 = Clock::now();
  CostModel nominal;
  const TriangleMesh probe = icosphere(5);  // 8192 triangles
  auto frame = ModelFrame::around(bounding_box(probe));
  if (!frame) return nominal;
  EvalOptions eval;
  eval.threads = threads;
  const int t = std::max(threads, 1);
  // Best of two runs each: the first pays page faults and FFTW's planning.
  double build = 1e9, exact = 1e9, full = 1e9;
  std::size_t pairs = 0;
  for (int run = 0; run < 2; ++run) {
    auto start = Clock::now();
    ExactFrameEngine engine(probe, *frame, kMaxSupportedBand);
    build = std::min(build, seconds_since(start));
    start = Clock::now();
    pairs = 0;
    for (int b = 6; b <= 8; ++b) {
      const auto ks = band_wavenumbers(b);
      pairs += ks.size();
      (void)engine.coefficients(ks, eval);
    }
    exact = std::min(exact, seconds_since(start));
    start = Clock::now();
    if (!spectrum.coefficients(probe, *frame, 12)) return nominal;
    full = std::min(full, seconds_since(start));
  }
  CostModel m;
  const double n = static_cast<double>(probe.triangles.size());
  m.frame_ns_per_pair = exact * 1e9 * t / (n * static_cast<double>(pairs));
  m.frame_build_ns_per_triangle = build * 1e9 / n;
  // The volume is one fan evaluation: the exact engine's per-pair cost scaled by the fan's
  // measured ratio to it at k = 0 (~10x a surface pair: four nodes, long double phases).
  m.volume_ns_per_triangle = nominal.volume_ns_per_triangle * m.frame_ns_per_pair / nominal.frame_ns_per_pair;
  m.spectrum_scale = full / std::max(spectrum.estimated_seconds(probe, *frame, 12, threads), 1e-6);
  m.calibrated = true;
  m.calibration_seconds = seconds_since(t0);
  return m;
}

// ---- state ----

const SpectrumEngine& BandPlanner::State::spectrum_engine(double tolerance) {
  std::lock_guard lock(spectrum_mutex);
  auto& engine = spectrum[tolerance];
  if (!engine) {
    SpectrumOptions o;
    o.tolerance = tolerance;
    o.threads = options.eval.threads;
    o.fft_effort = options.spectrum_measure_fft ? nufft::FftEffort::kMeasure : nufft::FftEffort::kEstimate;
    // Fills are rare and a server should not hold a 0.5 GB grid between them.
    o.keep_fine_grids = false;
    o.fftw_wisdom_file = options.fftw_wisdom_file;
    engine = std::make_unique<const SpectrumEngine>(std::move(o));
  }
  return *engine;
}

double BandPlanner::State::fill_tolerance(const ModelKey& key) const {
  const double standard = options.spectrum_tolerance > 0 ? options.spectrum_tolerance : 1e-12;
  return std::max(standard, key.fill_tolerance);
}

void BandPlanner::State::observe(PlanEngine engine, double estimated, double measured) {
  std::lock_guard lock(mutex);
  cost.observe(engine, estimated, measured);
}

int BandPlanner::State::threads() const {
  return options.eval.threads > 0 ? options.eval.threads : std::max(1, tbb::this_task_arena::max_concurrency());
}

void BandPlanner::State::charge(Prepared& p, std::size_t bytes) {
  std::lock_guard lock(mutex);
  if (bytes <= p.bytes) return;
  // Evicted while in use (its users hold it alive): no longer counted, and not re-admitted.
  const auto it = prepared.find(p.key_text);
  if (it == prepared.end() || it->second->get() != &p) return;
  prepared_bytes += bytes - p.bytes;
  p.bytes = bytes;
  // Least recently used first; the newest stays even alone over budget (it is in use).
  while (prepared_bytes > options.prepared_memory_bytes && lru.size() > 1) {
    const auto& victim = lru.front();
    prepared_bytes -= victim->bytes;
    prepared.erase(victim->key_text);
    lru.pop_front();
  }
}

std::shared_ptr<Prepared> BandPlanner::State::prepare(const ModelSource& source, const ModelKey& key,
                                                      const std::string& key_text, Result<bool>& valid) {
  std::shared_ptr<Prepared> p;
  {
    std::lock_guard lock(mutex);
    if (auto it = prepared.find(key_text); it != prepared.end()) {
      lru.splice(lru.end(), lru, it->second);
      p = *it->second;
    } else {
      p = std::make_shared<Prepared>();
      p->key_text = key_text;
      p->content_hash = key.content_hash;
      lru.push_back(p);
      prepared.emplace(key_text, std::prev(lru.end()));
    }
  }
  std::lock_guard build(p->mutex);
  if (!p->validated) {
    if (!source.mesh) {
      valid = make_error(ErrorCode::kInvalidArgument, "coefficient cache: model source has no mesh");
      return p;
    }
    const TriangleMesh& mesh = *source.mesh;
    // Checked here so that bad input is a Result, not an out-of-range access: the triangles used.
    const std::size_t count = source.triangles ? source.triangles->size() : mesh.triangles.size();
    for (std::size_t i = 0; i < count; ++i) {
      const std::size_t t = source.triangles ? (*source.triangles)[i] : i;
      if (t >= mesh.triangles.size()) {
        valid = make_error(ErrorCode::kInvalidArgument,
                           "coefficient cache: selected triangle " + std::to_string(t) + " out of range");
        return p;
      }
      for (std::uint32_t v : mesh.triangles[t]) {
        if (v >= mesh.vertices.size()) {
          valid = make_error(ErrorCode::kInvalidMesh, "coefficient cache: triangle " + std::to_string(t) +
                                                          " has a vertex index out of range");
          return p;
        }
      }
    }
    if (source.triangles) {
      // The selection closed by cone triangles from the frame centre: the same fan, and a closed
      // surface, so the vectorised frame engine and the spectrum engine compute it (2–3 ns per
      // triangle·coefficient instead of the scalar fan's ~300; docs/exact-engine.md §8).
      p->surface = std::make_shared<const TriangleMesh>(
          close_selection(mesh, *source.triangles, source.frame.centre()));
    } else {
      p->surface = source.mesh;
    }
    p->validated = true;
    if (source.triangles) plan_derivation(*p, source, key);
    charge(*p, prepared_size(*p, source.triangles != nullptr));
  }
  valid = true;
  return p;
}

double BandPlanner::State::spectrum_seconds(Prepared& p, const ModelSource& source, int K, double tolerance) {
  // Under p.mutex (callers): the estimate is an O(T) pass, memoised per tolerance and K.
  auto [it, inserted] = p.spectrum_estimates.try_emplace({tolerance, K}, 0.0);
  if (inserted) it->second = spectrum_engine(tolerance).estimated_seconds(*p.surface, source.frame, K, threads());
  return it->second;
}

// ---- planner ----

BandPlanner::BandPlanner(PlannerOptions options) : state_(std::make_unique<State>(std::move(options))) {}
BandPlanner::~BandPlanner() = default;

const PlannerOptions& BandPlanner::options() const { return state_->options; }

CostModel BandPlanner::cost_model() const {
  std::lock_guard lock(state_->mutex);
  return state_->cost;
}

void BandPlanner::set_cost_model(const CostModel& model) {
  std::lock_guard lock(state_->mutex);
  state_->cost = model;
}

CostModel BandPlanner::calibrate() {
  CostModel m = CostModel::calibrate(state_->spectrum_engine(state_->fill_tolerance(ModelKey{})), state_->threads());
  set_cost_model(m);
  return m;
}

std::size_t BandPlanner::forget(std::string_view content_hash) {
  // Moved out under the lock and destroyed after it: an engine's destruction frees hundreds of
  // MB for a large mesh, which need not hold every other planning thread.
  std::vector<std::shared_ptr<Prepared>> released;
  {
    std::lock_guard lock(state_->mutex);
    for (auto it = state_->lru.begin(); it != state_->lru.end();) {
      if ((*it)->content_hash != content_hash) {
        ++it;
        continue;
      }
      state_->prepared_bytes -= (*it)->bytes;
      state_->prepared.erase((*it)->key_text);
      released.push_back(std::move(*it));
      it = state_->lru.erase(it);
    }
    state_->recent_selections.remove_if(
        [&](const planner_detail::RecentSelection& r) { return r.key.content_hash == content_hash; });
    state_->stats.forgotten_models += released.size();
  }
  return released.size();
}

PlannerStats BandPlanner::stats() const {
  std::lock_guard lock(state_->mutex);
  PlannerStats s = state_->stats;
  s.prepared_models = state_->lru.size();
  s.prepared_bytes = state_->prepared_bytes;
  return s;
}

Result<BandPlan> BandPlanner::plan(const ModelSource& source, const ModelKey& key, int from, int to,
                                   const BandStoreView& store) {
  if (from < 0 || to > kMaxSupportedBand || from > to) {
    return make_error(ErrorCode::kInvalidArgument, "band plan: range " + std::to_string(from) + ".." +
                                                       std::to_string(to) + " invalid (0 <= from <= to <= " +
                                                       std::to_string(kMaxSupportedBand) + ")");
  }
  State& s = *state_;
  Result<bool> valid = true;
  // Prepared models (surfaces, engines, derivation bases) are shared by every fill tolerance.
  const ModelKey prepared_key = key.default_tolerance();
  auto p = s.prepare(source, prepared_key, prepared_key.text(), valid);
  if (!valid) return valid.error();
  const double tolerance = s.fill_tolerance(key);
  const CostModel cost = cost_model();
  const int threads = s.threads();
  std::lock_guard lock(p->mutex);
  const std::size_t T = p->surface->triangles.size();
  const Derivation* derivation = p->derivation ? &*p->derivation : nullptr;

  BandPlan plan;
  plan.triangles = T;
  auto push = [&](PlanStep step) {
    plan.seconds += step.seconds;
    if (!plan.steps.empty()) {
      PlanStep& last = plan.steps.back();
      if (last.engine == step.engine && step.engine != PlanEngine::kSpectrum && last.last + 1 == step.first) {
        last.last = step.last;
        last.seconds += step.seconds;
        return;
      }
    }
    plan.steps.push_back(step);
  };
  // Per band: stored, derivable, else its exact cost (what a fill would replace).
  std::vector<PlanEngine> kind(static_cast<std::size_t>(to + 1), PlanEngine::kExact);
  std::vector<double> exact(static_cast<std::size_t>(to + 1), 0.0);
  for (int b = from; b <= to; ++b) {
    const auto i = static_cast<std::size_t>(b);
    if (store.contains(key, b)) {
      kind[i] = PlanEngine::kStored;
    } else if (b == 0) {
      kind[i] = PlanEngine::kVolume;
      exact[i] = cost.volume_seconds(T);
    } else if (derivation && store.contains(derivation->base.key, b)) {
      kind[i] = PlanEngine::kDerived;
      exact[i] = cost.exact_band_seconds(derivation->triangles, b, threads);
    } else {
      exact[i] = cost.exact_band_seconds(T, b, threads);
    }
  }
  const bool fills = s.options.spectrum_tolerance > 0 && s.options.spectrum_max_band >= 1;
  const int cap = std::min({s.options.spectrum_max_band, SpectrumEngine::kMaxBand, to});
  bool engine_cost_charged = p->engine.has_value();
  double t = 0;
  for (int b = from; b <= to;) {
    const auto i = static_cast<std::size_t>(b);
    if (kind[i] != PlanEngine::kExact) {
      push({b, b, kind[i], 0, exact[i]});
      t += exact[i];
      ++b;
      continue;
    }
    const double build = engine_cost_charged ? 0.0 : 1e-9 * static_cast<double>(T) * cost.frame_build_ns_per_triangle;
    const double own = exact[i] + build;
    int best = -1;
    double best_seconds = 0;
    if (fills) {
      // Candidates K: b itself, every fourth K, and the range's end; the largest that pays and
      // keeps band b's wait within fill_latency of the plan so far wins (it replaces the most).
      double replaced = build;
      for (int K = b; K <= cap; ++K) {
        const auto k = static_cast<std::size_t>(K);
        if (kind[k] == PlanEngine::kExact || kind[k] == PlanEngine::kDerived) replaced += exact[k];
        if (K != b && K % 4 != 0 && K != cap) continue;
        if (replaced < s.options.min_fill_seconds) continue;
        const double full = cost.spectrum_scale * s.spectrum_seconds(*p, source, K, tolerance);
        if (!(full * s.options.fill_margin < replaced)) continue;
        if (!(full <= s.options.fill_latency * (t + own))) continue;
        best = K;
        best_seconds = full;
      }
    }
    if (best >= 0) {
      push({b, best, PlanEngine::kSpectrum, best, best_seconds});
      t += best_seconds;
      b = best + 1;
      continue;
    }
    push({b, b, PlanEngine::kExact, 0, own});
    engine_cost_charged = true;
    t += own;
    ++b;
  }
  return plan;
}

Result<BandPtr> BandPlanner::compute(const ModelSource& source, const ModelKey& key, int band, const PlanStep* step,
                                     const BandStoreView& store) {
  if (band < 0 || band > kMaxSupportedBand) {
    return make_error(ErrorCode::kInvalidArgument, "band plan: band " + std::to_string(band) + " outside 0.." +
                                                       std::to_string(kMaxSupportedBand));
  }
  State& s = *state_;
  const ModelKey prepared_key = key.default_tolerance();
  Result<bool> valid = true;
  auto p = s.prepare(source, prepared_key, prepared_key.text(), valid);
  if (!valid) return valid.error();
  PlanStep alone;
  if (!step || band < step->first || band > step->last) {
    auto single = plan(source, key, band, band, store);
    if (!single) return single.error();
    alone = single->steps.front();
    step = &alone;
  }
  const std::vector<Wavenumber> ks = band_wavenumbers(band);
  EvalOptions eval = s.options.eval;
  if (band == 0) {
    // The volume: the fan at k = 0 — the same sum the exact engine's fan makes, without its set-up.
    const ExactTransform fan = source.triangles
                                   ? ExactTransform(*source.mesh, *source.triangles, source.frame.centre())
                                   : ExactTransform(*source.mesh, source.frame.centre());
    auto values = fourier_coefficients(fan, source.frame, ks, eval);
    std::lock_guard lock(s.mutex);
    ++s.stats.volume_bands;
    return make_band(band, std::move(values));
  }
  if (step->engine == PlanEngine::kStored) {
    if (BandPtr stored = store.find(key, band)) return stored;
  }
  if (step->engine == PlanEngine::kDerived) {
    if (BandPtr derived = s.derive(*p, band, store)) return derived;
  }
  if (step->engine == PlanEngine::kSpectrum && step->K >= band) {
    // One fill per prepared model at a time: a second stream's band waits here and then finds
    // its band stored by the first one's fill.
    std::lock_guard lock(p->fill_mutex);
    if (store.contains(key, band)) {
      if (BandPtr stored = store.find(key, band)) return stored;
    }
    const auto fill_started = Clock::now();
    auto grid = s.spectrum_engine(s.fill_tolerance(key)).coefficients(*p->surface, source.frame, step->K);
    if (grid) {
      s.observe(PlanEngine::kSpectrum, step->seconds, seconds_since(fill_started));
      BandPtr asked;
      std::uint64_t stored_more = 0;
      for (int b = 0; b <= grid->K; ++b) {
        if (b != band && store.contains(key, b)) continue;
        std::vector<std::complex<double>> values;
        const std::vector<Wavenumber> bk = band_wavenumbers(b);
        values.reserve(bk.size());
        for (const Wavenumber& k : bk) values.push_back(grid->at(k));
        BandPtr v = make_band(b, std::move(values));
        if (b == band) {
          asked = std::move(v);
        } else {
          store.put(key, std::move(v));
          ++stored_more;
        }
      }
      std::lock_guard counting(s.mutex);
      ++s.stats.spectrum_fills;
      s.stats.prefetched_bands += stored_more;
      return asked;
    }
    // Out of memory for the fine grid, say: the exact engine still answers.
    if (s.options.diagnostics) {
      s.options.diagnostics("full-spectrum fill of K = " + std::to_string(step->K) + " failed (" +
                            grid.error().message + "); computing bands exactly");
    }
  }
  const ExactFrameEngine* engine = nullptr;
  {
    std::lock_guard lock(p->mutex);
    if (!p->engine) {
      // Built once per prepared model for every band (its cost does not depend on the band limit).
      p->engine.emplace(*p->surface, source.frame, kMaxSupportedBand);
      std::lock_guard counting(s.mutex);
      ++s.stats.engines_built;
    }
    engine = &*p->engine;
  }
  s.charge(*p, prepared_size(*p, source.triangles != nullptr));
  const auto started = Clock::now();
  auto values = engine->coefficients(ks, eval);
  s.observe(PlanEngine::kExact, cost_model().exact_band_seconds(p->surface->triangles.size(), band, s.threads()),
            seconds_since(started));
  std::lock_guard lock(s.mutex);
  ++s.stats.exact_bands;
  return make_band(band, std::move(values));
}

}  // namespace chihat
