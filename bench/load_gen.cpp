// load_gen: concurrent band streams against a chihat-server on loopback.
//
// Starts chihat-server (or uses --connect HOST:PORT), warms the cache with one stream of the
// range, then for each N opens N WebSocket connections with one stream each, all requested at
// the same instant, and measures per stream the time from its StreamRequest to its first Band,
// and over the run the bands and bytes received per second and the errors (failed connections,
// Error messages, streams that did not end with EndOfStream). Prints one table row per N.
//
// Usage: load_gen [--connect HOST:PORT] [--model ID] [--bands A..B (0..24)] [--encoding float32|float64|quantized16]
//                 [--streams 1,10,100,1000] [--threads N] [--server-workers N]

#include <sys/resource.h>
#include <sys/wait.h>
#include <poll.h>
#include <signal.h>
#include <spawn.h>
#include <unistd.h>

#include <algorithm>
#include <atomic>
#include <chrono>
#include <cstdio>
#include <cstdlib>
#include <memory>
#include <string>
#include <thread>
#include <vector>

#include <boost/asio/connect.hpp>
#include <boost/asio/io_context.hpp>
#include <boost/asio/ip/tcp.hpp>
#include <boost/asio/strand.hpp>
#include <boost/beast/core.hpp>
#include <boost/beast/websocket.hpp>

#include "chihat/v1/chihat.pb.h"

extern char** environ;

namespace {

namespace beast = boost::beast;
namespace websocket = beast::websocket;
namespace net = boost::asio;
using tcp = net::ip::tcp;
using Clock = std::chrono::steady_clock;

struct Options {
  std::string host = "127.0.0.1";
  std::string port;
  std::string model = "knight-1k";
  std::uint32_t first_band = 0, last_band = 24;
  chihat::v1::Encoding encoding = chihat::v1::ENCODING_FLOAT32;
  std::vector<int> streams = {1, 10, 100, 1000};
  int threads = 1;
  int server_workers = 2;
};

struct Run {
  std::atomic<int> handshakes{0};
  std::atomic<int> finished{0};
  std::atomic<int> errors{0};
  std::atomic<std::uint64_t> bands{0};
  std::atomic<std::uint64_t> bytes{0};
  Clock::time_point start{};
};

class Connection : public std::enable_shared_from_this<Connection> {
 public:
  Connection(net::io_context& ioc, Run& run, const Options& options)
      : resolver_(net::make_strand(ioc)), ws_(resolver_.get_executor()), run_(run), options_(options) {}

  void start(std::function<void()> on_handshake) {
    on_handshake_ = std::move(on_handshake);
    resolver_.async_resolve(options_.host, options_.port, [self = shared_from_this()](beast::error_code ec, tcp::resolver::results_type results) {
      if (ec) return self->fail();
      beast::get_lowest_layer(self->ws_).expires_after(std::chrono::seconds(30));
      beast::get_lowest_layer(self->ws_).async_connect(results, [self](beast::error_code cec, tcp::endpoint) {
        if (cec) return self->fail();
        beast::get_lowest_layer(self->ws_).expires_never();
        beast::error_code ignored;
        beast::get_lowest_layer(self->ws_).socket().set_option(tcp::no_delay(true), ignored);
        self->ws_.set_option(websocket::stream_base::timeout::suggested(beast::role_type::client));
        self->ws_.set_option(websocket::stream_base::decorator(
            [](websocket::request_type& r) { r.set(beast::http::field::sec_websocket_protocol, "chihat.v1"); }));
        self->ws_.read_message_max(64 << 20);
        self->ws_.async_handshake(self->options_.host + ":" + self->options_.port, "/v1/stream",
                                  [self](beast::error_code hec) {
                                    if (hec) return self->fail();
                                    self->run_.handshakes.fetch_add(1);
                                    auto notify = std::move(self->on_handshake_);
                                    self->on_handshake_ = nullptr;
                                    notify();
                                  });
      });
    });
  }

  // Sends the StreamRequest (on the connection's strand) and reads until the stream ends.
  void request() {
    net::post(ws_.get_executor(), [self = shared_from_this()] {
      chihat::v1::ClientMessage m;
      auto* r = m.mutable_stream_request();
      r->set_stream_id(1);
      r->set_model_id(self->options_.model);
      r->set_first_band(self->options_.first_band);
      r->set_last_band(self->options_.last_band);
      r->set_encoding(self->options_.encoding);
      self->out_ = m.SerializeAsString();
      self->ws_.binary(true);
      self->sent_ = Clock::now();
      self->ws_.async_write(net::buffer(self->out_), [self](beast::error_code ec, std::size_t) {
        if (ec) return self->fail();
        self->read();
      });
    });
  }

  double first_band_ms() const { return first_band_ms_; }
  bool done() const { return done_; }

  void close() {
    net::post(ws_.get_executor(), [self = shared_from_this()] {
      beast::error_code ignored;
      beast::get_lowest_layer(self->ws_).socket().close(ignored);
    });
  }

