// load_gen: concurrent band streams against a chihat-server on loopback.
//
// Starts chihat-server (or uses --connect HOST:PORT), warms the cache with one stream of the
// range, then for each N opens N WebSocket connections with one stream each, all requested at
// the same instant, and measures per stream the time from its StreamRequest to its first Band,
// and over the run the bands and bytes received per second and the errors (failed connections,
// Error messages, streams that did not end with EndOfStream). Prints one table row per N.
//
// (load_gen_soak.cpp holds the soak mode, load_gen_common.cpp what both modes share.)
//
// Usage: load_gen [--connect HOST:PORT] [--model ID] [--bands A..B (0..24)] [--encoding float32|float64|quantized16]
//                 [--streams 1,10,100,1000] [--threads N] [--server-workers N]
//
// Soak mode (--soak SECONDS, scripts/soak): N clients (--clients, default 500), each on its own
// WebSocket, stream the range again and again (each stream capped at --stream-rate bytes/s, so
// the streams leave the server headroom and a slow-down shows) for SECONDS. From --flood-at
// (default 40 % of the run) for --flood-seconds (default 20 % of it), a flood from other loopback
// addresses: first HTTP requests beyond the rate limit (--http-flooders concurrent requests from
// one address, a new connection each, as the server closes after a 429), then new connections
// beyond the server's --max-connections (each sends GET /healthz and, when admitted, holds its
// connection until the flood ends). Clients bind 127.1.x.x source addresses (four per address), the floods 127.2 and 127.3, so
// the per-IP rate limit applies to the floods and not to the streams. Prints the time to first
// band (median, p99) over every stream, the streams' bands/s before and during the flood, the
// flood's outcomes by kind, errors, the server's peak RSS and the load average.

#include <sys/resource.h>

#include <algorithm>
#include <atomic>
#include <chrono>
#include <cstdio>
#include <functional>
#include <memory>
#include <optional>
#include <string>
#include <thread>
#include <vector>

#include <boost/asio/io_context.hpp>
#include <boost/asio/ip/tcp.hpp>
#include <boost/asio/strand.hpp>
#include <boost/beast/core.hpp>
#include <boost/beast/websocket.hpp>

#include "bench_cli.hpp"
#include "load_gen.hpp"
#include "support/child_process.hpp"

namespace chihat::bench::load_gen {
namespace {

struct Run {
  std::atomic<int> handshakes{0};
  std::atomic<int> finished{0};
  std::atomic<int> errors{0};
  std::atomic<std::uint64_t> bands{0};
  std::atomic<std::uint64_t> bytes{0};
  Clock::time_point start{};
};

// One stream of the table: waits at the barrier after its handshake, then streams the range once.
class Connection : public StreamConnection {
 public:
  Connection(net::io_context& ioc, Run& run, const Options& options, std::function<void()> on_handshake)
      : StreamConnection(ioc, options), run_(run), on_handshake_(std::move(on_handshake)) {}

  // Sends the StreamRequest and reads until the stream ends.
  void request() {
    sent_ = Clock::now();
    send(band_request(options_, 1));
  }

  double first_band_ms() const { return first_band_ms_; }
  bool done() const { return done_; }

 private:
  void on_open() override {
    run_.handshakes.fetch_add(1);
    release_barrier();
  }

  bool on_message(const chihat::v1::ServerMessage& m, std::size_t bytes) override {
    run_.bytes.fetch_add(bytes);
    if (m.has_band()) {
      if (first_band_ms_ < 0) first_band_ms_ = std::chrono::duration<double, std::milli>(Clock::now() - sent_).count();
      run_.bands.fetch_add(1);
    } else if (m.has_error()) {
      on_failure("Error");
      return false;
    } else if (m.has_end_of_stream()) {
      done_ = true;
      run_.finished.fetch_add(1);
      return false;
    }
    return true;
  }

