#pragma once
// Service: everything a request handler needs, in one place, with no sockets: the limits and
// policy (tokens, CORS origins), the model catalog, the coefficient cache, the computation
// threads, the metrics and the per-client rate limiter. The network layer (server/net) owns one
// and passes it to handle_request (http_api.hpp) and to its WebSocket sessions.
//
// The core does not log: it reports through the LogSink given at construction (main wires it
// to spdlog), from whichever thread the event happens on.
// Thread safety: every method may be called from any thread.

#include <atomic>
#include <chrono>
#include <cstddef>
#include <functional>
#include <memory>
#include <string>
#include <string_view>
#include <vector>

#include "chihat/store/coefficient_cache.hpp"
#include "chihat/base/result.hpp"
#include "core/catalog.hpp"
#include "core/compute_pool.hpp"
#include "core/final_mesh_cache.hpp"
#include "core/limits.hpp"
#include "core/metrics.hpp"
#include "core/rate_limiter.hpp"

namespace chihat::server {

enum class LogLevel { kDebug, kInfo, kWarn, kError };
using LogSink = std::function<void(LogLevel, std::string_view)>;

// A band computation expected to take longer than this is logged at info level when it starts
// and ends (progress of long computations); shorter ones at debug level.
inline constexpr std::chrono::milliseconds kLongComputation{1000};
struct ServiceOptions {
  ServerLimits limits;
  std::vector<std::string> write_tokens;  // any of them authorizes writes; empty: writing disabled
  std::vector<std::string> cors_origins;  // allowed Origin values; "*" allows every origin
  CacheOptions cache;                      // diagnostics are routed to the log sink when unset
  int workers = 0;                         // computation threads; 0: hardware concurrency
  std::string server_name = "chihat";      // the Server header
  // Bands 0..precompute_bands of every model loaded or uploaded are computed in the background
  // (ComputePool::submit_background: a client's request always goes first); -1: none.
  int precompute_bands = -1;
  std::string web_root;                    // the web viewer's files (http_static.cpp); empty: not served
  // Where PUT, PATCH and DELETE are made durable before they are acknowledged (catalog.hpp);
  // null: memory only (write answers say so).
  std::shared_ptr<CatalogBackend> catalog_backend;
  // The shared store's state for /metrics and /readyz (--redis); unset: none.
  std::function<SharedStoreStatus()> shared_store_status;
};

class Service {
 public:
  Service(ServiceOptions options, LogSink log = {});
  ~Service();
  Service(const Service&) = delete;
  Service& operator=(const Service&) = delete;

  const ServerLimits& limits() const { return options_.limits; }
  const ServiceOptions& options() const { return options_; }
  ModelCatalog& catalog() { return catalog_; }
  CoefficientCache& cache() { return *cache_; }
  ComputePool& pool() { return pool_; }
  Metrics& metrics() { return metrics_; }
  RateLimiter& rate_limiter() { return rate_limiter_; }

  // Ready until draining starts (SIGTERM): /readyz, new streams and uploads depend on it.
  bool ready() const { return !draining_.load(); }
  void begin_draining() { draining_.store(true); }

  // Looser fill tolerances a client may ask for (StreamRequest.tolerance, HTTP tolerance=),
  // relative to V/L³: between this server's own (the planner's spectrum_tolerance, the floor)
  // and kMaxFillTolerance. fill_tolerance maps a request's value to ModelSource::fill_tolerance:
  // 0 or the server's own → 0 (the default key); within the range → itself; else
  // kInvalidArgument naming the range. O(1).
  static constexpr double kMaxFillTolerance = 1e-4;
  Result<double> fill_tolerance(double requested) const;

  // The plan for bands from..to of `source` (a source of `model`): which bands are stored, which
  // are computed exactly, which come from a spectrum fill, with the planner's estimates
  // (band_planner.hpp). Logged (info when it is estimated to take kLongComputation or more).
  // O(T) the first time a source is planned, then O(to − from).
  Result<BandPlan> plan(const Model& model, const ModelSource& source, int from, int to);
  // Band b of `source` (a source of `model`) from the cache, computing it on the calling thread
  // if needed, as `step` of a plan says (nullptr: planned alone): call from a computation thread
  // only. Counts computations and their time in the metrics, advances the model's availability
  // for whole-model bands and logs long work with the cost model's estimate.
  Result<BandPtr> band(const Model& model, const ModelSource& source, int b, const PlanStep* step = nullptr);
  // Band b of `source` if it is stored (memory or cache directory), never computing: nullptr
  // otherwise. Any thread (the store lane). O(band size) on a disk hit.
  BandPtr stored_band(const Model& model, const ModelSource& source, int b);

