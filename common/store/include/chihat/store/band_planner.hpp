#pragma once
// BandPlanner: how the bands of a model (or of a selection) are computed — which engine, in what
// steps, at what expected cost — apart from where they are kept (CoefficientCache, the store).
//
// Engines: band 0 is the volume (an O(T) fan at k = 0, no engine set-up); other bands come from
// the vectorised exact engine (ExactFrameEngine, to rounding) or from a full-spectrum fill
// (SpectrumEngine, all |k|∞ <= K at once, within spectrum_tolerance·V/L³), or — a selection near
// one computed recently — from that selection's stored bands plus the fan of the triangles added
// minus the fan of those removed (incremental views, exact to rounding). A selection goes
// through the same engines as a whole model once closed by cone triangles from the frame centre
// over its boundary edges (close_selection, selection.hpp).
//
// Plans: plan(source, from, to) walks the bands in order and, at each missing band b, weighs the
// exact band against the fills K >= b of a few sizes with one cost model (CostModel). A fill is
// chosen when it pays (estimated fill · fill_margin < the exact bands b..K it replaces) and when
// band b, which waits for the whole fill, waits at most fill_latency × the plan's time so far
// (plus band b's own exact time): the first bands come exact within milliseconds, then fills of
// growing K as the stream's elapsed time allows them, every band sent the moment it exists. A
// stream keeps its plan; each band() of it passes its step, so no band waits for a later one's
// computation unless its step is a fill covering it.
//
// Prepared models: each source's closed surface and exact engine are built once (on its first
// band above 0) and kept, least recently used first out, within prepared_memory_bytes (~150
// bytes per triangle), so a stream pays no per-band set-up; forget() drops a deleted mesh's.
//
// Units: seconds are wall seconds on this machine with `threads` threads (0: the current oneTBB
// arena's concurrency). Thread safety: every method may be called concurrently; concurrent
// fills of one model run once (the second waits and finds its band stored).

#include <cstddef>
#include <cstdint>
#include <functional>
#include <memory>
#include <string>
#include <string_view>
#include <vector>

#include "chihat/bands/bands.hpp"
#include "chihat/exact/exact_transform.hpp"
#include "chihat/spectrum/spectrum_engine.hpp"

namespace chihat {

struct ModelSource;
struct ModelKey;
struct BandValues;
using BandPtr = std::shared_ptr<const BandValues>;

enum class PlanEngine {
  kStored,    // already in the store
  kVolume,    // band 0: the fan at k = 0
  kExact,     // ExactFrameEngine, band by band
  kDerived,   // a nearby selection's stored bands plus the difference's fan
  kSpectrum,  // one SpectrumEngine fill for every |k|∞ <= K
};
const char* plan_engine_name(PlanEngine engine);

// One cost model for every engine, in wall seconds. Its constants are nominal values measured on
// the 2-core development VM (docs/PERFORMANCE.md) until calibrate() replaces them together from
// one probe on the running machine, so the ratios that choose between engines stay right.
struct CostModel {
  double frame_ns_per_pair = 2.5;             // ExactFrameEngine, one thread, per triangle·wavenumber
  double frame_build_ns_per_triangle = 200;   // its construction, once per prepared model
  double volume_ns_per_triangle = 30;         // band 0: the fan at k = 0
  double spectrum_scale = 1.0;                // × SpectrumEngine::estimated_seconds (its own stage model)
  bool calibrated = false;
  double calibration_seconds = 0;             // what the probe took
  std::uint64_t observations = 0;             // computations folded in by observe()