  void on_failure(const std::string&) override {
    if (failed_ || done_) return;
    failed_ = true;
    run_.errors.fetch_add(1);
    run_.finished.fetch_add(1);
    release_barrier();  // a connection that failed before its handshake still counts toward it
  }

  void release_barrier() {
    if (!on_handshake_) return;
    auto notify = std::move(on_handshake_);
    on_handshake_ = nullptr;
    notify();
  }

  Run& run_;
  std::function<void()> on_handshake_;
  Clock::time_point sent_{};
  double first_band_ms_ = -1;
  bool done_ = false;
  bool failed_ = false;
};

struct Row {
  int streams = 0;
  double ttfb_median = 0, ttfb_p99 = 0, bands_per_s = 0, bytes_per_s = 0, wall_s = 0;
  int errors = 0;
  std::uint64_t bands = 0;
};

Row measure(const Options& options, int n) {
  net::io_context ioc;
  Run run;
  std::vector<std::shared_ptr<Connection>> connections;
  connections.reserve(static_cast<std::size_t>(n));
  std::atomic<int> ready{0};
  auto barrier = [&] {
    // The last handshake releases every request at once.
    if (ready.fetch_add(1) + 1 == n) {
      run.start = Clock::now();
      for (auto& c : connections) c->request();
    }
  };
  // Resolved once: every connection goes to the same address.
  beast::error_code resolve_error;
  const auto resolved = tcp::resolver(ioc).resolve(options.host, options.port, resolve_error);
  const tcp::endpoint server = resolve_error || resolved.empty() ? tcp::endpoint{} : resolved.begin()->endpoint();
  for (int i = 0; i < n; ++i) connections.push_back(std::make_shared<Connection>(ioc, run, options, barrier));
  for (auto& c : connections) c->open(server, std::nullopt, std::chrono::seconds(30));
  std::vector<std::thread> threads;
  auto work = net::make_work_guard(ioc);
  for (int i = 0; i < options.threads; ++i) threads.emplace_back([&] { ioc.run(); });
  const auto deadline = Clock::now() + std::chrono::seconds(120);
  while (run.finished.load() < n && Clock::now() < deadline) std::this_thread::sleep_for(std::chrono::milliseconds(2));
  const auto end = Clock::now();
  Row row;
  row.streams = n;
  row.errors = run.errors.load();
  for (auto& c : connections) {
    if (!c->done()) ++row.errors;
  }
  row.errors = std::min(row.errors, n);
  std::vector<double> ttfb;
  for (auto& c : connections) {
    if (c->first_band_ms() >= 0) ttfb.push_back(c->first_band_ms());
  }
  row.ttfb_median = percentile(ttfb, 0.5);
  row.ttfb_p99 = percentile(ttfb, 0.99);
  row.wall_s = std::chrono::duration<double>(end - run.start).count();
  row.bands = run.bands.load();
  row.bands_per_s = static_cast<double>(run.bands.load()) / row.wall_s;
  row.bytes_per_s = static_cast<double>(run.bytes.load()) / row.wall_s;
  for (auto& c : connections) c->close();
  work.reset();
  for (auto& t : threads) t.join();
  return row;
}

// Starts chihat-server on port 0 over `models` and sets options.port from its listening line:
// the running server, or nullptr when it did not start.
std::unique_ptr<chihat::test::ChildProcess> spawn_server(Options& options, const std::string& models, int max_streams,
                                                         const std::vector<std::string>& extra = {}) {
  std::vector<std::string> args = {"--models",    models,
                                   "--port",      "0",
                                   "--log-level", "warn",
                                   "--workers",   std::to_string(options.server_workers),
                                   "--max-band",  std::to_string(std::max<std::uint32_t>(options.last_band, 16))};
  if (extra.empty()) {
    for (const char* a : {"--rate-limit", "0", "--max-streams"}) args.emplace_back(a);
    args.push_back(std::to_string(max_streams));
    args.emplace_back("--max-connections");
    args.push_back(std::to_string(max_streams + 16));
  } else {
    args.insert(args.end(), extra.begin(), extra.end());  // CLI11 refuses a flag given twice
  }
  auto server = std::make_unique<chihat::test::ChildProcess>();
  if (!server->start(chihat::test::command_line(CHIHAT_SERVER_PATH, args))) return nullptr;
  const std::uint16_t port = server->wait_listening(std::chrono::seconds(60));
  if (port == 0) return nullptr;
  options.port = std::to_string(port);
  return server;
}

// SIGTERM and the exit status line (-1 unless it exits normally; SIGKILL after ten minutes).
void stop_server(chihat::test::ChildProcess& server) {
  const int status = server.terminate(std::chrono::minutes(10));
  std::printf("\nserver exit status %d after SIGTERM\n", status);
}

// Parses argv into `options`: nullopt to run, else the exit status (0 for --help, 2 for a usage
// error).
std::optional<int> parse_options(int argc, char** argv, Options& options) {
  CLI::App app{"load_gen: concurrent band streams against a chihat-server on loopback"};
  std::string connect, bands, encoding;
  app.add_option("--connect", connect, "HOST:PORT of a running server (default: start chihat-server)");
  app.add_option("--model", options.model, "Model id")->capture_default_str();
  app.add_option("--bands", bands, "Band range A..B (default 0..24)");
  app.add_option("--encoding", encoding, "float32 (default), float64 or quantized16");
  app.add_option("--streams", options.streams, "Comma-separated stream counts, one table row each")
      ->delimiter(',')
      ->capture_default_str();
  app.add_option("--threads", options.threads, "Client I/O threads")->capture_default_str();
  app.add_option("--server-workers", options.server_workers, "chihat-server --workers")->capture_default_str();
  app.add_option("--soak", options.soak_seconds, "Soak mode: run for SECONDS");
  app.add_option("--clients", options.clients, "Soak clients")->capture_default_str();
  app.add_option("--stream-rate", options.stream_rate, "Payload bytes/s per soak stream")->capture_default_str();
  app.add_option("--flood-at", options.flood_at, "Seconds into the soak when the flood starts (default 40 %)");
  app.add_option("--flood-seconds", options.flood_seconds, "Length of the flood (default 20 % of the run)");
  app.add_option("--flood-connections-per-s", options.flood_connections_per_s, "New flood connections per second")
      ->capture_default_str();
  app.add_option("--http-flooders", options.http_flood_connections, "Concurrent HTTP flooders")->capture_default_str();
  app.add_option("--rate-limit", options.rate_limit, "chihat-server --rate-limit in soak mode")->capture_default_str();
  if (const auto status = parse_command_line(app, argc, argv)) return status;
  if (!connect.empty()) {
    const auto colon = connect.rfind(':');
    options.host = connect.substr(0, colon);
    options.port = connect.substr(colon + 1);
  }
  if (!bands.empty()) {
    unsigned first = 0, last = 0;
    char end = 0;
    if (std::sscanf(bands.c_str(), "%u..%u%c", &first, &last, &end) != 2) {
      std::fprintf(stderr, "load_gen: --bands wants A..B, not '%s'\n", bands.c_str());
      return kExitUsage;
    }
    options.first_band = first;
    options.last_band = last;
  }
  // As before CLI11: anything but float64 and quantized16 means float32.
  options.encoding = encoding == "float64"       ? chihat::v1::ENCODING_FLOAT64
                     : encoding == "quantized16" ? chihat::v1::ENCODING_QUANTIZED16
                                                 : chihat::v1::ENCODING_FLOAT32;
  if (options.streams.empty()) {
    std::fprintf(stderr, "load_gen: --streams needs at least one count\n");
    return kExitUsage;
  }
  options.threads = std::max(1, options.threads);
  options.server_workers = std::max(1, options.server_workers);
  if (app.count("--soak") > 0) options.soak_seconds = std::max(1, options.soak_seconds);
  options.clients = std::max(1, options.clients);
  options.flood_connections_per_s = std::max(0, options.flood_connections_per_s);
  options.http_flood_connections = std::max(0, options.http_flood_connections);
  return std::nullopt;
}

}  // namespace
}  // namespace chihat::bench::load_gen

