// BandPlanner (band_planner.hpp): plans cover their range in order, every band of a stream is
// computed as its step says — none waits for a later band's computation unless its step is a
// fill covering it — engines are built once per model, and the values are the exact engine's
// (to rounding) or within the fill tolerance.
#include <gtest/gtest.h>
#include <tbb/task_arena.h>

#include <algorithm>
#include <cmath>
#include <memory>
#include <optional>
#include <string>
#include <vector>

#include "chihat/bands/bands.hpp"
#include "chihat/exact/exact_frame_engine.hpp"
#include "chihat/store/band_planner.hpp"
#include "chihat/store/coefficient_cache.hpp"
#include "support/test_support.hpp"

namespace chihat {
namespace {

ModelSource source_of(const char* name, const Selection& selection = Selection::all()) {
  auto mesh = std::make_shared<const TriangleMesh>(test::reference_mesh(name));
  auto frame = ModelFrame::around(bounding_box(*mesh));
  EXPECT_TRUE(frame);
  auto source = make_model_source(std::move(mesh), *frame, selection);
  EXPECT_TRUE(source) << (source ? "" : source.error().message);
  return std::move(source.value());
}

void expect_covers(const BandPlan& plan, int from, int to) {
  ASSERT_FALSE(plan.steps.empty());
  EXPECT_EQ(plan.steps.front().first, from);
  EXPECT_EQ(plan.steps.back().last, to);
  for (std::size_t i = 0; i < plan.steps.size(); ++i) {
    const PlanStep& s = plan.steps[i];
    EXPECT_LE(s.first, s.last);
    if (i > 0) {
      EXPECT_EQ(s.first, plan.steps[i - 1].last + 1) << plan.describe();
    }
    if (s.engine == PlanEngine::kSpectrum) {
      EXPECT_EQ(s.K, s.last) << "a fill ends its step";
    }
    EXPECT_GE(s.seconds, 0);
  }
  double total = 0;
  for (const PlanStep& s : plan.steps) total += s.seconds;
  EXPECT_NEAR(plan.seconds, total, 1e-12 + 1e-9 * total);
  EXPECT_NEAR(plan.seconds_until(to), plan.seconds, 1e-12 + 1e-9 * total);
}

// A stream of bands 0..40 of spot-6k on the default rules (exact low bands, then fills): the
// planned steps in order, band 0 the volume, every exact band computed without any later band being stored, a
// fill's bands all stored by its first band; values against the exact engine.
TEST(BandPlanner, StreamBandsComeInOrderAsTheirStepsSay) {
  const ModelSource s = source_of("spot-6k.ply");
  CacheOptions options;
  std::vector<int> computed;
  options.on_compute = [&](const ModelKey&, int b) { computed.push_back(b); };
  CoefficientCache cache(options);
  const int top = 40;
  auto plan = cache.plan(s, 0, top);
  ASSERT_TRUE(plan) << plan.error().message;
  expect_covers(*plan, 0, top);
  EXPECT_EQ(plan->steps.front().engine, PlanEngine::kVolume);
  bool has_fill = false, has_exact = false;
  for (const PlanStep& step : plan->steps) {
    has_fill |= step.engine == PlanEngine::kSpectrum;
    has_exact |= step.engine == PlanEngine::kExact;
  }
  ASSERT_TRUE(has_fill && has_exact) << plan->describe();
  std::printf("[ spot-6k ] plan 0..%d: %s\n", top, plan->describe().c_str());

  const ModelKey key = model_key(s);
  const ExactFrameEngine exact(*s.mesh, s.frame, top);
  const double volume_fraction = exact.coefficients(band_wavenumbers(0))[0].real();  // V/L³
  for (int b = 0; b <= top; ++b) {
    const PlanStep* step = plan->step_for(b);
    ASSERT_NE(step, nullptr);
    // Before band b: nothing above the end of b's own step is stored (no band waited for later work).
    for (int later = step->last + 1; later <= top; ++later) {
      EXPECT_EQ(cache.find(key, later), nullptr) << "band " << later << " exists before band " << b;
    }
    BandOrigin origin = BandOrigin::kComputed;
    auto r = cache.band(s, b, &origin, step);
    ASSERT_TRUE(r) << r.error().message;
    if (step->engine == PlanEngine::kSpectrum) {
      EXPECT_EQ(origin, b == step->first ? BandOrigin::kComputed : BandOrigin::kMemory) << b;
      for (int inside = b; inside <= step->last; ++inside) EXPECT_NE(cache.find(key, inside), nullptr);
      const auto want = exact.coefficients(band_wavenumbers(b));
      for (std::size_t i = 0; i < want.size(); ++i) {
        EXPECT_LE(std::abs((*r)->values[i] - want[i]), options.planner.spectrum_tolerance * volume_fraction) << b;
      }
    } else {
      EXPECT_EQ(origin, BandOrigin::kComputed) << b;
      EXPECT_EQ((*r)->values, exact.coefficients(band_wavenumbers(b))) << "exact steps are the exact engine, bit for bit";
    }
  }
  // One computation per exact band and one per fill (its first band).
  std::size_t expected = 0;
  for (const PlanStep& step : plan->steps) {
    expected += step.engine == PlanEngine::kSpectrum ? 1 : static_cast<std::size_t>(step.last - step.first + 1);
  }
  EXPECT_EQ(computed.size(), expected);
  for (std::size_t i = 1; i < computed.size(); ++i) EXPECT_LT(computed[i - 1], computed[i]);
  // Prepared once: one exact engine for the whole stream.
  EXPECT_EQ(cache.planner().stats().engines_built, 1u);
  // Planned again, the stored bands are stored steps that cost nothing.
  auto again = cache.plan(s, 0, top);
  ASSERT_TRUE(again);
  ASSERT_EQ(again->steps.size(), 1u) << again->describe();
  EXPECT_EQ(again->steps[0].engine, PlanEngine::kStored);
  EXPECT_EQ(again->seconds, 0);
}

// The volume step: band 0 without building an engine, equal to the exact engine's band 0.
TEST(BandPlanner, BandZeroIsTheVolumeWithoutAnEngine) {
  const ModelSource s = source_of("knight-1k.ply");
  CoefficientCache cache(CacheOptions{});
  auto r = cache.band(s, 0);
  ASSERT_TRUE(r);
  EXPECT_EQ(cache.planner().stats().engines_built, 0u);
  EXPECT_EQ(cache.planner().stats().volume_bands, 1u);
  const ExactFrameEngine exact(*s.mesh, s.frame, 0);
  EXPECT_EQ((*r)->values, exact.coefficients(band_wavenumbers(0)));
  EXPECT_GT((*r)->values[0].real(), 0);
}

// Without fills (tolerance 0) every step is exact; small ranges of a small mesh never fill.
TEST(BandPlanner, NoFillsWhenOffOrWhenTheyDoNotPay) {
  const ModelSource s = source_of("spot-6k.ply");
  CacheOptions off;
  off.planner.spectrum_tolerance = 0;
  CoefficientCache cache(off);
  auto plan = cache.plan(s, 0, 40);
  ASSERT_TRUE(plan);
  expect_covers(*plan, 0, 40);
  for (const PlanStep& step : plan->steps) EXPECT_NE(step.engine, PlanEngine::kSpectrum);
  CoefficientCache on(CacheOptions{});
  auto few = on.plan(s, 0, 3);
  ASSERT_TRUE(few);
  for (const PlanStep& step : few->steps) EXPECT_NE(step.engine, PlanEngine::kSpectrum) << few->describe();
}

// The default latency rule: bands before the first fill are exact, and a fill's band waits at
// most fill_latency × (the plan's time before it + its own exact time).
TEST(BandPlanner, FillsWaitWithinTheLatencyRule) {
  const ModelSource s = source_of("spot-6k.ply");
  CoefficientCache cache(CacheOptions{});
  auto plan = cache.plan(s, 0, 48);
  ASSERT_TRUE(plan);
  expect_covers(*plan, 0, 48);
  const CostModel cost = cache.planner().cost_model();
  const double latency = cache.planner().options().fill_latency;
  double t = 0;
  for (const PlanStep& step : plan->steps) {
    if (step.engine == PlanEngine::kSpectrum) {
      const double own = cost.exact_band_seconds(plan->triangles, step.first, tbb::this_task_arena::max_concurrency());
      EXPECT_LE(step.seconds, latency * (t + own) * (1 + 1e-9) + 0.05) << plan->describe();
    }
    t += step.seconds;
  }
  std::printf("[ spot-6k ] default plan 0..48: %s\n", plan->describe().c_str());
}

// Selections go through the same plans; a nearby selection's bands are derived from a stored
// base and equal a fresh computation to rounding.
TEST(BandPlanner, NearbySelectionIsDerivedFromAStoredBase) {
  const ModelSource first = source_of("spot-6k.ply", Selection::range(0, 3000));
  const ModelSource next = source_of("spot-6k.ply", Selection::range(300, 3300));
  CacheOptions options;
  options.planner.spectrum_tolerance = 0;  // exact throughout, so the comparison is at rounding level
  CoefficientCache cache(options);
  ASSERT_TRUE(cache.bands(first, 0, 8));
  auto plan = cache.plan(next, 0, 8);
  ASSERT_TRUE(plan);
  expect_covers(*plan, 0, 8);
  ASSERT_EQ(plan->steps.back().engine, PlanEngine::kDerived) << plan->describe();
  auto derived = cache.bands(next, 0, 8);
  ASSERT_TRUE(derived);
  EXPECT_EQ(cache.stats().derived_bands, 8u);  // bands 1..8 (band 0 is the volume)
  CoefficientCache fresh(options);
  auto direct = fresh.bands(next, 0, 8);
  ASSERT_TRUE(direct);
  const double c0 = (*direct)[0]->values[0].real();
  for (int b = 0; b <= 8; ++b) {
    const auto& d = (*derived)[static_cast<std::size_t>(b)]->values;
    const auto& e = (*direct)[static_cast<std::size_t>(b)]->values;
    for (std::size_t i = 0; i < e.size(); ++i) EXPECT_LE(std::abs(d[i] - e[i]), 1e-12 * c0) << b;
  }
}

// A selection's bands from a fill: its closed surface (cone triangles over the boundary) through
// the spectrum engine, within the tolerance of the fan of its triangles.
TEST(BandPlanner, SelectionsAreFilledFromTheirClosedSurface) {
  for (const char* name : {"spot-6k.ply", "plate-holes-1k.ply"}) {
    SCOPED_TRACE(name);
    const TriangleMesh whole = test::reference_mesh(name);
    const BoundingBox box = bounding_box(whole);
    const ModelSource s = source_of(
        name, Selection::box(box.min, {0.5 * (box.min.x + box.max.x), box.max.y, box.max.z}));
    ASSERT_NE(s.triangles, nullptr);
    CacheOptions options;
    options.planner.fill_latency = 1e9;
    options.planner.min_fill_seconds = 0;
    options.planner.fill_margin = 0;  // any fill "pays": the test is about its values
    CoefficientCache cache(options);
    auto plan = cache.plan(s, 0, 24);
    ASSERT_TRUE(plan);
    ASSERT_EQ(plan->steps.back().engine, PlanEngine::kSpectrum) << plan->describe();
    auto bands = cache.bands(s, 0, 24);
    ASSERT_TRUE(bands) << bands.error().message;
    EXPECT_GE(cache.stats().spectrum_fills, 1u);
    const ExactTransform fan(*s.mesh, *s.triangles, s.frame.centre());
    const double c0 = std::abs(fourier_coefficients(fan, s.frame, band_wavenumbers(0))[0]);
    double worst = 0;
    for (int b : {1, 2, 5, 12, 24}) {
      const auto want = fourier_coefficients(fan, s.frame, band_wavenumbers(b));
      const auto& got = (*bands)[static_cast<std::size_t>(b)]->values;
      for (std::size_t i = 0; i < want.size(); ++i) worst = std::max(worst, std::abs(got[i] - want[i]) / c0);
    }
    EXPECT_LE(worst, options.planner.spectrum_tolerance);
    std::printf("[ %s ] half selection, bands 0..24 by fill: max |c - c_fan| = %.2e V_sel/L^3\n", name, worst);
  }
}

// Calibration measures both engines on the running machine: finite positive constants.
TEST(BandPlanner, CalibrationGivesPositiveConstants) {
  BandPlanner planner;
  const CostModel m = planner.calibrate();
  EXPECT_TRUE(m.calibrated);
  for (double v : {m.frame_ns_per_pair, m.frame_build_ns_per_triangle, m.volume_ns_per_triangle, m.spectrum_scale}) {
    EXPECT_TRUE(std::isfinite(v));
    EXPECT_GT(v, 0);
  }
  EXPECT_TRUE(planner.cost_model().calibrated);
}

// Measurements move the model a quarter of the way (geometrically), clamped against outliers;
// tiny computations are ignored.
TEST(BandPlanner, ObservationsRecalibrateTheCostModel) {
  CostModel m;
  const double nominal = m.frame_ns_per_pair;
  m.observe(PlanEngine::kExact, 0.1, 0.2);
  EXPECT_NEAR(m.frame_ns_per_pair, nominal * std::pow(2.0, 0.25), 1e-12);
  EXPECT_EQ(m.observations, 1u);
  m.observe(PlanEngine::kSpectrum, 0.1, 1000.0);  // clamped to 4x
  EXPECT_NEAR(m.spectrum_scale, std::pow(4.0, 0.25), 1e-12);
  m.observe(PlanEngine::kExact, 1e-5, 1.0);  // below a millisecond: not a measurement of the model
  EXPECT_EQ(m.observations, 2u);
}

// Kept engines are bounded: over prepared_memory_bytes the least recently used model goes (the
// one in use stays), and its bands are still computed right when it comes back.
TEST(BandPlanner, PreparedModelsStayWithinTheirBudget) {
  CacheOptions options;
  options.planner.prepared_memory_bytes = 1;  // room for none: only the newest is kept
  CoefficientCache cache(options);
  const ModelSource a = source_of("knight-1k.ply"), b = source_of("spot-6k.ply");
  ASSERT_TRUE(cache.bands(a, 0, 3));
  EXPECT_EQ(cache.planner().stats().prepared_models, 1u);
  ASSERT_TRUE(cache.bands(b, 0, 3));
  EXPECT_EQ(cache.planner().stats().prepared_models, 1u);
  EXPECT_EQ(cache.planner().stats().engines_built, 2u);
  cache.clear_memory();
  auto again = cache.bands(a, 0, 3);
  ASSERT_TRUE(again);
  EXPECT_EQ(cache.planner().stats().engines_built, 3u) << "rebuilt after eviction";
  const ExactFrameEngine exact(*a.mesh, a.frame, 3);
  EXPECT_EQ((*again)[3]->values, exact.coefficients(band_wavenumbers(3)));
}

// forget(content hash) releases a deleted mesh's prepared surfaces and engines — of the whole
// model and of its selections — and nothing of another mesh's; the mesh itself is then held by
// nobody but its owner. The forgotten mesh is prepared again when it is asked for again.
TEST(BandPlanner, ForgottenModelsReleaseTheirEngines) {
  CoefficientCache cache(CacheOptions{});
  std::optional<ModelSource> a = source_of("knight-1k.ply");
  const ModelSource b = source_of("spot-6k.ply");
  ModelSource a_part = *a;  // a selection of a: the same mesh, its own closed surface and engine
  {
    auto picked = make_model_source(a->mesh, a->frame, Selection::range(0, 500));
    ASSERT_TRUE(picked);
    a_part = std::move(*picked);
  }
  ASSERT_TRUE(cache.bands(*a, 0, 3));
  ASSERT_TRUE(cache.bands(a_part, 0, 3));
  ASSERT_TRUE(cache.bands(b, 0, 3));
  const PlannerStats before = cache.planner().stats();
  EXPECT_EQ(before.prepared_models, 3u);
  const std::weak_ptr<const TriangleMesh> mesh_of_a = a->mesh;
  const std::string hash_of_a = a->content_hash;
  a.reset();
  a_part = b;  // drop the selection's reference to a's mesh too
  EXPECT_FALSE(mesh_of_a.expired()) << "the planner's prepared surfaces still hold it";

  EXPECT_EQ(cache.planner().forget(hash_of_a), 2u);
  EXPECT_TRUE(mesh_of_a.expired()) << "released: no engine, surface or base selection refers to it";
  const PlannerStats after = cache.planner().stats();
  EXPECT_EQ(after.prepared_models, 1u);
  EXPECT_EQ(after.forgotten_models, 2u);
  EXPECT_LT(after.prepared_bytes, before.prepared_bytes);
  EXPECT_EQ(cache.planner().forget(hash_of_a), 0u) << "nothing left to release";

  // The other mesh's engine is untouched: its next band builds nothing.
  ASSERT_TRUE(cache.bands(b, 4, 4));
  EXPECT_EQ(cache.planner().stats().engines_built, after.engines_built);
  // A forgotten mesh asked for again is prepared again and still right.
  const ModelSource again = source_of("knight-1k.ply");
  auto band = cache.band(again, 5);
  ASSERT_TRUE(band);
  EXPECT_EQ(cache.planner().stats().engines_built, after.engines_built + 1);
  const ExactFrameEngine exact(*again.mesh, again.frame, 5);
  EXPECT_EQ((*band)->values, exact.coefficients(band_wavenumbers(5)));
}

// Bad input is a Result, not a crash: out-of-range triangle indices and ranges.
TEST(BandPlanner, BadInputIsAnError) {
  ModelSource s = source_of("knight-1k.ply");
  s.triangles = std::make_shared<const std::vector<std::uint32_t>>(std::vector<std::uint32_t>{0, 1, 999999});
  s.selection_hash = "bad";
  CoefficientCache cache(CacheOptions{});
  auto plan = cache.plan(s, 0, 4);
  ASSERT_FALSE(plan);
  EXPECT_NE(plan.error().message.find("999999"), std::string::npos) << plan.error().message;
  EXPECT_FALSE(cache.band(s, 2));
  EXPECT_FALSE(cache.plan(source_of("knight-1k.ply"), 5, 4));
}

}  // namespace
}  // namespace chihat
