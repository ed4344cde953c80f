#include "core/metrics.hpp"

#include <cstdio>

namespace chihat::server {

void Metrics::count_request(int status) {
  std::lock_guard lock(status_mutex_);
  ++requests_by_status_[status];
}

std::map<int, std::uint64_t> Metrics::requests_by_status() const {
  std::lock_guard lock(status_mutex_);
  return requests_by_status_;
}

namespace {

class Exposition {
 public:
  void family(const char* name, const char* type, const char* help) {
    out_ += "# HELP ";
    out_ += name;
    out_ += ' ';
    out_ += help;
    out_ += "\n# TYPE ";
    out_ += name;
    out_ += ' ';
    out_ += type;
    out_ += '\n';
  }
  void sample(const char* name, double value, const char* labels = nullptr) {
    char number[64];
    // %.17g keeps integers below 2^53 exact and doubles round-tripping.
    std::snprintf(number, sizeof number, "%.17g", value);
    out_ += name;
    if (labels) out_ += labels;
    out_ += ' ';
    out_ += number;
    out_ += '\n';
  }
  void one(const char* name, const char* type, const char* help, double value) {
    family(name, type, help);
    sample(name, value);
  }
  std::string take() { return std::move(out_); }

 private:
  std::string out_;
};

constexpr const char* kCounter = "counter";
constexpr const char* kGauge = "gauge";

// One unlabelled series: its family's metadata and its value at render time. Every value is
// written as a double (%.17g), so the constructor takes counters, gauges and limits of any
// arithmetic type and converts them once, here, as the per-metric calls did before.
struct Series {
  template <class Number>
  Series(const char* series_name, const char* series_type, const char* series_help, Number series_value)
      : name(series_name), type(series_type), help(series_help), value(static_cast<double>(series_value)) {}
  const char* name;
  const char* type;
  const char* help;
  double value;
};

}  // namespace

std::string render_metrics(const Metrics& m, const MetricsSnapshot& s, const ServerLimits& limits) {
  Exposition e;
  e.family("chihat_http_requests_total", "counter", "HTTP requests answered, by status code.");
  for (const auto& [status, count] : m.requests_by_status()) {
    const std::string labels = "{code=\"" + std::to_string(status) + "\"}";
    e.sample("chihat_http_requests_total", static_cast<double>(count), labels.c_str());
  }
  // One row per unlabelled series, in exposition order (the order is part of the output).
  const Series series[] = {
      {"chihat_http_response_bytes_total", kCounter, "Bytes of HTTP responses, headers included.",
       m.http_response_bytes.load()},
      {"chihat_http_bands_served_total", kCounter, "Bands returned by GET /v1/models/{id}/bands.",
       m.http_bands_served.load()},
      {"chihat_rate_limited_total", kCounter, "Requests and stream opens refused by the per-client rate limit.",
       m.rate_limited.load()},
      {"chihat_connections_total", kCounter, "TCP connections accepted.", m.connections_total.load()},
      {"chihat_connections_open", kGauge, "TCP connections open (HTTP and WebSocket).", m.connections_open.load()},
      {"chihat_connections_refused_total", kCounter, "Connections closed at once for exceeding max_connections.",
       m.connections_refused.load()},
      {"chihat_connections_refused_address_total", kCounter,
       "Connections refused for exceeding max_connections_per_address.", m.connections_refused_address.load()},
      {"chihat_http_abandoned_total", kCounter, "HTTP requests whose client closed before the answer was ready.",
       m.http_abandoned.load()},
      {"chihat_http_store_answers_total", kCounter,
       "HTTP requests answered on the store lane (stored bands, a 304 or a refusal), without a computation thread.",
       m.http_store_answers.load()},
      {"chihat_http_compute_refused_total", kCounter,
       "HTTP requests refused for exceeding max_queued_computations_per_address.", m.http_compute_refused.load()},
      {"chihat_websocket_sessions_total", kCounter, "WebSocket sessions accepted.", m.websocket_sessions_total.load()},
      {"chihat_websocket_sessions_open", kGauge, "WebSocket sessions open.", m.websocket_sessions_open.load()},
      {"chihat_websocket_sent_bytes_total", kCounter, "Bytes of ServerMessages written to WebSockets.",
       m.websocket_sent_bytes.load()},
      {"chihat_websocket_messages_received_total", kCounter, "ClientMessages received.",
       m.websocket_messages_received.load()},
      {"chihat_websocket_protocol_errors_total", kCounter, "Frames that were not a valid ClientMessage.",
       m.websocket_protocol_errors.load()},
      {"chihat_clients_dropped_total", kCounter, "WebSocket clients dropped as stuck (send stall or queue cap).",
       m.clients_dropped.load()},
      {"chihat_streams_total", kCounter, "Band streams opened.", m.streams_total.load()},
      {"chihat_streams_open", kGauge, "Band streams open.", m.streams_open.load()},
      {"chihat_streams_refused_total", kCounter, "Stream requests refused (invalid or over a limit).",
       m.streams_refused.load()},
      {"chihat_streams_cancelled_total", kCounter, "Streams ended by CancelStream.", m.streams_cancelled.load()},
      {"chihat_bands_sent_total", kCounter, "Band messages queued to WebSocket clients.", m.bands_sent.load()},
      {"chihat_band_payload_bytes_total", kCounter, "Payload bytes of Band messages sent.",
       m.band_payload_bytes.load()},
      {"chihat_final_meshes_sent_total", kCounter, "FinalMesh messages queued to WebSocket clients.",
       m.final_meshes_sent.load()},
      {"chihat_final_mesh_bytes_total", kCounter, "Draco bytes of FinalMesh messages sent.", m.final_mesh_bytes.load()},
      {"chihat_final_mesh_encodes_total", kCounter, "Final meshes Draco-encoded (not served from memory).",
       m.final_mesh_encodes.load()},
      {"chihat_final_mesh_encode_seconds_total", kCounter, "Wall-clock seconds spent encoding final meshes.",
       static_cast<double>(m.final_mesh_encode_nanoseconds.load()) * 1e-9},
      {"chihat_final_mesh_cache_hits_total", kCounter, "Final meshes served from the kept encodings.",
       s.final_meshes.hits},
      {"chihat_final_mesh_cache_bytes", kGauge, "Draco bytes of the kept final-mesh encodings.", s.final_meshes.bytes},
      {"chihat_compute_seconds_total", kCounter, "Wall-clock seconds spent computing bands.",
       static_cast<double>(m.compute_nanoseconds.load()) * 1e-9},
      {"chihat_bands_computed_total", kCounter, "Bands computed by this server (cache misses).",
       m.bands_computed.load()},
      {"chihat_compute_queue_length", kGauge, "Jobs waiting for a computation thread.", s.compute_queued},
      {"chihat_compute_running", kGauge, "Jobs running on computation threads.", s.compute_running},
      {"chihat_compute_cancelled_total", kCounter, "Queued jobs dropped unrun because their requester left.",
       s.compute_cancelled},
      {"chihat_precompute_queue_length", kGauge, "Background precomputation steps waiting (--precompute-bands).",
       s.compute_background_queued},
      {"chihat_precompute_models_pending", kGauge, "Models whose precomputation is queued or running.",
       m.precompute_models_pending.load()},
      {"chihat_precompute_bands_total", kCounter, "Bands the background precomputation went through.",
       m.precomputed_bands.load()},
      {"chihat_planner_spectrum_fills_total", kCounter, "Full-spectrum fills run by the band planner.",
       s.planner.spectrum_fills},
      {"chihat_planner_exact_bands_total", kCounter, "Bands computed by the exact frame engine.", s.planner.exact_bands},
      {"chihat_planner_engines_built_total", kCounter, "Exact engines prepared (once per model or selection kept).",
       s.planner.engines_built},
      {"chihat_planner_prepared_bytes", kGauge, "Bytes of the kept surfaces and engines.", s.planner.prepared_bytes},
      {"chihat_planner_prepared_models", kGauge, "Models and selections whose surfaces and engines are kept.",
       s.planner.prepared_models},
      {"chihat_planner_forgotten_models_total", kCounter,
       "Prepared models released because their model was deleted or replaced.", s.planner.forgotten_models},
      {"chihat_compute_workers", kGauge, "Computation threads.", s.compute_workers},
      {"chihat_cache_memory_hits_total", kCounter, "Band look-ups served from memory.", s.cache.memory_hits},
      {"chihat_cache_disk_hits_total", kCounter, "Band look-ups served from the cache directory.", s.cache.disk_hits},
      {"chihat_cache_misses_total", kCounter, "Band look-ups that computed the band.", s.cache.computed_bands},
      {"chihat_cache_shared_waits_total", kCounter, "Look-ups that waited for a concurrent computation.",
       s.cache.shared_waits},
      {"chihat_cache_computed_coefficients_total", kCounter, "Coefficients computed.", s.cache.computed_coefficients},
      {"chihat_cache_derived_bands_total", kCounter, "Selection bands derived from a nearby selection's.",
       s.cache.derived_bands},
      {"chihat_cache_memory_bytes", kGauge, "Bytes held by the in-memory cache.", s.cache.memory_bytes},
      {"chihat_cache_memory_entries", kGauge, "Bands held in memory.", s.cache.memory_entries},
      {"chihat_cache_memory_evictions_total", kCounter, "Bands evicted from memory.", s.cache.memory_evictions},
      {"chihat_cache_disk_bytes", kGauge, "Bytes in the cache directory.", s.cache.disk_bytes},
      {"chihat_cache_disk_files", kGauge, "Band files in the cache directory.", s.cache.disk_files},
      {"chihat_cache_disk_writes_total", kCounter, "Band files written.", s.cache.disk_writes},
      {"chihat_cache_disk_write_failures_total", kCounter, "Band files that could not be written.",
       s.cache.disk_write_failures},
      {"chihat_cache_disk_write_failing", kGauge,
       "1 while band files cannot be written (disk full or failing; serving from memory), else 0.",
       s.cache.disk_write_failing ? 1 : 0},
      {"chihat_cache_corrupt_files_total", kCounter, "Damaged cache files found and deleted.", s.cache.corrupt_files},
      {"chihat_cache_shared_hits_total", kCounter, "Band look-ups served from the shared store (--redis).",
       s.cache.shared_hits},
      {"chihat_cache_shared_writes_total", kCounter, "Bands saved to the shared store.", s.cache.shared_writes},
      {"chihat_cache_shared_lease_waits_total", kCounter,
       "Misses that waited for another replica computing the band (its lease).", s.cache.shared_lease_waits},
      {"chihat_cache_shared_damaged_total", kCounter, "Shared store entries refused by the checks.",
       s.cache.shared_damaged},
      {"chihat_shared_store_configured", kGauge, "1 when replicas share a store (--redis).",
       s.shared_store.configured ? 1 : 0},
      {"chihat_shared_store_up", kGauge, "1 while the shared store answers, 0 while it cannot be reached.",
       s.shared_store.up ? 1 : 0},
      {"chihat_shared_store_errors_total", kCounter, "Shared store commands that could not reach it.",
       s.shared_store.errors},
      {"chihat_catalog_changes_applied_total", kCounter, "Catalog changes applied from other replicas.",
       s.shared_store.catalog_changes},
      {"chihat_models", kGauge, "Models in the catalog.", s.models},
      {"chihat_model_uploads_total", kCounter, "Models created or replaced by PUT.", m.uploads.load()},
      {"chihat_model_edits_total", kCounter, "Models edited by PATCH.", m.edits.load()},
      {"chihat_model_deletes_total", kCounter, "Models deleted.", m.deletes.load()},
      {"chihat_ready", kGauge, "1 while the server accepts work, 0 while draining.", s.ready ? 1 : 0},
      {"chihat_uptime_seconds", kGauge, "Seconds since the server started.", s.uptime_seconds},
      {"chihat_limit_max_band", kGauge, "Largest band index served.", limits.max_band},
      {"chihat_limit_max_bands_per_http_request", kGauge, "Most bands in one HTTP request.",
       limits.max_bands_per_http_request},
      {"chihat_limit_max_values_per_http_request", kGauge, "Most coefficients in one HTTP response.",
       limits.max_values_per_http_request},
      {"chihat_limit_max_triangles_per_model", kGauge, "Most triangles in a model.", limits.max_triangles_per_model},
      {"chihat_limit_max_upload_bytes", kGauge, "Largest PUT/PATCH body.", limits.max_upload_bytes},
      {"chihat_limit_max_streams", kGauge, "Most open streams.", limits.max_streams},
      {"chihat_limit_max_streams_per_connection", kGauge, "Most open streams per WebSocket.",
       limits.max_streams_per_connection},
      {"chihat_limit_max_connections", kGauge, "Most open connections.", limits.max_connections},
      {"chihat_limit_max_connections_per_address", kGauge, "Most open connections per client address.",
       limits.max_connections_per_address},
      {"chihat_limit_max_streams_per_address", kGauge, "Most open streams per client address.",
       limits.max_streams_per_address},
      {"chihat_limit_max_queued_computations_per_address", kGauge,
       "Most HTTP computations queued per client address.", limits.max_queued_computations_per_address},
      {"chihat_limit_requests_per_second", kGauge, "Per-client request rate (0: unlimited).",
       limits.requests_per_second},
      {"chihat_limit_send_queue_bytes", kGauge, "Per-connection send queue bound.", limits.send_queue_bytes},
      {"chihat_limit_max_final_mesh_triangles", kGauge, "Most triangles of a final mesh.",
       limits.max_final_mesh_triangles},
      {"chihat_limit_max_final_mesh_bytes", kGauge, "Largest final mesh's Draco bytes.", limits.max_final_mesh_bytes},
  };
  for (const auto& row : series) e.one(row.name, row.type, row.help, row.value);
  return e.take();
}

}  // namespace chihat::server
