#pragma once
// ServerLimits: every bound the server enforces on what clients may ask for, with the safe
// defaults it starts with. Each field is a command-line flag / config key of chihat-server
// (server/main.cpp, docs/server.md) and is exported as a chihat_limit_* gauge on /metrics.
// Plain value type; O(1).

#include <chrono>
#include <cstddef>
#include <cstdint>
#include <string>

#include "chihat/bands/bands.hpp"

namespace chihat::server {

// The defaults, named so that code, docs and tests refer to one number.
inline constexpr int kDefaultMaxBand = 64;                                  // band index, any request
inline constexpr int kDefaultMaxBandsPerHttpRequest = 32;                   // to - from + 1
inline constexpr std::size_t kDefaultMaxValuesPerHttpRequest = 262'144;     // coefficients in one body
inline constexpr std::size_t kDefaultMaxTrianglesPerModel = 2'000'000;      // loaded or uploaded
inline constexpr std::size_t kDefaultMaxUploadBytes = std::size_t{64} << 20;  // PUT / PATCH body
inline constexpr std::size_t kDefaultMaxRequestBodyBytes = 16 << 10;        // any other request
inline constexpr std::size_t kDefaultMaxStreams = 1024;                     // open, whole server
inline constexpr std::size_t kDefaultMaxStreamsPerConnection = 32;
inline constexpr std::size_t kDefaultMaxConnections = 1024;                 // HTTP + WebSocket
// Per-client shares (one peer address): no address can take the whole server.
inline constexpr std::size_t kDefaultMaxConnectionsPerAddress = 64;
inline constexpr std::size_t kDefaultMaxStreamsPerAddress = 128;
inline constexpr std::size_t kDefaultMaxQueuedComputationsPerAddress = 16;  // HTTP jobs waiting
inline constexpr double kDefaultRequestsPerSecond = 50;                     // per client IP; 0: off
inline constexpr double kDefaultRequestBurst = 200;                         // bucket size
inline constexpr std::size_t kDefaultMaxClientMessageBytes = 64 << 10;      // one WebSocket frame in
inline constexpr std::size_t kDefaultSendQueueBytes = std::size_t{8} << 20;  // per connection
inline constexpr std::uint64_t kDefaultMaxStreamBytesPerSecond = 0;         // 0: no server cap
inline constexpr std::chrono::seconds kDefaultSendStallTimeout{30};         // one write in flight
inline constexpr std::chrono::seconds kDefaultHeaderTimeout{30};            // request header
inline constexpr std::chrono::seconds kDefaultBodyTimeout{120};             // upload body
inline constexpr std::chrono::seconds kDefaultKeepAliveTimeout{60};         // idle HTTP connection
inline constexpr std::chrono::seconds kDefaultWebSocketIdleTimeout{300};    // no frame from client
inline constexpr std::chrono::milliseconds kDefaultShutdownTimeout{5000};   // drain on SIGTERM
inline constexpr std::size_t kDefaultMaxSelectionItems = 100'000;           // indices + ranges
// The final mesh (StreamRequest.final_mesh): a lossless Draco mesh is ~25 bytes per vertex
// (docs/server.md), so the largest model (kDefaultMaxTrianglesPerModel, ~1M vertices) fits.
inline constexpr std::size_t kDefaultMaxFinalMeshTriangles = kDefaultMaxTrianglesPerModel;
inline constexpr std::size_t kDefaultMaxFinalMeshBytes = std::size_t{64} << 20;    // one FinalMesh's Draco bytes
inline constexpr std::size_t kDefaultFinalMeshCacheBytes = std::size_t{256} << 20;  // recent encodings kept

struct ServerLimits {
  int max_band = kDefaultMaxBand;  // <= kMaxSupportedBand
  int max_bands_per_http_request = kDefaultMaxBandsPerHttpRequest;
  // Bounds the memory one response holds while a slow client reads it (JSON ~100 B per value).
  std::size_t max_values_per_http_request = kDefaultMaxValuesPerHttpRequest;
  std::size_t max_triangles_per_model = kDefaultMaxTrianglesPerModel;
  std::size_t max_upload_bytes = kDefaultMaxUploadBytes;
  std::size_t max_request_body_bytes = kDefaultMaxRequestBodyBytes;
  std::size_t max_streams = kDefaultMaxStreams;
  std::size_t max_streams_per_connection = kDefaultMaxStreamsPerConnection;
  std::size_t max_connections = kDefaultMaxConnections;
  // Shares of one peer address: open connections, open streams, HTTP computations queued (the
  // compute queue also serves waiting addresses round-robin, compute_pool.hpp).
  std::size_t max_connections_per_address = kDefaultMaxConnectionsPerAddress;
  std::size_t max_streams_per_address = kDefaultMaxStreamsPerAddress;
  std::size_t max_queued_computations_per_address = kDefaultMaxQueuedComputationsPerAddress;
  double requests_per_second = kDefaultRequestsPerSecond;
  double request_burst = kDefaultRequestBurst;
  std::size_t max_client_message_bytes = kDefaultMaxClientMessageBytes;
  std::size_t send_queue_bytes = kDefaultSendQueueBytes;
  std::uint64_t max_stream_bytes_per_second = kDefaultMaxStreamBytesPerSecond;
  std::chrono::milliseconds send_stall_timeout = kDefaultSendStallTimeout;
  std::chrono::milliseconds header_timeout = kDefaultHeaderTimeout;
  std::chrono::milliseconds body_timeout = kDefaultBodyTimeout;
  std::chrono::milliseconds keep_alive_timeout = kDefaultKeepAliveTimeout;
  std::chrono::milliseconds websocket_idle_timeout = kDefaultWebSocketIdleTimeout;
  std::chrono::milliseconds shutdown_timeout = kDefaultShutdownTimeout;
  std::size_t max_selection_items = kDefaultMaxSelectionItems;
  // A stream asking for the final mesh of more triangles (the model's, or its selection's) is
  // refused (kLimit); an encoding over max_final_mesh_bytes ends its stream with kLimit.
  // final_mesh_cache_bytes bounds the encodings kept in memory for repeated viewers (0: none).
  std::size_t max_final_mesh_triangles = kDefaultMaxFinalMeshTriangles;
  std::size_t max_final_mesh_bytes = kDefaultMaxFinalMeshBytes;
  std::size_t final_mesh_cache_bytes = kDefaultFinalMeshCacheBytes;
};

// An empty string when the limits are usable, otherwise what is wrong ("max_band 600 above the
// supported 512"). O(1).
std::string check_limits(const ServerLimits& limits);

}  // namespace chihat::server