  // Band b of a surface of `triangles` on `threads` threads (its set-up excluded).
  double exact_band_seconds(std::size_t triangles, int band, int threads) const;
  double volume_seconds(std::size_t triangles) const;
  // Folds one measured computation into the model: the exact engine's pairs per second, or the
  // spectrum's scale, moves a quarter of the way to the measured ratio (clamped to 4x either
  // way per observation, so one computation slowed by a loaded machine cannot derail plans).
  void observe(PlanEngine engine, double estimated_seconds, double measured_seconds);
  // Measures both engines on a probe (an icosphere of ~20k triangles: the frame engine on bands
  // 6..8, the spectrum engine at K = 12) and scales the nominal constants to them. ~0.1–0.3 s.
  static CostModel calibrate(const SpectrumEngine& spectrum, int threads);
};

struct PlannerOptions {
  EvalOptions eval;  // threads of the engines (relative_to_apex is set internally)
  // Full-spectrum fills: max error relative to V/L³; 0 turns them off (every band exact, to rounding).
  double spectrum_tolerance = 1e-12;
  int spectrum_max_band = 64;  // largest K of a fill; its fine grid is ~3·(4K)³·8 bytes (K = 64: 0.5 GB)
  // FFTW plans of fills: false, FFTW_ESTIMATE; true, FFTW_MEASURE with wisdom in fftw_wisdom_file.
  bool spectrum_measure_fft = false;
  std::string fftw_wisdom_file;
  double fill_margin = 1.3;    // a fill must be estimated this much cheaper than the exact bands it replaces
  double fill_latency = 2.0;   // band b may wait for a fill at most this × (the plan's time so far + its exact time)
  double min_fill_seconds = 0.02;  // exact work below this never starts a fill
  std::size_t prepared_memory_bytes = std::size_t{1} << 30;  // kept surfaces and engines
  // Receives a line when a fill fails (and the bands are computed exactly instead); may be called
  // from any computing thread.
  std::function<void(std::string_view)> diagnostics;
};


// Bands first..last through one engine; K is the fill's band limit (kSpectrum only).
struct PlanStep {
  int first = 0, last = 0;
  PlanEngine engine = PlanEngine::kExact;
  int K = 0;
  double seconds = 0;  // estimated, the whole step
};

struct BandPlan {
  std::vector<PlanStep> steps;  // in band order, covering from..to without gaps
  double seconds = 0;           // estimated total
  std::size_t triangles = 0;    // of the surface the engines run on
  // The step that produces band b (nullptr outside the plan).
  const PlanStep* step_for(int band) const;
  // "0 volume; 1-10 exact (0.21 s); 11-16 spectrum K=16 (0.35 s); ... ≈ 1.9 s".
  std::string describe() const;
  // Estimated seconds from the plan's start until band b exists.
  double seconds_until(int band) const;
};

// What the planner needs of the store: presence (cheap, no I/O), stored values (memory or disk,
// never computing) and a place for the bands a fill makes beyond the one asked for.
struct BandStoreView {
  std::function<bool(const ModelKey&, int band)> contains;
  std::function<BandPtr(const ModelKey&, int band)> find;
  std::function<void(const ModelKey&, BandPtr)> put;
};

struct PlannerStats {
  std::uint64_t spectrum_fills = 0;
  std::uint64_t prefetched_bands = 0;  // bands a fill stored beyond the one asked for
  std::uint64_t derived_bands = 0;
  std::uint64_t exact_bands = 0;
  std::uint64_t volume_bands = 0;
  std::uint64_t engines_built = 0;     // prepared models built (surfaces and exact engines)
  std::uint64_t forgotten_models = 0;  // prepared models released by forget()
  std::size_t prepared_models = 0;
  std::size_t prepared_bytes = 0;
};

class BandPlanner {
 public:
  explicit BandPlanner(PlannerOptions options = {});
  ~BandPlanner();
  BandPlanner(const BandPlanner&) = delete;
  BandPlanner& operator=(const BandPlanner&) = delete;

  const PlannerOptions& options() const;
  CostModel cost_model() const;
  void set_cost_model(const CostModel& model);
  // calibrate() on this planner's engines and threads, then set_cost_model. Returns the model.
  CostModel calibrate();

  // The plan for bands from..to of `source` (0 <= from <= to <= kMaxSupportedBand). For a
  // selection near a recent one this also chooses its base (and remembers the selection as a base
  // for later ones). O(T) for the first plan of a source (size statistics), then O(to − from).
  Result<BandPlan> plan(const ModelSource& source, const ModelKey& key, int from, int to,
                        const BandStoreView& store);

  // Band b as `step` says (nullptr: a plan of b alone). A fill also puts every other band <= K
  // that the store lacks through store.put before returning. Validates the source's indices.
  Result<BandPtr> compute(const ModelSource& source, const ModelKey& key, int band, const PlanStep* step,
                          const BandStoreView& store);

  // Releases what is kept for the mesh of `content_hash` (ModelKey::content_hash): the prepared
  // surfaces, exact engines and derivations of every frame and selection of it, and its
  // selections as bases for derivations. For a model deleted or replaced (the server calls it
  // when no model of that content remains); a computation running on it keeps what it holds
  // until it ends, and a later request prepares the mesh again. Returns the prepared models
  // released. O(prepared models + recent selections).
  std::size_t forget(std::string_view content_hash);

  PlannerStats stats() const;

 private:
  struct State;
  std::unique_ptr<State> state_;
};

}  // namespace chihat
