#pragma once
// Metrics: the server's counters and gauges, and their Prometheus text exposition (format
// 0.0.4, served on GET /metrics). Names carry the chihat_ prefix, base units and the _total
// suffix for counters; no label has more than a handful of values (no client ids, no model
// ids), so the series count stays fixed.
// Thread safety: counters are atomics; the status-code table has its own mutex.
// Complexity: O(1) per update; render is O(number of series).

#include <atomic>
#include <cstddef>
#include <cstdint>
#include <map>
#include <mutex>
#include <string>

#include "chihat/store/coefficient_cache.hpp"
#include "core/final_mesh_cache.hpp"
#include "core/limits.hpp"

namespace chihat::server {

struct Metrics {
  std::atomic<std::uint64_t> http_response_bytes{0};      // header + body
  std::atomic<std::uint64_t> rate_limited{0};             // requests and stream opens refused
  std::atomic<std::uint64_t> connections_total{0};
  std::atomic<std::int64_t> connections_open{0};
  std::atomic<std::uint64_t> connections_refused{0};      // over max_connections or the address's share
  std::atomic<std::uint64_t> connections_refused_address{0};  // over max_connections_per_address
  std::atomic<std::uint64_t> http_abandoned{0};           // client gone before its answer was ready
  std::atomic<std::uint64_t> http_store_answers{0};       // answered on the store lane, no computation
  std::atomic<std::uint64_t> http_compute_refused{0};     // over max_queued_computations_per_address
  std::atomic<std::uint64_t> websocket_sessions_total{0};
  std::atomic<std::int64_t> websocket_sessions_open{0};
  std::atomic<std::uint64_t> websocket_sent_bytes{0};     // whole frames' messages
  std::atomic<std::uint64_t> websocket_messages_received{0};
  std::atomic<std::uint64_t> websocket_protocol_errors{0};
  std::atomic<std::uint64_t> clients_dropped{0};          // stuck or over the send queue cap
  std::atomic<std::uint64_t> streams_total{0};
  std::atomic<std::int64_t> streams_open{0};
  std::atomic<std::uint64_t> streams_refused{0};          // invalid or over a limit
  std::atomic<std::uint64_t> streams_cancelled{0};
  std::atomic<std::uint64_t> bands_sent{0};               // WebSocket Band messages
  std::atomic<std::uint64_t> band_payload_bytes{0};
  std::atomic<std::uint64_t> final_meshes_sent{0};        // WebSocket FinalMesh messages
  std::atomic<std::uint64_t> final_mesh_bytes{0};         // their Draco bytes
  std::atomic<std::uint64_t> final_mesh_encodes{0};       // Draco encodings run (not kept ones)
  std::atomic<std::uint64_t> final_mesh_encode_nanoseconds{0};
  std::atomic<std::uint64_t> http_bands_served{0};
  std::atomic<std::uint64_t> compute_nanoseconds{0};      // wall time of bands computed here
  std::atomic<std::uint64_t> bands_computed{0};
  std::atomic<std::uint64_t> uploads{0};
  std::atomic<std::uint64_t> edits{0};
  std::atomic<std::uint64_t> deletes{0};
  std::atomic<std::uint64_t> precomputed_bands{0};        // bands the background precomputation went through
  std::atomic<std::int64_t> precompute_models_pending{0}; // models whose precomputation is queued or running

  void count_request(int status);
  std::map<int, std::uint64_t> requests_by_status() const;

 private:
  mutable std::mutex status_mutex_;
  std::map<int, std::uint64_t> requests_by_status_;
};

// The shared store of replicas (--redis, server/store/), when there is one.
struct SharedStoreStatus {
  bool configured = false;
  bool up = false;
  std::uint64_t errors = 0;           // commands that could not reach it
  std::uint64_t catalog_changes = 0;  // catalog changes applied from other replicas
  std::string endpoint;               // for /readyz
};

// What render_metrics needs besides the counters: point-in-time values owned by others.
struct MetricsSnapshot {
  SharedStoreStatus shared_store;
  CacheStats cache;
  FinalMeshCacheStats final_meshes;
  std::size_t models = 0;
  std::size_t compute_queued = 0;
  std::size_t compute_running = 0;
  std::size_t compute_background_queued = 0;
  std::uint64_t compute_cancelled = 0;  // queued jobs dropped because their requester left
  int compute_workers = 0;
  PlannerStats planner;
  bool ready = false;
  double uptime_seconds = 0;
};

std::string render_metrics(const Metrics& metrics, const MetricsSnapshot& snapshot, const ServerLimits& limits);

}  // namespace chihat::server
