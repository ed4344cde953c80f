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
#include <sys/wait.h>
#include <poll.h>
#include <signal.h>
#include <spawn.h>
#include <unistd.h>

#include <algorithm>
#include <array>
#include <atomic>
#include <chrono>
#include <cmath>
#include <cstdio>
#include <cstdlib>
#include <functional>
#include <map>
#include <memory>
#include <mutex>
#include <string>
#include <thread>
#include <vector>

#include <boost/asio/connect.hpp>
#include <boost/asio/io_context.hpp>
#include <boost/asio/ip/tcp.hpp>
#include <boost/asio/strand.hpp>
#include <boost/beast/core.hpp>
#include <boost/beast/http.hpp>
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
  // Soak mode (0: the table of --streams).
  int soak_seconds = 0;
  int clients = 500;
  std::uint64_t stream_rate = 96 * 1024;  // payload bytes/s per soak stream
  double flood_at = -1, flood_seconds = -1;  // seconds; < 0: 40 % and 20 % of the run
  int flood_connections_per_s = 1000;
  int http_flood_connections = 16;  // concurrent HTTP flooders, each one request per connection
  double rate_limit = 50, rate_burst = 200;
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
pid_t spawn_server(const Options& options, const std::string& models, int max_streams, std::string& port,
                   const std::vector<std::string>& extra = {}) {
  int out[2];
  if (pipe(out) != 0) return -1;
  posix_spawn_file_actions_t actions;
  posix_spawn_file_actions_init(&actions);
  posix_spawn_file_actions_adddup2(&actions, out[1], STDOUT_FILENO);
  posix_spawn_file_actions_addclose(&actions, out[0]);
  std::vector<std::string> args = {CHIHAT_SERVER_PATH,   "--models",      models,
                                   "--port",             "0",             "--log-level",
                                   "warn",               "--workers",     std::to_string(options.server_workers),
                                   "--max-band",         std::to_string(std::max<std::uint32_t>(options.last_band, 16))};
  if (extra.empty()) {
    for (const char* a : {"--rate-limit", "0", "--max-streams"}) args.emplace_back(a);
    args.push_back(std::to_string(max_streams));
    args.emplace_back("--max-connections");
    args.push_back(std::to_string(max_streams + 16));
  } else {
    args.insert(args.end(), extra.begin(), extra.end());  // CLI11 refuses a flag given twice
  }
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


// ---- soak mode ----------------------------------------------------------------------------------

double load_average_1min() {
  std::FILE* f = std::fopen("/proc/loadavg", "r");
  double one = -1;
  if (f) {
    if (std::fscanf(f, "%lf", &one) != 1) one = -1;
    std::fclose(f);
  }
  return one;
}

struct Soak {
  explicit Soak(int seconds) : bands_per_second(static_cast<std::size_t>(seconds) + 2) {}
  Clock::time_point start{};
  std::atomic<bool> stop{false};
  std::atomic<bool> flood_over{false};
  std::atomic<bool> http_flood_over{false};
  std::vector<std::atomic<std::uint64_t>> bands_per_second;  // soak streams' bands by second of the run
  std::atomic<int> connected{0};
  std::atomic<int> errors{0};
  std::atomic<std::uint64_t> streams_done{0};
  std::mutex error_mutex;
  std::map<std::string, int> error_kinds;
  // Flood outcomes, by kind: "200" (admitted, held), "503", "429", "closed" (connection reset
  // or closed before a response), "connect" (connect failed).
  std::mutex flood_mutex;
  std::map<std::string, std::uint64_t> connection_flood, http_flood;

  void error(const std::string& kind) {
    errors.fetch_add(1);
    std::lock_guard lock(error_mutex);
    ++error_kinds[kind];
  }
  void count(std::map<std::string, std::uint64_t>& m, const std::string& kind) {
    std::lock_guard lock(flood_mutex);
    ++m[kind];
  }
  void band() {
    const auto second = static_cast<std::size_t>(std::chrono::duration<double>(Clock::now() - start).count());
    if (second < bands_per_second.size()) bands_per_second[second].fetch_add(1, std::memory_order_relaxed);
  }
};

net::ip::address client_address(int i, int third_octet) {
  // 127.T.(i / 250).(i % 250 + 2): as many source addresses as needed, all loopback.
  return net::ip::make_address_v4(static_cast<net::ip::address_v4::uint_type>(
      (127u << 24) | (static_cast<unsigned>(third_octet) << 16) | ((static_cast<unsigned>(i) / 250) << 8) |
      (static_cast<unsigned>(i) % 250 + 2)));
}

// One soak client: a WebSocket that streams the range, again and again, until told to stop.
class SoakClient : public std::enable_shared_from_this<SoakClient> {
 public:
  SoakClient(net::io_context& ioc, Soak& soak, const Options& options, net::ip::address source)
      : ws_(net::make_strand(ioc)), soak_(soak), options_(options), source_(source) {}

  void start(const tcp::endpoint& server) {
    auto& socket = beast::get_lowest_layer(ws_).socket();
    beast::error_code ec;
    socket.open(tcp::v4(), ec);
    if (!ec) socket.bind({source_, 0}, ec);
    if (ec) return soak_.error("bind " + source_.to_string() + ": " + ec.message());
    beast::get_lowest_layer(ws_).expires_after(std::chrono::seconds(60));
    beast::get_lowest_layer(ws_).async_connect(server, [self = shared_from_this()](beast::error_code cec) {
      if (cec) return self->soak_.error("connect: " + cec.message());
      beast::get_lowest_layer(self->ws_).expires_never();
      beast::error_code ignored;
      beast::get_lowest_layer(self->ws_).socket().set_option(tcp::no_delay(true), ignored);
      self->ws_.set_option(websocket::stream_base::timeout::suggested(beast::role_type::client));
      self->ws_.set_option(websocket::stream_base::decorator(
          [](websocket::request_type& r) { r.set(beast::http::field::sec_websocket_protocol, "chihat.v1"); }));
      self->ws_.read_message_max(64 << 20);
      self->ws_.async_handshake(self->options_.host + ":" + self->options_.port, "/v1/stream",
                                [self](beast::error_code hec) {
                                  if (hec) return self->soak_.error("handshake: " + hec.message());
                                  self->soak_.connected.fetch_add(1);
                                  self->request();
                                });
    });
  }

  void close() {
    net::post(ws_.get_executor(), [self = shared_from_this()] {
      beast::error_code ignored;
      beast::get_lowest_layer(self->ws_).socket().close(ignored);
    });
  }
  // (seconds into the run when the StreamRequest left, its time to first band in ms)
  const std::vector<std::pair<float, float>>& ttfb_ms() const { return ttfb_ms_; }

 private:
  void request() {
    if (soak_.stop.load()) return;
    chihat::v1::ClientMessage m;
    auto* r = m.mutable_stream_request();
    r->set_stream_id(++stream_id_);
    r->set_model_id(options_.model);
    r->set_first_band(options_.first_band);
    r->set_last_band(options_.last_band);
    r->set_encoding(options_.encoding);
    r->set_max_bytes_per_second(options_.stream_rate);
    out_ = m.SerializeAsString();
    ws_.binary(true);
    sent_ = Clock::now();
    first_ = true;
    ws_.async_write(net::buffer(out_), [self = shared_from_this()](beast::error_code ec, std::size_t) {
      if (ec) return self->failed("write: " + ec.message());
      self->read();
    });
  }

  void read() {
    ws_.async_read(buffer_, [self = shared_from_this()](beast::error_code ec, std::size_t) {
      if (ec) return self->failed("read: " + ec.message());
      chihat::v1::ServerMessage m;
      const auto data = self->buffer_.data();
      const bool parsed = m.ParseFromArray(data.data(), static_cast<int>(data.size()));
      self->buffer_.consume(self->buffer_.size());
      if (!parsed) return self->failed("unparsable message");
      if (m.has_band()) {
        if (self->first_) {
          self->first_ = false;
          self->ttfb_ms_.emplace_back(
              static_cast<float>(std::chrono::duration<double>(self->sent_ - self->soak_.start).count()),
              static_cast<float>(std::chrono::duration<double, std::milli>(Clock::now() - self->sent_).count()));
        }
        self->soak_.band();
      } else if (m.has_error()) {
        return self->failed("Error " + chihat::v1::ErrorCode_Name(m.error().code()) + ": " + m.error().message());
      } else if (m.has_end_of_stream()) {
        self->soak_.streams_done.fetch_add(1);
        return self->request();
      }
      self->read();
    });
  }

  void failed(const std::string& what) {
    if (!soak_.stop.load()) soak_.error(what);
  }

  websocket::stream<beast::tcp_stream> ws_;
  beast::flat_buffer buffer_;
  Soak& soak_;
  const Options& options_;
  net::ip::address source_;
  std::string out_;
  std::uint32_t stream_id_ = 0;
  Clock::time_point sent_{};
  bool first_ = true;
  std::vector<std::pair<float, float>> ttfb_ms_;
};

// One flood connection: GET `target`, records the status; admitted ones stay open until the
// flood ends when `hold`, else the next request goes on a new connection (`again`).
class FloodConnection : public std::enable_shared_from_this<FloodConnection> {
 public:
  FloodConnection(net::io_context& ioc, Soak& soak, std::map<std::string, std::uint64_t>& outcomes,
                  net::ip::address source, std::string target, bool hold, std::function<void()> again)
      : stream_(net::make_strand(ioc)),
        soak_(soak),
        outcomes_(outcomes),
        source_(source),
        target_(std::move(target)),
        hold_(hold),
        again_(std::move(again)) {}

  void start(const tcp::endpoint& server) {
    auto& socket = stream_.socket();
    beast::error_code ec;
    socket.open(tcp::v4(), ec);
    if (!ec) socket.set_option(net::socket_base::reuse_address(true), ec);
    if (!ec) socket.bind({source_, 0}, ec);
    if (ec) return done("connect");
    stream_.expires_after(std::chrono::seconds(10));
    stream_.async_connect(server, [self = shared_from_this()](beast::error_code cec) {
      if (cec) return self->done("connect");
      self->request_.method(beast::http::verb::get);
      self->request_.target(self->target_);
      self->request_.version(11);
      self->request_.set(beast::http::field::host, "127.0.0.1");
      beast::http::async_write(self->stream_, self->request_, [self](beast::error_code wec, std::size_t) {
        if (wec) return self->done("closed");
        beast::http::async_read(self->stream_, self->buffer_, self->response_, [self](beast::error_code rec, std::size_t) {
          if (rec) return self->done("closed");
          const std::string status = std::to_string(self->response_.result_int());
          if (self->hold_ && self->response_.result_int() == 200 && !self->soak_.flood_over.load()) {
            self->soak_.count(self->outcomes_, status);
            self->stream_.expires_never();
            return self->wait_for_end();
          }
          self->done(status);
        });
      });
    });
  }

 private:
  void wait_for_end() {
    // Holds the admitted connection (a slot of --max-connections) until the flood is over.
    auto timer = std::make_shared<net::steady_timer>(stream_.get_executor(), std::chrono::milliseconds(100));
    timer->async_wait([self = shared_from_this(), timer](beast::error_code) {
      if (!self->soak_.flood_over.load()) return self->wait_for_end();
      beast::error_code ignored;
      self->stream_.socket().shutdown(tcp::socket::shutdown_both, ignored);
      self->stream_.close();
    });
  }
  void done(const std::string& outcome) {
    soak_.count(outcomes_, outcome);
    beast::error_code ignored;
    stream_.socket().close(ignored);
    if (again_ && !soak_.http_flood_over.load()) net::post(stream_.get_executor(), again_);
  }

  beast::tcp_stream stream_;
  Soak& soak_;
  std::map<std::string, std::uint64_t>& outcomes_;
  net::ip::address source_;
  std::string target_;
  bool hold_;
  std::function<void()> again_;
  beast::http::request<beast::http::empty_body> request_;
  beast::flat_buffer buffer_;
  beast::http::response<beast::http::string_body> response_;
};

std::string outcomes_text(const std::map<std::string, std::uint64_t>& m) {
  std::string s;
  for (const auto& [k, v] : m) s += (s.empty() ? "" : ", ") + k + ": " + std::to_string(v);
  return s.empty() ? "none" : s;
}

// GET http://host:port/metrics from 127.0.0.1 (its own rate bucket), after the flood.
std::string fetch_metrics(const Options& options) {
  net::io_context ioc;
  beast::tcp_stream stream(ioc);
  beast::error_code ec;
  stream.expires_after(std::chrono::seconds(10));
  stream.connect(tcp::endpoint(net::ip::make_address(options.host), static_cast<unsigned short>(std::stoi(options.port))), ec);
  if (ec) return {};
  beast::http::request<beast::http::empty_body> request{beast::http::verb::get, "/metrics", 11};
  request.set(beast::http::field::host, options.host);
  beast::http::write(stream, request, ec);
  if (ec) return {};
  beast::flat_buffer buffer;
  beast::http::response<beast::http::string_body> response;
  beast::http::read(stream, buffer, response, ec);
  return ec ? std::string() : response.body();
}

double metric_value(const std::string& text, const std::string& name) {
  for (std::size_t at = text.find(name + " "); at != std::string::npos; at = text.find(name + " ", at + 1)) {
    if (at == 0 || text[at - 1] == '\n') return std::atof(text.c_str() + at + name.size() + 1);
  }
  return -1;
}

int run_soak(Options& options, pid_t server) {
  const int seconds = options.soak_seconds;
  const double flood_at = options.flood_at >= 0 ? options.flood_at : 0.4 * seconds;
  const double flood_seconds = options.flood_seconds >= 0 ? options.flood_seconds : 0.2 * seconds;
  const tcp::endpoint endpoint(net::ip::make_address(options.host), static_cast<unsigned short>(std::stoi(options.port)));
  Soak soak(seconds);
  net::io_context ioc;
  auto work = net::make_work_guard(ioc);
  std::vector<std::thread> threads;
  for (int i = 0; i < options.threads; ++i) threads.emplace_back([&] { ioc.run(); });

  std::printf("soak: %d clients, %d s, stream rate %llu B/s each, flood at %.0f s for %.0f s "
              "(%d new connections/s, %d HTTP flooders), load average %.2f\n",
              options.clients, seconds, static_cast<unsigned long long>(options.stream_rate), flood_at, flood_seconds,
              options.flood_connections_per_s, options.http_flood_connections, load_average_1min());
  std::fflush(stdout);
  soak.start = Clock::now();
  std::vector<std::shared_ptr<SoakClient>> clients;
  for (int i = 0; i < options.clients; ++i) {
    // Several clients per source address (a browser tab each, behind one NAT, say).
    clients.push_back(std::make_shared<SoakClient>(ioc, soak, options, client_address(i / 4, 1)));
    clients.back()->start(endpoint);
  }

  double peak_rss = 0, last_rss = 0, max_load = 0;
  std::vector<double> rss_by_second;
  bool flooding = false;
  std::function<void(int)> http_flooder;
  std::atomic<int> flood_serial{0};
  http_flooder = [&](int k) {
    if (soak.http_flood_over.load()) return;
    // One source address for all flooders: one client far beyond its rate limit.
    auto c = std::make_shared<FloodConnection>(ioc, soak, soak.http_flood, client_address(0, 3), "/v1/models", false,
                                               [&, k] { http_flooder(k); });
    c->start(endpoint);
  };
  for (int second = 0; second < seconds; ++second) {
    const auto tick = soak.start + std::chrono::seconds(second + 1);
    // Within the flood window, open new connections at the given rate in 10 ms slices.
    while (Clock::now() < tick) {
      const double t = std::chrono::duration<double>(Clock::now() - soak.start).count();
      if (!flooding && t >= flood_at && flood_seconds > 0) {
        flooding = true;
        for (int k = 0; k < options.http_flood_connections; ++k) http_flooder(k);
      }
      // First half of the window: HTTP requests beyond the rate limit (429); second half: new
      // connections beyond the connection limit (503). Together they would only show 503s, the
      // held connections leaving the HTTP flooders no slot to be rate-limited in.
      if (flooding && t >= flood_at + flood_seconds / 2) soak.http_flood_over.store(true);
      if (flooding && t >= flood_at + flood_seconds && !soak.flood_over.load()) soak.flood_over.store(true);
      if (flooding && soak.http_flood_over.load() && !soak.flood_over.load()) {
        for (int k = 0; k < std::max(1, options.flood_connections_per_s / 100); ++k) {
          auto c = std::make_shared<FloodConnection>(ioc, soak, soak.connection_flood,
                                                     client_address(flood_serial.fetch_add(1) % 1000, 2), "/healthz",
                                                     true, nullptr);
          c->start(endpoint);
        }
      }
      std::this_thread::sleep_for(std::chrono::milliseconds(10));
    }
    const auto [rss, hwm] = server_memory_mib(server);
    last_rss = rss;
    peak_rss = std::max(peak_rss, hwm);
    rss_by_second.push_back(rss);
    max_load = std::max(max_load, load_average_1min());
    if ((second + 1) % 10 == 0) {
      std::printf("  t=%3d s: %d/%d clients connected, %llu streams done, %llu bands in the last second, "
                  "server RSS %.0f MiB, errors %d\n",
                  second + 1, soak.connected.load(), options.clients,
                  static_cast<unsigned long long>(soak.streams_done.load()),
                  static_cast<unsigned long long>(soak.bands_per_second[static_cast<std::size_t>(second)].load()), rss,
                  soak.errors.load());
      std::fflush(stdout);
    }
  }
  soak.http_flood_over.store(true);
  soak.flood_over.store(true);
  soak.stop.store(true);
  const int connected = soak.connected.load();
  std::this_thread::sleep_for(std::chrono::milliseconds(300));  // let held flood connections close
  const std::string metrics = options.port.empty() ? std::string() : fetch_metrics(options);
  for (auto& c : clients) c->close();
  work.reset();
  ioc.stop();
  for (auto& t : threads) t.join();

  std::vector<double> ttfb, ttfb_flood;
  for (auto& c : clients) {
    for (const auto& [t, v] : c->ttfb_ms()) {
      ttfb.push_back(v);
      if (t >= flood_at && t < flood_at + flood_seconds) ttfb_flood.push_back(v);
    }
  }
  auto rate = [&](double from, double to) {
    // Mean bands/s over whole seconds in [from, to).
    std::uint64_t n = 0;
    int counted = 0;
    for (auto s = static_cast<int>(std::ceil(from)); s + 1 <= static_cast<int>(to); ++s) {
      n += soak.bands_per_second[static_cast<std::size_t>(s)].load();
      ++counted;
    }
    return counted ? static_cast<double>(n) / counted : 0.0;
  };
  // "Before": a window as long as the flood ending at its start, after the ramp-up (the first 5 s).
  const double before_from = std::max(5.0, flood_at - flood_seconds);
  const double before = rate(before_from, flood_at);
  const double during = rate(flood_at, flood_at + flood_seconds);
  std::printf("\n| clients | seconds | streams done | TTFB median (ms) | TTFB p99 (ms) | bands/s before flood | "
              "bands/s during flood | during/before | errors | server RSS end / peak (MiB) | max load avg (1 min) |\n");
  std::printf("|---:|---:|---:|---:|---:|---:|---:|---:|---:|---:|---:|\n");
  std::printf("| %d | %d | %llu | %.2f | %.2f | %.0f | %.0f | %.2f | %d | %.0f / %.0f | %.2f |\n", connected, seconds,
              static_cast<unsigned long long>(soak.streams_done.load()), percentile(ttfb, 0.5),
              percentile(ttfb, 0.99), before, during, before > 0 ? during / before : 0.0, soak.errors.load(), last_rss,
              peak_rss, max_load);
  std::printf("\ntime to first band of the streams requested during the flood: median %.2f ms, p99 %.2f ms (%zu streams)\n",
              percentile(ttfb_flood, 0.5), percentile(ttfb_flood, 0.99), ttfb_flood.size());
  std::printf("connection flood (GET /healthz on new connections, admitted ones held): %s\n",
              outcomes_text(soak.connection_flood).c_str());
  std::printf("HTTP flood (GET /v1/models, %d flooders from one address, one request per connection): %s\n",
              options.http_flood_connections, outcomes_text(soak.http_flood).c_str());
  if (!metrics.empty()) {
    std::printf("server: connections refused %.0f, rate limited %.0f, clients dropped %.0f, streams refused %.0f, "
                "bands sent %.0f\n",
                metric_value(metrics, "chihat_connections_refused_total"),
                metric_value(metrics, "chihat_rate_limited_total"), metric_value(metrics, "chihat_clients_dropped_total"),
                metric_value(metrics, "chihat_streams_refused_total"), metric_value(metrics, "chihat_bands_sent_total"));
  }
  {
    std::lock_guard lock(soak.error_mutex);
    for (const auto& [kind, n] : soak.error_kinds) std::printf("error: %d x %s\n", n, kind.c_str());
  }
  return soak.errors.load() == 0 && connected == options.clients ? 0 : 1;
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
    } else if (arg == "--soak") {
      options.soak_seconds = std::max(1, std::stoi(value()));
    } else if (arg == "--clients") {
      options.clients = std::max(1, std::stoi(value()));
    } else if (arg == "--stream-rate") {
      options.stream_rate = std::stoull(value());
    } else if (arg == "--flood-at") {
      options.flood_at = std::stod(value());
    } else if (arg == "--flood-seconds") {
      options.flood_seconds = std::stod(value());
    } else if (arg == "--flood-connections-per-s") {
      options.flood_connections_per_s = std::max(0, std::stoi(value()));
    } else if (arg == "--http-flooders") {
      options.http_flood_connections = std::max(0, std::stoi(value()));
    } else if (arg == "--rate-limit") {
      options.rate_limit = std::stod(value());
    } else {
      std::fprintf(stderr, "usage: load_gen [--connect HOST:PORT] [--model ID] [--bands A..B] [--encoding E] "
                           "[--streams 1,10,100,1000] [--threads N] [--server-workers N]\n"
                           "       load_gen --soak SECONDS [--clients N] [--stream-rate B/s] [--flood-at S] "
                           "[--flood-seconds S] [--flood-connections-per-s N] [--http-flooders N] [--rate-limit R]\n");
      return arg == "-h" || arg == "--help" ? 0 : 2;
    }
  }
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
  pid_t server = -1;
  if (options.port.empty()) {
    server = spawn_server(options, std::string(CHIHAT_SOURCE_DIR) + "/tests/data/reference", max_n, options.port,
                          soak_flags);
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
  if (options.soak_seconds > 0) {
    const int status = run_soak(options, server);
    if (server > 0) {
      kill(server, SIGTERM);
      int exit_status = 0;
      waitpid(server, &exit_status, 0);
      std::printf("\nserver exit status %d after SIGTERM\n", WIFEXITED(exit_status) ? WEXITSTATUS(exit_status) : -1);
    }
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
