// chihat-server: streams the exact Fourier coefficients of the solids in a directory over HTTP
// and WebSocket. Flags, config file, limits and endpoints: docs/server.md.

#include <csignal>
#include <cstdio>
#include <cstdlib>
#include <filesystem>
#include <fstream>
#include <iostream>
#include <sstream>
#include <string>
#include <variant>
#include <vector>

#include <CLI/CLI.hpp>
#include <spdlog/sinks/stdout_color_sinks.h>
#include <spdlog/spdlog.h>

#include "config_file.hpp"
#include "core/catalog_store.hpp"
#ifdef CHIHAT_HAVE_REDIS
#include "store/redis_store.hpp"
#endif
#include "core/limits.hpp"
#include "core/service.hpp"
#include "net/server.hpp"

namespace {

using namespace chihat;
using namespace chihat::server;

std::string trim(std::string s) {
  const auto begin = s.find_first_not_of(" \t\r\n");
  const auto end = s.find_last_not_of(" \t\r\n");
  return begin == std::string::npos ? std::string() : s.substr(begin, end - begin + 1);
}

spdlog::level::level_enum to_spdlog(LogLevel level) {
  switch (level) {
    case LogLevel::kDebug:
      return spdlog::level::debug;
    case LogLevel::kInfo:
      return spdlog::level::info;
    case LogLevel::kWarn:
      return spdlog::level::warn;
    case LogLevel::kError:
      return spdlog::level::err;
  }
  return spdlog::level::info;
}

// The web viewer's files when --web-root is not given: ../share/chihat/web from the executable,
// where the build assembles them (build/share/chihat/web beside build/server/) and where
// `cmake --install` puts them (PREFIX/share/chihat/web beside PREFIX/bin); empty when that holds
// no index.html, and then / answers 404.
std::string default_web_root() {
  std::error_code ec;
  const std::filesystem::path exe = std::filesystem::read_symlink("/proc/self/exe", ec);
  if (ec) return {};
  const std::filesystem::path dir = exe.parent_path() / "../share/chihat/web";
  if (std::filesystem::is_regular_file(dir / "index.html", ec)) return dir.lexically_normal().string();
  return {};
}

std::chrono::milliseconds seconds(double s) {
  return std::chrono::milliseconds(static_cast<long long>(s * 1000));
}

// Every flag of chihat-server, with its default.
struct ServerFlags {
  std::string web_root = default_web_root();
  std::string models_dir, cache_dir, data_dir, redis_url, listen = "127.0.0.1", token, token_file, log_level = "info";
  std::uint64_t memory_budget = std::uint64_t{512} << 20, disk_budget = std::uint64_t{4} << 30;
  int port = 8080, workers = 0, io_threads = 1;
  int precompute_bands = 32;
  double redis_lease_s = 30;
  bool calibrate = true;
  std::vector<std::string> cors_origins;
  std::string band_key_file;  // --band-key-file: band files written and read carry an HMAC
  bool allow_overlaps = false;  // --allow-overlaps: serve --models meshes that fail the solid check
  ServerLimits limits;
  double send_stall_s = std::chrono::duration<double>(limits.send_stall_timeout).count();
  double shutdown_s = std::chrono::duration<double>(limits.shutdown_timeout).count();
  double idle_s = std::chrono::duration<double>(limits.websocket_idle_timeout).count();
};

void add_service_flags(CLI::App& app, ServerFlags& f) {
  app.add_option("--models", f.models_dir, "Directory of meshes (OBJ/OFF/PLY/STL); each valid one is a model, id = file stem")
      ->check(CLI::ExistingDirectory);
  app.add_option("--cache-dir", f.cache_dir, "Directory for computed bands (kept across restarts); none: memory only");
  app.add_option("--data-dir", f.data_dir,
                 "Directory where uploads, edits and deletes are made durable before they are acknowledged "
                 "(default: CACHE-DIR/catalog with --cache-dir; none: memory only)");
  app.add_option("--redis", f.redis_url,
                 "Share the catalog and the computed bands with other replicas through Redis: redis://HOST:PORT[/DB] "
                 "or unix:///path/to.sock (docs/scaling.md)");
  app.add_option("--redis-lease", f.redis_lease_s,
                 "Seconds a replica's claim on computing a band lasts (others wait at most this long if it dies)")
      ->check(CLI::Range(0.1, 3600.0))
      ->capture_default_str();
  app.add_option("--memory-budget", f.memory_budget, "In-memory band cache budget")
      ->transform(CLI::AsSizeValue(false))
      ->capture_default_str();
  app.add_option("--disk-budget", f.disk_budget, "Disk band cache budget")
      ->transform(CLI::AsSizeValue(false))
      ->capture_default_str();
  app.add_option("--listen", f.listen, "Address to listen on")->capture_default_str();
  app.add_option("--port", f.port, "Port; 0 picks a free one (printed)")->check(CLI::Range(0, 65535))->capture_default_str();
  app.add_option("--token", f.token, "Bearer token for PUT/PATCH/DELETE (prefer --token-file or $CHIHAT_TOKEN)")
      ->envname("CHIHAT_TOKEN");
  app.add_option("--token-file", f.token_file, "File holding the bearer token")->check(CLI::ExistingFile);
  app.add_option("--workers", f.workers, "Computation threads (0: one per core)")->check(CLI::Range(0, 1024))->capture_default_str();
  app.add_option("--io-threads", f.io_threads, "Network threads")->check(CLI::Range(1, 64))->capture_default_str();
  app.add_option("--precompute-bands", f.precompute_bands,
                 "Compute bands 0..B of every model loaded or uploaded in the background, clients first (-1: none)")
      ->check(CLI::Range(-1, kMaxSupportedBand))
      ->capture_default_str();
  app.add_flag("--calibrate,!--no-calibrate", f.calibrate,
               "Measure the engines at start-up (~0.2 s) so the band planner's cost model fits this machine")
      ->capture_default_str();
  app.add_option("--log-level", f.log_level, "trace, debug, info, warn, error or off")
      ->check(CLI::IsMember({"trace", "debug", "info", "warn", "error", "off"}))
      ->capture_default_str();
  app.add_option("--web-root", f.web_root, "Directory of the web viewer served at / (empty: none)")->capture_default_str();
  app.add_option("--cors-origin", f.cors_origins, "Allowed browser Origin (repeatable; * for any)");
  app.add_option("--band-key-file", f.band_key_file,
                 "Secret file (>= 32 random bytes, mode 600): every band file written to --cache-dir and --redis "
                 "carries an HMAC-SHA-256 under it, and one read without a valid MAC is recomputed, never served");
  app.add_flag("--allow-overlaps", f.allow_overlaps,
               "Serve --models meshes that fail the solid check (overlapping or nested shells), with a warning");
}

void add_limit_flags(CLI::App& app, ServerFlags& f) {
  ServerLimits& limits = f.limits;
  auto* g = app.add_option_group("Limits");
  g->add_option("--max-band", limits.max_band, "Largest band index served")
      ->check(CLI::Range(0, chihat::kMaxSupportedBand))
      ->capture_default_str();
  g->add_option("--max-bands-per-request", limits.max_bands_per_http_request, "Most bands per HTTP request")
      ->check(CLI::PositiveNumber)
      ->capture_default_str();
  g->add_option("--max-values-per-request", limits.max_values_per_http_request, "Most coefficients per HTTP response")
      ->check(CLI::PositiveNumber)
      ->capture_default_str();
  g->add_option("--max-triangles", limits.max_triangles_per_model, "Most triangles per model")
      ->check(CLI::PositiveNumber)
      ->capture_default_str();
  g->add_option("--max-upload-bytes", limits.max_upload_bytes, "Largest PUT/PATCH body")
      ->transform(CLI::AsSizeValue(false))
      ->capture_default_str();
  g->add_option("--max-streams", limits.max_streams, "Most open streams, whole server")
      ->check(CLI::PositiveNumber)
      ->capture_default_str();
  g->add_option("--max-streams-per-connection", limits.max_streams_per_connection, "Most open streams per WebSocket")
      ->check(CLI::PositiveNumber)
      ->capture_default_str();
  g->add_option("--max-connections", limits.max_connections, "Most open connections")
      ->check(CLI::PositiveNumber)
      ->capture_default_str();
  g->add_option("--max-connections-per-address", limits.max_connections_per_address,
                "Most open connections from one client address")
      ->check(CLI::PositiveNumber)
      ->capture_default_str();
  g->add_option("--max-streams-per-address", limits.max_streams_per_address, "Most open streams from one client address")
      ->check(CLI::PositiveNumber)
      ->capture_default_str();
  g->add_option("--max-queued-per-address", limits.max_queued_computations_per_address,
                "Most HTTP computations queued for one client address")
      ->check(CLI::PositiveNumber)
      ->capture_default_str();
  g->add_option("--rate-limit", limits.requests_per_second, "Requests and stream opens per second per client IP (0: off)")
      ->check(CLI::NonNegativeNumber)
      ->capture_default_str();
  g->add_option("--rate-burst", limits.request_burst, "Token-bucket size of the rate limit")
      ->check(CLI::Range(1.0, 1e9))
      ->capture_default_str();
  g->add_option("--max-message-bytes", limits.max_client_message_bytes, "Largest WebSocket message from a client")
      ->transform(CLI::AsSizeValue(false))
      ->capture_default_str();
  g->add_option("--send-queue-bytes", limits.send_queue_bytes, "Send queue bound per WebSocket")
      ->transform(CLI::AsSizeValue(false))
      ->capture_default_str();
  g->add_option("--max-stream-rate", limits.max_stream_bytes_per_second, "Payload bytes/s cap per stream (0: none)")
      ->transform(CLI::AsSizeValue(false))
      ->capture_default_str();
  g->add_option("--max-final-mesh-triangles", limits.max_final_mesh_triangles,
                "Most triangles of a final mesh (StreamRequest.final_mesh); more is refused")
      ->check(CLI::PositiveNumber)
      ->capture_default_str();
  g->add_option("--max-final-mesh-bytes", limits.max_final_mesh_bytes,
                "Largest Draco encoding sent as a final mesh; a larger one ends its stream with an error")
      ->transform(CLI::AsSizeValue(false))
      ->capture_default_str();
  g->add_option("--final-mesh-cache-bytes", limits.final_mesh_cache_bytes,
                "Memory for recent final-mesh encodings, kept for repeated viewers (0: none)")
      ->transform(CLI::AsSizeValue(false))
      ->capture_default_str();
  g->add_option("--send-stall-timeout", f.send_stall_s, "Seconds a write may make no progress before the client is dropped")
      ->check(CLI::PositiveNumber)
      ->capture_default_str();
  g->add_option("--idle-timeout", f.idle_s, "Seconds without a frame from a WebSocket client")
      ->check(CLI::PositiveNumber)
      ->capture_default_str();
  g->add_option("--shutdown-timeout", f.shutdown_s, "Seconds to drain connections on SIGTERM")
      ->check(CLI::NonNegativeNumber)
      ->capture_default_str();
}

// The service's options from the parsed flags; a usage problem (exit 2) as text otherwise.
std::variant<ServiceOptions, std::string> service_options(ServerFlags& f) {
  f.limits.send_stall_timeout = seconds(f.send_stall_s);
  f.limits.shutdown_timeout = seconds(f.shutdown_s);
  f.limits.websocket_idle_timeout = seconds(f.idle_s);
  if (const std::string problem = check_limits(f.limits); !problem.empty()) return problem;
  ServiceOptions options;
  options.limits = f.limits;
  options.workers = f.workers;
  options.precompute_bands = f.precompute_bands;
  options.cors_origins = f.cors_origins;
  options.web_root = f.web_root;
  options.server_name = std::string("chihat/") + CHIHAT_VERSION;
  options.cache.memory_budget_bytes = static_cast<std::size_t>(f.memory_budget);
  options.cache.disk_budget_bytes = f.disk_budget;
  options.cache.disk_directory = f.cache_dir;
  std::string token = f.token;
  if (!f.token_file.empty()) {
    std::ifstream in(f.token_file);
    std::string content((std::istreambuf_iterator<char>(in)), std::istreambuf_iterator<char>());
    token = trim(content);
    if (token.empty()) return "token file " + f.token_file + " is empty";
  }
  if (!token.empty()) options.write_tokens.push_back(token);
  if (!f.band_key_file.empty()) {
    auto key = read_secret_key_file(f.band_key_file, "--band-key-file");
    if (!key) return key.error().message;
    options.cache.band_key = std::make_shared<const SecretKey>(std::move(*key));
  }
  if (!f.redis_url.empty()) {
    // The shared catalog is Redis' (what it keeps is what Redis' persistence keeps).
    if (!f.data_dir.empty()) return "--data-dir and --redis: the catalog is kept in one place; give one of them";
#ifdef CHIHAT_HAVE_REDIS
    auto endpoint = parse_redis_url(f.redis_url);
    if (!endpoint) return "--redis: " + endpoint.error().message;
    RedisStoreOptions store_options;
    store_options.lease = seconds(f.redis_lease_s);
    auto store = std::make_shared<RedisStore>(*endpoint, store_options, [](bool error, const std::string& line) {
      spdlog::log(error ? spdlog::level::err : spdlog::level::info, "{}", line);
    });
    options.catalog_backend = store;
    options.cache.shared_store = store;
    options.shared_store_status = [store] { return store->status(); };
    return options;
#else
    return "--redis: this chihat-server was built without hiredis (libhiredis-dev)";
#endif
  }
  if (f.data_dir.empty() && !f.cache_dir.empty()) f.data_dir = (std::filesystem::path(f.cache_dir) / "catalog").string();
  if (!f.data_dir.empty()) {
    auto store = DirectoryCatalogStore::open(f.data_dir);
    if (!store) return "--data-dir: " + store.error().message;
    options.catalog_backend = std::shared_ptr<DirectoryCatalogStore>(std::move(*store));
  }
  return options;
}

// Every valid mesh of --models into the catalog; the others are logged and skipped.
void load_models(Service& service, const ServerFlags& f) {
  const ServerLimits& limits = f.limits;
  MeshLimits mesh_limits;
  mesh_limits.max_triangles = limits.max_triangles_per_model;
  mesh_limits.max_vertices = 3 * limits.max_triangles_per_model;
  const auto load = load_model_directory(f.models_dir, mesh_limits, service.cache(), limits.max_band, f.allow_overlaps);
  for (const auto& skipped : load.skipped) spdlog::warn("skipping {}: {}", skipped.path.string(), skipped.reason);
  for (const auto& overlapping : load.overlapping) {
    spdlog::warn("serving {} although it fails the solid check (--allow-overlaps): {}", overlapping.path.string(),
                 overlapping.reason);
  }
  spdlog::info("solid check of {}: {:.3f} s", f.models_dir, load.solid_check_seconds);
  for (const auto& model : load.models) {
    spdlog::info("model {}: {} triangles, {} vertices, volume {:.6g}, {} band(s) cached ({})", model->id,
                 model->stats.triangles, model->stats.vertices, model->stats.volume,
                 model->availability->available(), model->name);
    service.catalog().put(model);
    service.precompute(model);
  }
  spdlog::info("{} model(s) from {}", load.models.size(), f.models_dir);
}

// The writes kept in --data-dir, laid over --models; damaged records are logged and skipped.
void restore_writes(Service& service, const DirectoryCatalogStore& store, const ServerFlags& f) {
  const ServerLimits& limits = f.limits;
  MeshLimits mesh_limits;
  mesh_limits.max_triangles = limits.max_triangles_per_model;
  mesh_limits.max_vertices = 3 * limits.max_triangles_per_model;
  const CatalogOverlay overlay = store.load(mesh_limits, service.cache(), limits.max_band);
  for (const auto& skipped : overlay.skipped) {
    spdlog::error("catalog: skipping {}: {} (not served; the next write to this id replaces it)",
                  skipped.path.string(), skipped.reason);
  }
  apply_overlay(service.catalog(), overlay);
  for (const auto& model : overlay.models) service.precompute(model);
  spdlog::info("catalog: {} model(s) written earlier and {} deletion(s) restored from {}{}", overlay.models.size(),
               overlay.deleted.size(), store.directory().string(),
               overlay.skipped.empty() ? "" : fmt::format(", {} damaged record(s) skipped", overlay.skipped.size()));
}

#ifdef CHIHAT_HAVE_REDIS
// The shared catalog laid over --models, followed from now on (changes of other replicas within
// a poll interval).
void follow_shared_catalog(Service& service, RedisStore& store, const ServerFlags& f) {
  MeshLimits mesh_limits;
  mesh_limits.max_triangles = f.limits.max_triangles_per_model;
  mesh_limits.max_vertices = 3 * f.limits.max_triangles_per_model;
  const bool read = store.follow(service.catalog(), service.cache(), mesh_limits, f.limits.max_band,
                                 [&service](ModelPtr model) { service.precompute(std::move(model)); },
                                 [&service](ModelPtr gone) { service.forget_engines_of(gone); });
  if (read) {
    spdlog::info("shared store {}: catalog read ({} model(s) now), bands shared, writes durable there",
                 store.endpoint().describe(), service.catalog().size());
  } else {
    spdlog::error("shared store {} unreachable at start: serving --models and local tiers; the shared catalog "
                  "is read when it answers, writes answer 503 until then",
                  store.endpoint().describe());
  }
}
#endif

}  // namespace

