#include "core/service.hpp"

#include <algorithm>
#include <cmath>
#include <cctype>
#include <cstdio>
#include <optional>
#include <thread>
#include <utility>
#if defined(__GLIBC__)  // defined by the C library headers above
#include <malloc.h>
#endif

#include "chihat/bands/bands.hpp"
#include "chihat/mesh/draco_codec.hpp"
#include "chihat/mesh/selection.hpp"

namespace chihat::server {

std::string check_limits(const ServerLimits& limits) {
  if (limits.max_band < 0 || limits.max_band > kMaxSupportedBand) {
    return "max_band " + std::to_string(limits.max_band) + " outside 0.." + std::to_string(kMaxSupportedBand);
  }
  if (limits.max_bands_per_http_request < 1) return "max_bands_per_http_request must be at least 1";
  if (limits.max_values_per_http_request < 1) return "max_values_per_http_request must be at least 1";
  if (limits.max_triangles_per_model < 1) return "max_triangles_per_model must be at least 1";
  if (limits.max_streams_per_connection < 1 || limits.max_streams < 1) return "stream limits must be at least 1";
  if (limits.max_connections < 1) return "max_connections must be at least 1";
  if (limits.max_connections_per_address < 1 || limits.max_streams_per_address < 1 ||
      limits.max_queued_computations_per_address < 1) {
    return "per-address limits must be at least 1";
  }
  if (limits.max_client_message_bytes < 64) return "max_client_message_bytes must be at least 64";
  if (limits.send_queue_bytes < 1024) return "send_queue_bytes must be at least 1024";
  if (limits.max_final_mesh_triangles < 1 || limits.max_final_mesh_bytes < 1) {
    return "max_final_mesh_triangles and max_final_mesh_bytes must be at least 1";
  }
  if (!(limits.requests_per_second >= 0) || !(limits.request_burst >= 1)) {
    return "requests_per_second must be >= 0 and request_burst >= 1";
  }
  return {};
}

namespace {

int resolve_workers(int workers) {
  if (workers > 0) return workers;
  const unsigned hw = std::thread::hardware_concurrency();
  return hw == 0 ? 1 : static_cast<int>(hw);
}

}  // namespace

CacheOptions Service::cache_options(CacheOptions cache) {
  if (!cache.diagnostics && log_) {
    cache.diagnostics = [log = log_](std::string_view line) { log(LogLevel::kWarn, "cache: " + std::string(line)); };
  }
  auto chained = std::move(cache.on_compute);
  cache.on_compute = [this, chained = std::move(chained)](const ModelKey& key, int b) {
    on_compute(b);
    if (chained) chained(key, b);
  };
  // 0: oneTBB's shared pool, which ComputePool caps at --workers threads.
  cache.planner.eval.threads = 0;
  return cache;
}

Service::Service(ServiceOptions options, LogSink log)
    : options_(std::move(options)),
      log_(std::move(log)),
      started_(std::chrono::steady_clock::now()),
      rate_limiter_(options_.limits.requests_per_second, options_.limits.request_burst),
      streams_(options_.limits.max_streams, options_.limits.max_streams_per_address),
      connections_(options_.limits.max_connections, options_.limits.max_connections_per_address),
      cache_(std::make_unique<CoefficientCache>(cache_options(options_.cache))),
      final_meshes_(options_.limits.final_mesh_cache_bytes),
      pool_(resolve_workers(options_.workers)) {
  catalog_.set_backend(options_.catalog_backend.get());
}

Service::~Service() {
  pool_.stop();
}

namespace {

// What Service::band is computing on this thread, for the cache's on_compute hook (called on
// the same thread, just before a miss is computed): the hook names the work in the log.
struct ComputeContext {
  const Model* model = nullptr;
  std::size_t triangles = 0;
  const PlanStep* step = nullptr;
  double estimate_seconds = 0;
  bool long_work = false;
};
thread_local const ComputeContext* current_compute = nullptr;

bool is_long(double seconds) { return seconds * 1000 >= static_cast<double>(kLongComputation.count()); }

}  // namespace

void Service::on_compute(int b) const {
  const ComputeContext* context = current_compute;
  if (!context || !context->long_work) return;
  char line[320];
  if (context->step && context->step->engine == PlanEngine::kSpectrum) {
    std::snprintf(line, sizeof line,
                  "model %s band %d: full-spectrum fill of K = %d over %zu triangles (~%.1f s); bands %d..%d "
                  "follow from it at once",
                  context->model->id.c_str(), b, context->step->K, context->triangles, context->estimate_seconds,
                  context->step->first, context->step->last);
  } else {
    std::snprintf(line, sizeof line, "model %s band %d: computing %zu coefficients over %zu triangles (~%.1f s)",
                  context->model->id.c_str(), b, band_size(b), context->triangles, context->estimate_seconds);
  }
  log(LogLevel::kInfo, line);
}

void Service::log_plan(const Model& model, const ModelSource& source, int from, int to, const BandPlan& plan) const {
  char head[160];
  std::snprintf(head, sizeof head, "model %s%s bands %d..%d, %zu triangles: ", model.id.c_str(),
                source.triangles ? " (selection)" : "", from, to, plan.triangles);
  log(is_long(plan.seconds) ? LogLevel::kInfo : LogLevel::kDebug, std::string(head) + "plan " + plan.describe());
}

Result<double> Service::fill_tolerance(double requested) const {
  const double own = cache_->planner().options().spectrum_tolerance;
  if (requested == 0 || requested == own) return 0.0;
  if (!std::isfinite(requested) || requested < own || requested > kMaxFillTolerance || own <= 0) {
    char text[160];
    std::snprintf(text, sizeof text, "tolerance %.3g outside %.3g..%.3g (relative to V/L^3; 0: the server's own)",
                  requested, own, kMaxFillTolerance);
    return make_error(ErrorCode::kInvalidArgument,
                      own <= 0 ? std::string("this server computes every band exactly: no tolerance to choose") : text);
  }
  return requested;
}

Result<BandPlan> Service::plan(const Model& model, const ModelSource& source, int from, int to) {
  Result<BandPlan> plan = [&]() -> Result<BandPlan> {
    try {
      return cache_->plan(source, from, to);
    } catch (const std::exception& e) {
      return make_error(ErrorCode::kInternal, std::string("band plan failed: ") + e.what());
    }
  }();
  if (plan) log_plan(model, source, from, to, *plan);
  return plan;
}

Result<BandPtr> Service::band(const Model& model, const ModelSource& source, int b, const PlanStep* step) {
  ComputeContext context;
  context.model = &model;
  context.triangles = source.triangles ? source.triangles->size() : model.stats.triangles;
  context.step = step && b >= step->first && b <= step->last ? step : nullptr;
  if (context.step && context.step->engine == PlanEngine::kSpectrum) {
    context.estimate_seconds = context.step->seconds;
  } else {
    context.estimate_seconds = cache_->planner().cost_model().exact_band_seconds(context.triangles, b, pool_.workers());
  }
  context.long_work = is_long(context.estimate_seconds);
  const auto start = std::chrono::steady_clock::now();
  BandOrigin origin = BandOrigin::kMemory;
  Result<BandPtr> result = [&]() -> Result<BandPtr> {
    struct Scope {
      explicit Scope(const ComputeContext* c) { current_compute = c; }
      ~Scope() { current_compute = nullptr; }
    } scope(&context);
    try {
      return cache_->band(source, b, &origin, context.step);
    } catch (const std::exception& e) {
      return make_error(ErrorCode::kInternal, std::string("band computation failed: ") + e.what());
    }
  }();
  const auto elapsed = std::chrono::steady_clock::now() - start;
  if (!result) return result;
  if (origin == BandOrigin::kComputed) {
    metrics_.bands_computed.fetch_add(1);
    metrics_.compute_nanoseconds.fetch_add(
        static_cast<std::uint64_t>(std::chrono::duration_cast<std::chrono::nanoseconds>(elapsed).count()));
    char line[320];
    const char* how = context.step ? plan_engine_name(context.step->engine) : (b == 0 ? "volume" : "exact");
    std::snprintf(line, sizeof line, "model %s%s band %d: computed %zu coefficients in %.3f s (%s, estimated %.3f s)",
                  model.id.c_str(), source.triangles ? " (selection)" : "", b, band_size(b),
                  std::chrono::duration<double>(elapsed).count(), how, context.estimate_seconds);
    log(context.long_work ? LogLevel::kInfo : LogLevel::kDebug, line);
  }
  mark_available(model, source, b);
  return result;
}

BandPtr Service::stored_band(const Model& model, const ModelSource& source, int b) {
  BandPtr stored = cache_->find(model_key(source), b);
  if (stored) mark_available(model, source, b);
  return stored;
}

namespace {

FinalMeshKey final_mesh_key(const ModelSource& source, int position_bits) {
  return {source.content_hash, source.selection_hash, position_bits};
}

}  // namespace

Result<FinalMeshPtr> Service::final_mesh(const Model& model, const ModelSource& source, int position_bits) {
  auto encoded = final_meshes_.get(final_mesh_key(source, position_bits), [&]() -> Result<FinalMeshPtr> {
    const auto start = std::chrono::steady_clock::now();
    // A selection's final mesh is its own triangles, not the closed surface its bands come from.
    const TriangleMesh selected = source.triangles ? selected_triangles(*source.mesh, *source.triangles) : TriangleMesh{};
    const TriangleMesh& mesh = source.triangles ? selected : *source.mesh;
    // Exact or an error: Draco would change the triangles around vertices that share a position.
    if (position_bits == 0) {
      if (const std::size_t shared = shared_positions(mesh); shared > 0) {
        return make_error(ErrorCode::kInvalidMesh,
                          "final mesh of model '" + model.id + "': " + std::to_string(shared) +
                              " vertices share their position with another, which Draco cannot keep exactly; "
                              "ask for quantized positions (final_mesh_position_bits 1..30)");
      }
    }
    DracoCounts counts;
    auto draco = encode_draco(mesh, {.position_bits = position_bits}, &counts);
    if (!draco) return draco.error();
    const auto elapsed = std::chrono::steady_clock::now() - start;
    metrics_.final_mesh_encodes.fetch_add(1);
    metrics_.final_mesh_encode_nanoseconds.fetch_add(
        static_cast<std::uint64_t>(std::chrono::duration_cast<std::chrono::nanoseconds>(elapsed).count()));
    char line[256];
    std::snprintf(line, sizeof line, "final mesh of %s%s: %zu triangles, %s, %zu Draco bytes in %.1f ms",
                  model.id.c_str(), source.triangles ? " (selection)" : "", mesh.triangles.size(),
                  position_bits == 0 ? "lossless" : (std::to_string(position_bits) + " bits").c_str(), draco->size(),
                  std::chrono::duration<double>(elapsed).count() * 1000);
    log(LogLevel::kDebug, line);
    auto out = std::make_shared<wire::EncodedFinalMesh>();
    out->draco = std::move(*draco);
    out->vertices = counts.vertices;  // what the client decodes (Edgebreaker may split vertices)
    out->triangles = counts.triangles;
    out->position_bits = position_bits;
    return FinalMeshPtr(std::move(out));
  });
  if (!encoded) return encoded.error();
  const std::size_t limit = options_.limits.max_final_mesh_bytes;
  if ((*encoded)->draco.size() > limit) {
    return make_error(ErrorCode::kLimit, "final mesh of model '" + model.id + "': " +
                                             std::to_string((*encoded)->draco.size()) + " Draco bytes (" +
                                             std::to_string((*encoded)->triangles) +
                                             " triangles) over this server's max_final_mesh_bytes " +
                                             std::to_string(limit));
  }
  return encoded;
}

FinalMeshPtr Service::stored_final_mesh(const ModelSource& source, int position_bits) {
  FinalMeshPtr kept = final_meshes_.find(final_mesh_key(source, position_bits));
  return kept && kept->draco.size() <= options_.limits.max_final_mesh_bytes ? kept : nullptr;
}

void Service::mark_available(const Model& model, const ModelSource& source, int b) const {
  // Availability is about the model's current content: a source of a replaced model's old
  // content shares no key with it, and selections are not counted.
  if (!source.triangles && source.content_hash == model.source.content_hash) model.availability->mark(b);
}

struct Service::Precomputation {
  ModelPtr model;
  int next = 0;
  int last = 0;
  std::optional<BandPlan> plan;
  std::chrono::steady_clock::time_point started;
};

void Service::precompute(ModelPtr model) {
  if (options_.precompute_bands < 0 || !model) return;
  auto work = std::make_shared<Precomputation>();
  work->model = std::move(model);
  work->last = std::min(options_.precompute_bands, options_.limits.max_band);
  work->started = std::chrono::steady_clock::now();
  metrics_.precompute_models_pending.fetch_add(1);
  if (!pool_.submit_background([this, work] { precompute_step(work); })) metrics_.precompute_models_pending.fetch_sub(1);
}

void Service::precompute_step(std::shared_ptr<Precomputation> work) {
  const Model& model = *work->model;
  auto done = [&](const char* why) {
    metrics_.precompute_models_pending.fetch_sub(1);
    char line[200];
    std::snprintf(line, sizeof line, "model %s: precomputation of bands 0..%d %s after %.3f s", model.id.c_str(),
                  work->last, why,
                  std::chrono::duration<double>(std::chrono::steady_clock::now() - work->started).count());
    log(LogLevel::kInfo, line);
  };
  // A model replaced, edited or removed since: its new content has a precomputation of its own.
  if (!ready() || catalog_.find(model.id) != work->model) return done("stopped");
  if (!work->plan) {
    auto plan = this->plan(model, model.source, 0, work->last);
    if (!plan) {
      log(LogLevel::kWarn, "model " + model.id + ": precomputation not planned: " + plan.error().message);
      return done("failed");
    }
    work->plan.emplace(std::move(*plan));
  }
  auto band = this->band(model, model.source, work->next, work->plan->step_for(work->next));
  if (!band) {
    log(LogLevel::kWarn, "model " + model.id + ": precomputation of band " + std::to_string(work->next) +
                             " failed: " + band.error().message);
    return done("failed");
  }
  metrics_.precomputed_bands.fetch_add(1);
  if (++work->next > work->last) return done("finished");
  // One step per job: a client's job queued meanwhile runs before the next step.
  if (!pool_.submit_background([this, work] { precompute_step(work); })) done("stopped");
}

bool Service::authorized(std::string_view authorization) const {
  // The scheme is case-insensitive (RFC 9110 §11.1): "bearer" and "BEARER" are "Bearer".
  constexpr std::string_view kScheme = "bearer ";
  if (authorization.size() <= kScheme.size()) return false;
  for (std::size_t i = 0; i < kScheme.size(); ++i) {
    if (std::tolower(static_cast<unsigned char>(authorization[i])) != kScheme[i]) return false;
  }
  const std::string_view presented = authorization.substr(kScheme.size());
  bool match = false;
  for (const std::string& token : options_.write_tokens) {
    // Constant time in the presented bytes: no early exit on the first difference.
    unsigned diff = static_cast<unsigned>(token.size() ^ presented.size());
    for (std::size_t i = 0; i < presented.size(); ++i) {
      const char expected = i < token.size() ? token[i] : '\0';
      diff |= static_cast<unsigned char>(expected ^ presented[i]);
    }
    match |= (diff == 0 && !token.empty());
  }
  return match;
}

std::string Service::allowed_origin(std::string_view origin) const {
  if (origin.empty()) return {};
  for (const std::string& allowed : options_.cors_origins) {
    if (allowed == "*") return "*";
    if (allowed == origin) return std::string(origin);
  }
  return {};
}

bool Service::websocket_origin_allowed(std::string_view origin) const {
  if (options_.cors_origins.empty() || origin.empty()) return true;
  return !allowed_origin(origin).empty();
}

AddressShares::Admit Service::try_open_stream(std::string_view address) {
  const AddressShares::Admit admit = streams_.try_acquire(address);
  if (admit != AddressShares::Admit::kYes) return admit;
  metrics_.streams_total.fetch_add(1);
  metrics_.streams_open.fetch_add(1);
  return admit;
}

void Service::close_stream(std::string_view address) {
  streams_.release(address);
  metrics_.streams_open.fetch_sub(1);
}

void Service::forget_engines_of(const ModelPtr& gone) {
  if (!gone) return;
  // Another id may hold the same mesh (an upload of the same file): its engines stay.
  for (const ModelPtr& model : catalog().list()) {
    if (model->source.content_hash == gone->source.content_hash) return;
  }
  cache().planner().forget(gone->source.content_hash);
}

void Service::release_freed_memory() const {
#if defined(__GLIBC__)
  malloc_trim(0);
#endif
}

MetricsSnapshot Service::snapshot() const {
  MetricsSnapshot s;
  s.cache = cache_->stats();
  s.final_meshes = final_meshes_.stats();
  s.models = catalog_.size();
  s.compute_queued = pool_.queued();
  s.compute_running = pool_.running();
  s.compute_background_queued = pool_.background_queued();
  s.compute_cancelled = pool_.cancelled_jobs();
  s.planner = cache_->planner().stats();
  s.compute_workers = pool_.workers();
  s.ready = ready();
  if (options_.shared_store_status) s.shared_store = options_.shared_store_status();
  s.uptime_seconds = std::chrono::duration<double>(std::chrono::steady_clock::now() - started_).count();
  return s;
}

std::string Service::metrics_text() const { return render_metrics(metrics_, snapshot(), options_.limits); }

void Service::log(LogLevel level, std::string_view message) const {
  if (log_) log_(level, message);
}

}  // namespace chihat::server