 private:
  void read() {
    ws_.async_read(buffer_, [self = shared_from_this()](beast::error_code ec, std::size_t bytes) {
      if (ec) return self->fail();
      chihat::v1::ServerMessage m;
      const auto data = self->buffer_.data();
      const bool parsed = m.ParseFromArray(data.data(), static_cast<int>(data.size()));
      self->buffer_.consume(self->buffer_.size());
      self->run_.bytes.fetch_add(bytes);
      if (!parsed) return self->fail();
      if (m.has_band()) {
        if (self->first_band_ms_ < 0) {
          self->first_band_ms_ = std::chrono::duration<double, std::milli>(Clock::now() - self->sent_).count();
        }
        self->run_.bands.fetch_add(1);
      } else if (m.has_error()) {
        return self->fail();
      } else if (m.has_end_of_stream()) {
        self->done_ = true;
        self->run_.finished.fetch_add(1);
        return;
      }
      self->read();
    });
  }

  void fail() {
    if (failed_ || done_) return;
    failed_ = true;
    run_.errors.fetch_add(1);
    run_.finished.fetch_add(1);
    if (on_handshake_) {
      // A connection that failed before its handshake still counts toward the barrier.
      auto notify = std::move(on_handshake_);
      on_handshake_ = nullptr;
      notify();
    }
  }

  tcp::resolver resolver_;
  websocket::stream<beast::tcp_stream> ws_;
  beast::flat_buffer buffer_;
  Run& run_;
  const Options& options_;
  std::function<void()> on_handshake_;
  std::string out_;
  Clock::time_point sent_{};
  double first_band_ms_ = -1;
  bool done_ = false;
  bool failed_ = false;
};

double percentile(std::vector<double> v, double p) {
  if (v.empty()) return 0;
  std::sort(v.begin(), v.end());
  const double rank = p * static_cast<double>(v.size() - 1);
  const auto lo = static_cast<std::size_t>(rank);
  const auto hi = std::min(lo + 1, v.size() - 1);
  return v[lo] + (v[hi] - v[lo]) * (rank - static_cast<double>(lo));
}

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
  for (int i = 0; i < n; ++i) connections.push_back(std::make_shared<Connection>(ioc, run, options));
  for (auto& c : connections) c->start(barrier);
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

// Resident and peak resident memory of a local process in MiB (VmRSS, VmHWM of /proc/PID/status);
// {-1, -1} when it is not ours to read (a --connect run).
std::pair<double, double> server_memory_mib(pid_t pid) {
  if (pid <= 0) return {-1, -1};
  std::FILE* f = std::fopen(("/proc/" + std::to_string(pid) + "/status").c_str(), "r");
  if (!f) return {-1, -1};
  double rss = -1, hwm = -1;
  char line[256];
  while (std::fgets(line, sizeof line, f)) {
    long kb = 0;
    if (std::sscanf(line, "VmRSS: %ld kB", &kb) == 1) rss = kb / 1024.0;
    if (std::sscanf(line, "VmHWM: %ld kB", &kb) == 1) hwm = kb / 1024.0;
  }
  std::fclose(f);
  return {rss, hwm};
}

// Starts chihat-server on port 0 and returns its pid and port (read from its one stdout line).
pid_t spawn_server(const Options& options, const std::string& models, int max_streams, std::string& port) {
  int out[2];
  if (pipe(out) != 0) return -1;
  posix_spawn_file_actions_t actions;
  posix_spawn_file_actions_init(&actions);
  posix_spawn_file_actions_adddup2(&actions, out[1], STDOUT_FILENO);
  posix_spawn_file_actions_addclose(&actions, out[0]);
  std::vector<std::string> args = {CHIHAT_SERVER_PATH,   "--models",      models,
                                   "--port",             "0",             "--log-level",
                                   "warn",               "--rate-limit",  "0",
                                   "--max-streams",      std::to_string(max_streams),
                                   "--max-connections",  std::to_string(max_streams + 16),
                                   "--workers",          std::to_string(options.server_workers),
                                   "--max-band",         std::to_string(std::max<std::uint32_t>(options.last_band, 16))};
  std::vector<char*> argv;
  for (auto& a : args) argv.push_back(a.data());
  argv.push_back(nullptr);
  pid_t pid = -1;
  if (posix_spawn(&pid, CHIHAT_SERVER_PATH, &actions, nullptr, argv.data(), environ) != 0) return -1;
  posix_spawn_file_actions_destroy(&actions);
  close(out[1]);
  std::string line;
  const auto deadline = Clock::now() + std::chrono::seconds(60);
  while (line.find('\n') == std::string::npos && Clock::now() < deadline) {
    pollfd p{out[0], POLLIN, 0};
    if (poll(&p, 1, 100) > 0) {
      char buf[256];
      const ssize_t got = read(out[0], buf, sizeof buf);
      if (got <= 0) break;
      line.append(buf, static_cast<std::size_t>(got));
    }
  }
  close(out[0]);
  const auto colon = line.rfind(':');
  if (line.rfind("listening on ", 0) != 0 || colon == std::string::npos) return -1;
  port = line.substr(colon + 1, line.find('\n') - colon - 1);
  return pid;
}

}  // namespace