int main(int argc, char** argv) {
  CLI::App app{"chihat-server: streams solids as their exact Fourier coefficients, band by band"};
  app.set_version_flag("--version", std::string("chihat-server ") + CHIHAT_VERSION);
  app.config_formatter(std::make_shared<JsonOrKeyValueConfig>());
  app.set_config("--config", "", "Config file: key = value lines or a JSON object (keys = long flag names); flags override it");
  ServerFlags flags;
  add_service_flags(app, flags);
  add_limit_flags(app, flags);
  try {
    app.parse(argc, argv);
  } catch (const CLI::ParseError& e) {
    // --help exits 0; every usage error exits 2, whatever CLI11's own code is.
    return app.exit(e) == 0 ? 0 : 2;
  }

  // hiredis writes to its sockets with write(2): a Redis that closed the connection must be an
  // error on that command, not SIGPIPE ending the server.
  std::signal(SIGPIPE, SIG_IGN);
  auto logger = spdlog::stderr_color_mt("chihat");
  spdlog::set_default_logger(logger);
  spdlog::set_pattern("[%Y-%m-%d %H:%M:%S.%e] [%^%l%$] %v");
  spdlog::set_level(spdlog::level::from_str(flags.log_level));

  auto options = service_options(flags);
  if (const auto* problem = std::get_if<std::string>(&options)) {
    std::fprintf(stderr, "chihat-server: %s\n", problem->c_str());
    return 2;
  }
  Service service(std::move(std::get<ServiceOptions>(options)), [](LogLevel level, std::string_view message) {
    spdlog::log(to_spdlog(level), "{}", message);
  });
  if (flags.calibrate) {
    const CostModel m = service.cache().planner().calibrate();
    spdlog::info("cost model calibrated in {:.3f} s: exact engine {:.2f} ns per triangle·coefficient, {:.0f} ns "
                 "per triangle to prepare; spectrum engine x{:.2f} its stage model",
                 m.calibration_seconds, m.frame_ns_per_pair, m.frame_build_ns_per_triangle, m.spectrum_scale);
  }
  if (!flags.models_dir.empty()) load_models(service, flags);
  if (const auto* store = dynamic_cast<const DirectoryCatalogStore*>(service.options().catalog_backend.get())) {
    restore_writes(service, *store, flags);
  }
#ifdef CHIHAT_HAVE_REDIS
  auto* redis = dynamic_cast<RedisStore*>(service.options().catalog_backend.get());
  if (redis) follow_shared_catalog(service, *redis, flags);
#endif
  spdlog::info("{} computation thread(s), {} network thread(s), writing {}", service.pool().workers(), flags.io_threads,
               !service.writing_enabled()                      ? "disabled"
               : service.options().catalog_backend != nullptr ? "enabled (bearer token), durable"
                                                               : "enabled (bearer token), memory only: writes are lost "
                                                                 "at exit (--data-dir or --cache-dir keeps them)");

  ListenOptions listen_options;
  listen_options.address = flags.listen;
  listen_options.port = static_cast<std::uint16_t>(flags.port);
  listen_options.io_threads = flags.io_threads;
  Server server(service, listen_options);
  if (auto started = server.start(); !started) {
    spdlog::error("{}", started.error().message);
    return 1;
  }
  const bool v6 = flags.listen.find(':') != std::string::npos;
  const std::string url =
      "http://" + (v6 ? "[" + flags.listen + "]" : flags.listen) + ":" + std::to_string(server.port());
  spdlog::info("listening on {} (WebSocket {}/v1/stream)", url, "ws" + url.substr(4));
  if (!flags.web_root.empty()) spdlog::info("web viewer at {}/ from {}", url, flags.web_root);
  // The one line on stdout, for scripts and tests that start the server on port 0.
  std::printf("listening on %s\n", url.c_str());
  std::fflush(stdout);

  server.run();
#ifdef CHIHAT_HAVE_REDIS
  if (redis) redis->stop();
#endif
  spdlog::info("stopped");
  if (server.abandoned_computations()) {
    // Computations cannot be interrupted; the cache writes files atomically, so leaving now
    // loses at most the band being computed.
    spdlog::shutdown();
    std::fflush(nullptr);
    std::_Exit(0);
  }
  return 0;
}
