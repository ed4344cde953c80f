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

double d(std::uint64_t v) { return static_cast<double>(v); }
double d(std::int64_t v) { return static_cast<double>(v); }

}  // namespace

std::string render_metrics(const Metrics& m, const MetricsSnapshot& s, const ServerLimits& limits) {
  Exposition e;
  e.family("chihat_http_requests_total", "counter", "HTTP requests answered, by status code.");
  for (const auto& [status, count] : m.requests_by_status()) {
    const std::string labels = "{code=\"" + std::to_string(status) + "\"}";
    e.sample("chihat_http_requests_total", d(count), labels.c_str());
  }
  e.one("chihat_http_response_bytes_total", "counter", "Bytes of HTTP responses, headers included.",
        d(m.http_response_bytes.load()));
  e.one("chihat_http_bands_served_total", "counter", "Bands returned by GET /v1/models/{id}/bands.",
        d(m.http_bands_served.load()));
  e.one("chihat_rate_limited_total", "counter", "Requests and stream opens refused by the per-client rate limit.",
        d(m.rate_limited.load()));
  e.one("chihat_connections_total", "counter", "TCP connections accepted.", d(m.connections_total.load()));
  e.one("chihat_connections_open", "gauge", "TCP connections open (HTTP and WebSocket).",
        d(m.connections_open.load()));
  e.one("chihat_connections_refused_total", "counter", "Connections closed at once for exceeding max_connections.",
        d(m.connections_refused.load()));
  e.one("chihat_websocket_sessions_total", "counter", "WebSocket sessions accepted.",
        d(m.websocket_sessions_total.load()));
  e.one("chihat_websocket_sessions_open", "gauge", "WebSocket sessions open.", d(m.websocket_sessions_open.load()));
  e.one("chihat_websocket_sent_bytes_total", "counter", "Bytes of ServerMessages written to WebSockets.",
        d(m.websocket_sent_bytes.load()));
  e.one("chihat_websocket_messages_received_total", "counter", "ClientMessages received.",
        d(m.websocket_messages_received.load()));
  e.one("chihat_websocket_protocol_errors_total", "counter", "Frames that were not a valid ClientMessage.",
        d(m.websocket_protocol_errors.load()));
  e.one("chihat_clients_dropped_total", "counter", "WebSocket clients dropped as stuck (send stall or queue cap).",
        d(m.clients_dropped.load()));
  e.one("chihat_streams_total", "counter", "Band streams opened.", d(m.streams_total.load()));
  e.one("chihat_streams_open", "gauge", "Band streams open.", d(m.streams_open.load()));
  e.one("chihat_streams_refused_total", "counter", "Stream requests refused (invalid or over a limit).",
        d(m.streams_refused.load()));
  e.one("chihat_streams_cancelled_total", "counter", "Streams ended by CancelStream.", d(m.streams_cancelled.load()));
  e.one("chihat_bands_sent_total", "counter", "Band messages queued to WebSocket clients.", d(m.bands_sent.load()));
  e.one("chihat_band_payload_bytes_total", "counter", "Payload bytes of Band messages sent.",
        d(m.band_payload_bytes.load()));
  e.one("chihat_compute_seconds_total", "counter", "Wall-clock seconds spent computing bands.",
        static_cast<double>(m.compute_nanoseconds.load()) * 1e-9);
  e.one("chihat_bands_computed_total", "counter", "Bands computed by this server (cache misses).",
        d(m.bands_computed.load()));
  e.one("chihat_compute_queue_length", "gauge", "Jobs waiting for a computation thread.",
        static_cast<double>(s.compute_queued));
  e.one("chihat_compute_running", "gauge", "Jobs running on computation threads.",
        static_cast<double>(s.compute_running));
  e.one("chihat_compute_workers", "gauge", "Computation threads.", s.compute_workers);
  e.one("chihat_cache_memory_hits_total", "counter", "Band look-ups served from memory.", d(s.cache.memory_hits));
  e.one("chihat_cache_disk_hits_total", "counter", "Band look-ups served from the cache directory.",
        d(s.cache.disk_hits));
  e.one("chihat_cache_misses_total", "counter", "Band look-ups that computed the band.", d(s.cache.computed_bands));
  e.one("chihat_cache_shared_waits_total", "counter", "Look-ups that waited for a concurrent computation.",
        d(s.cache.shared_waits));
  e.one("chihat_cache_computed_coefficients_total", "counter", "Coefficients computed.",
        d(s.cache.computed_coefficients));
  e.one("chihat_cache_memory_bytes", "gauge", "Bytes held by the in-memory cache.",
        static_cast<double>(s.cache.memory_bytes));
  e.one("chihat_cache_memory_entries", "gauge", "Bands held in memory.", static_cast<double>(s.cache.memory_entries));
  e.one("chihat_cache_memory_evictions_total", "counter", "Bands evicted from memory.", d(s.cache.memory_evictions));
  e.one("chihat_cache_disk_bytes", "gauge", "Bytes in the cache directory.", d(s.cache.disk_bytes));
  e.one("chihat_cache_disk_files", "gauge", "Band files in the cache directory.",
        static_cast<double>(s.cache.disk_files));
  e.one("chihat_cache_disk_writes_total", "counter", "Band files written.", d(s.cache.disk_writes));
  e.one("chihat_cache_disk_write_failures_total", "counter", "Band files that could not be written.",
        d(s.cache.disk_write_failures));
  e.one("chihat_cache_disk_write_failing", "gauge",
        "1 while band files cannot be written (disk full or failing; serving from memory), else 0.",
        s.cache.disk_write_failing ? 1 : 0);
  e.one("chihat_cache_corrupt_files_total", "counter", "Damaged cache files found and deleted.",
        d(s.cache.corrupt_files));
  e.one("chihat_models", "gauge", "Models in the catalog.", static_cast<double>(s.models));
  e.one("chihat_model_uploads_total", "counter", "Models created or replaced by PUT.", d(m.uploads.load()));
  e.one("chihat_model_edits_total", "counter", "Models edited by PATCH.", d(m.edits.load()));
  e.one("chihat_model_deletes_total", "counter", "Models deleted.", d(m.deletes.load()));
  e.one("chihat_ready", "gauge", "1 while the server accepts work, 0 while draining.", s.ready ? 1 : 0);
  e.one("chihat_uptime_seconds", "gauge", "Seconds since the server started.", s.uptime_seconds);
  e.one("chihat_limit_max_band", "gauge", "Largest band index served.", limits.max_band);
  e.one("chihat_limit_max_bands_per_http_request", "gauge", "Most bands in one HTTP request.",
        limits.max_bands_per_http_request);
  e.one("chihat_limit_max_values_per_http_request", "gauge", "Most coefficients in one HTTP response.",
        static_cast<double>(limits.max_values_per_http_request));
  e.one("chihat_limit_max_triangles_per_model", "gauge", "Most triangles in a model.",
        static_cast<double>(limits.max_triangles_per_model));
  e.one("chihat_limit_max_upload_bytes", "gauge", "Largest PUT/PATCH body.",
        static_cast<double>(limits.max_upload_bytes));
  e.one("chihat_limit_max_streams", "gauge", "Most open streams.", static_cast<double>(limits.max_streams));
  e.one("chihat_limit_max_streams_per_connection", "gauge", "Most open streams per WebSocket.",
        static_cast<double>(limits.max_streams_per_connection));
  e.one("chihat_limit_max_connections", "gauge", "Most open connections.",
        static_cast<double>(limits.max_connections));
  e.one("chihat_limit_requests_per_second", "gauge", "Per-client request rate (0: unlimited).",
        limits.requests_per_second);
  e.one("chihat_limit_send_queue_bytes", "gauge", "Per-connection send queue bound.",
        static_cast<double>(limits.send_queue_bytes));
  return e.take();
}

}  // namespace chihat::server