  // The final mesh of `source` (a source of `model`: the whole model, or its selected triangles
  // with only the vertices they use), Draco-encoded with `position_bits` (0 lossless): a kept
  // encoding (FinalMeshCache, final_mesh_cache_bytes) or encoded on the calling thread — a
  // computation thread only (O(T), ~0.1 s per 100k triangles, docs/server.md). kLimit when the
  // encoding is over max_final_mesh_bytes; the triangle limit is the caller's (StreamProtocol).
  Result<FinalMeshPtr> final_mesh(const Model& model, const ModelSource& source, int position_bits);
  // The kept encoding, or null; never encodes. Any thread (the store lane). O(log entries).
  FinalMeshPtr stored_final_mesh(const ModelSource& source, int position_bits);
  FinalMeshCacheStats final_mesh_stats() const { return final_meshes_.stats(); }

  // Queues the background precomputation of bands 0..precompute_bands of `model` (none when
  // that option is -1). It plans once, then computes one step per background job (a band, or a
  // fill's first band), stopping when the model is replaced or removed or the server drains.
  void precompute(ModelPtr model);

  // True when `authorization` is "Bearer <one of the tokens>" (constant-time comparison).
  bool authorized(std::string_view authorization) const;
  bool writing_enabled() const { return !options_.write_tokens.empty(); }
  // The Access-Control-Allow-Origin value for a request from `origin`; empty when not allowed.
  std::string allowed_origin(std::string_view origin) const;
  // The WebSocket Origin check: true when no allowlist is configured or the origin is on it.
  bool websocket_origin_allowed(std::string_view origin) const;

  // Stream slots: max_streams in all, max_streams_per_address per client address;
  // try_open_stream counts an admitted stream in the metrics, close_stream releases it.
  AddressShares::Admit try_open_stream(std::string_view address);
  void close_stream(std::string_view address);
  // Connection slots: max_connections in all, max_connections_per_address per client address
  // (the network layer takes one per accepted socket and releases it when the socket closes).
  AddressShares& connection_shares() { return connections_; }

  // Hands memory the allocator keeps free back to the system (glibc: malloc_trim; a no-op with
  // other allocators), after a model is deleted. O(heap); tens of ms for a large heap.
  void release_freed_memory() const;
  // After a write replaced or deleted `gone` (the model the id held just before it): when no
  // model of the catalog has its content any more, the band planner releases its prepared
  // engines (BandPlanner::forget; ~160 bytes per triangle). Null: nothing. O(models). A forget
  // missed by a race with another write costs memory until the planner's LRU evicts it; one too
  // many costs a rebuild, never a wrong value.
  void forget_engines_of(const ModelPtr& gone);

  MetricsSnapshot snapshot() const;
  std::string metrics_text() const;
  void log(LogLevel level, std::string_view message) const;

 private:
  CacheOptions cache_options(CacheOptions cache);
  void on_compute(int band) const;
  void mark_available(const Model& model, const ModelSource& source, int b) const;
  struct Precomputation;
  void precompute_step(std::shared_ptr<Precomputation> work);
  void log_plan(const Model& model, const ModelSource& source, int from, int to, const BandPlan& plan) const;

  ServiceOptions options_;
  LogSink log_;
  std::chrono::steady_clock::time_point started_;
  std::atomic<bool> draining_{false};
  Metrics metrics_;
  RateLimiter rate_limiter_;
  AddressShares streams_;
  AddressShares connections_;
  ModelCatalog catalog_;
  std::unique_ptr<CoefficientCache> cache_;
  FinalMeshCache final_meshes_;
  ComputePool pool_;  // last: its threads stop first, while everything they use still exists
};

}  // namespace chihat::server