int main(int argc, char** argv) {
  Options options;
  for (int i = 1; i < argc; ++i) {
    const std::string arg = argv[i];
    auto value = [&]() -> std::string {
      if (i + 1 >= argc) {
        std::fprintf(stderr, "load_gen: %s needs a value\n", arg.c_str());
        std::exit(2);
      }
      return argv[++i];
    };
    if (arg == "--connect") {
      const std::string v = value();
      const auto colon = v.rfind(':');
      options.host = v.substr(0, colon);
      options.port = v.substr(colon + 1);
    } else if (arg == "--model") {
      options.model = value();
    } else if (arg == "--bands") {
      const std::string v = value();
      const auto dots = v.find("..");
      options.first_band = static_cast<std::uint32_t>(std::stoul(v.substr(0, dots)));
      options.last_band = static_cast<std::uint32_t>(std::stoul(v.substr(dots + 2)));
    } else if (arg == "--encoding") {
      const std::string v = value();
      options.encoding = v == "float64"       ? chihat::v1::ENCODING_FLOAT64
                         : v == "quantized16" ? chihat::v1::ENCODING_QUANTIZED16
                                              : chihat::v1::ENCODING_FLOAT32;
    } else if (arg == "--streams") {
      options.streams.clear();
      std::string v = value();
      for (std::size_t start = 0; start < v.size();) {
        const auto comma = v.find(',', start);
        options.streams.push_back(std::stoi(v.substr(start, comma - start)));
        start = comma == std::string::npos ? v.size() : comma + 1;
      }
    } else if (arg == "--threads") {
      options.threads = std::max(1, std::stoi(value()));
    } else if (arg == "--server-workers") {
      options.server_workers = std::max(1, std::stoi(value()));
    } else {
      std::fprintf(stderr, "usage: load_gen [--connect HOST:PORT] [--model ID] [--bands A..B] [--encoding E] "
                           "[--streams 1,10,100,1000] [--threads N] [--server-workers N]\n");
      return arg == "-h" || arg == "--help" ? 0 : 2;
    }
  }
  // One descriptor per connection here and one in the server (which inherits the limit).
  rlimit fds{};
  getrlimit(RLIMIT_NOFILE, &fds);
  fds.rlim_cur = fds.rlim_max;
  setrlimit(RLIMIT_NOFILE, &fds);
  const int max_n = *std::max_element(options.streams.begin(), options.streams.end());
  pid_t server = -1;
  if (options.port.empty()) {
    server = spawn_server(options, std::string(CHIHAT_SOURCE_DIR) + "/tests/data/reference", max_n, options.port);
    if (server < 0) {
      std::fprintf(stderr, "load_gen: could not start %s\n", CHIHAT_SERVER_PATH);
      return 1;
    }
  }
  std::printf("load_gen: model %s, bands %u..%u, %s, server %s:%s (%d workers), %u cores, fd limit %llu\n",
              options.model.c_str(), options.first_band, options.last_band,
              chihat::v1::Encoding_Name(options.encoding).c_str(), options.host.c_str(), options.port.c_str(),
              options.server_workers, std::thread::hardware_concurrency(),
              static_cast<unsigned long long>(fds.rlim_cur));
  // Warm-up: computes the range once, so the runs measure serving from the cache.
  const auto warm = measure(options, 1);
  std::printf("warm-up (computing): first band %.1f ms, whole range %.2f s, %d error(s)\n\n", warm.ttfb_median,
              warm.wall_s, warm.errors);
  std::printf("| streams | first band median (ms) | first band p99 (ms) | bands/s | MB/s | errors | wall (s) | server RSS / peak (MiB) |\n");
  std::printf("|---:|---:|---:|---:|---:|---:|---:|---:|\n");
  for (int n : options.streams) {
    if (static_cast<rlim_t>(2 * n + 64) > fds.rlim_cur) {
      std::printf("| %d | skipped: needs ~%d descriptors, limit %llu | | | | | | |\n", n, 2 * n + 64,
                  static_cast<unsigned long long>(fds.rlim_cur));
      continue;
    }
    const Row row = measure(options, n);
    const auto [rss, peak] = server_memory_mib(server);
    std::printf("| %d | %.2f | %.2f | %.0f | %.1f | %d | %.2f | %.0f / %.0f |\n", row.streams, row.ttfb_median,
                row.ttfb_p99, row.bands_per_s, row.bytes_per_s / 1e6, row.errors, row.wall_s, rss, peak);
    std::fflush(stdout);
  }
  if (server > 0) {
    kill(server, SIGTERM);
    int status = 0;
    waitpid(server, &status, 0);
    std::printf("\nserver exit status %d after SIGTERM\n", WIFEXITED(status) ? WEXITSTATUS(status) : -1);
  }
  return 0;
}