int main(int argc, char** argv) {
  using namespace chihat::bench::load_gen;
  Options options;
  if (const auto status = parse_options(argc, argv, options)) return *status;
  // One descriptor per connection here and one in the server (which inherits the limit).
  rlimit fds{};
  getrlimit(RLIMIT_NOFILE, &fds);
  fds.rlim_cur = fds.rlim_max;
  setrlimit(RLIMIT_NOFILE, &fds);
  const int max_n = *std::max_element(options.streams.begin(), options.streams.end());
  std::vector<std::string> soak_flags;
  if (options.soak_seconds > 0) {
    // Room for every soak client and the HTTP flooders plus 64: the connection flood fills the
    // rest and is then refused (503), while the flooders' requests exceed the rate limit (429).
    soak_flags = {"--rate-limit",      std::to_string(options.rate_limit),
                  "--rate-burst",      std::to_string(options.rate_burst),
                  "--max-streams",     std::to_string(options.clients + 64),
                  "--max-connections", std::to_string(options.clients + options.http_flood_connections + 64)};
  }
  std::unique_ptr<chihat::test::ChildProcess> server;
  if (options.port.empty()) {
    server = spawn_server(options, std::string(CHIHAT_SOURCE_DIR) + "/tests/data/reference", max_n, soak_flags);
    if (!server) {
      std::fprintf(stderr, "load_gen: could not start %s\n", CHIHAT_SERVER_PATH);
      return 1;
    }
  }
  const pid_t server_pid = server ? server->pid() : -1;
  std::printf("load_gen: model %s, bands %u..%u, %s, server %s:%s (%d workers), %u cores, fd limit %llu\n",
              options.model.c_str(), options.first_band, options.last_band,
              chihat::v1::Encoding_Name(options.encoding).c_str(), options.host.c_str(), options.port.c_str(),
              options.server_workers, std::thread::hardware_concurrency(),
              static_cast<unsigned long long>(fds.rlim_cur));
  // Warm-up: computes the range once, so the runs measure serving from the cache.
  const auto warm = measure(options, 1);
  std::printf("warm-up (computing): first band %.1f ms, whole range %.2f s, %d error(s)\n\n", warm.ttfb_median,
              warm.wall_s, warm.errors);
  if (options.soak_seconds > 0) {
    const int status = run_soak(options, server_pid);
    if (server) stop_server(*server);
    return status;
  }
  std::printf("| streams | first band median (ms) | first band p99 (ms) | bands/s | MB/s | errors | wall (s) | server RSS / peak (MiB) |\n");
  std::printf("|---:|---:|---:|---:|---:|---:|---:|---:|\n");
  for (int n : options.streams) {
    if (static_cast<rlim_t>(2 * n + 64) > fds.rlim_cur) {
      std::printf("| %d | skipped: needs ~%d descriptors, limit %llu | | | | | | |\n", n, 2 * n + 64,
                  static_cast<unsigned long long>(fds.rlim_cur));
      continue;
    }
    const Row row = measure(options, n);
    const auto [rss, peak] = server_memory_mib(server_pid);
    std::printf("| %d | %.2f | %.2f | %.0f | %.1f | %d | %.2f | %.0f / %.0f |\n", row.streams, row.ttfb_median,
                row.ttfb_p99, row.bands_per_s, row.bytes_per_s / 1e6, row.errors, row.wall_s, rss, peak);
    std::fflush(stdout);
  }
  if (server) stop_server(*server);
  return 0;
}
