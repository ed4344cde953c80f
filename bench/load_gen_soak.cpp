// load_gen's soak mode (--soak SECONDS, scripts/soak; the usage is at the top of load_gen.cpp):
// N clients stream the range again and again while a connection flood and an HTTP flood from
// other loopback addresses run, and the run reports time to first band, bands/s before and
// during the flood, the floods' outcomes, errors, the server's memory and the load average.

#include <cstdio>
#include <cstdlib>
#include <functional>
#include <map>
#include <memory>
#include <mutex>
#include <string>
#include <thread>
#include <vector>

#include <boost/asio/io_context.hpp>
#include <boost/asio/ip/tcp.hpp>
#include <boost/asio/steady_timer.hpp>
#include <boost/asio/strand.hpp>
#include <boost/beast/core.hpp>
#include <boost/beast/http.hpp>
#include <boost/beast/websocket.hpp>

#include "load_gen.hpp"

namespace chihat::bench::load_gen {
namespace {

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
class SoakClient : public StreamConnection {
 public:
  SoakClient(net::io_context& ioc, Soak& soak, const Options& options) : StreamConnection(ioc, options), soak_(soak) {}

  // (seconds into the run when the StreamRequest left, its time to first band in ms)
  const std::vector<std::pair<float, float>>& ttfb_ms() const { return ttfb_ms_; }

 private:
  void on_open() override {
    soak_.connected.fetch_add(1);
    request();
  }

  void request() {
    if (soak_.stop.load()) return;
    sent_ = Clock::now();
    first_ = true;
    send(band_request(options_, ++stream_id_, options_.stream_rate));
  }

  bool on_message(const chihat::v1::ServerMessage& m, std::size_t) override {
    if (m.has_band()) {
      if (first_) {
        first_ = false;
        ttfb_ms_.emplace_back(static_cast<float>(std::chrono::duration<double>(sent_ - soak_.start).count()),
                              static_cast<float>(std::chrono::duration<double, std::milli>(Clock::now() - sent_).count()));
      }
      soak_.band();
    } else if (m.has_error()) {
      on_failure("Error " + chihat::v1::ErrorCode_Name(m.error().code()) + ": " + m.error().message());
      return false;
    } else if (m.has_end_of_stream()) {
      soak_.streams_done.fetch_add(1);
      request();
      return false;
    }
    return true;
  }

  void on_failure(const std::string& what) override {
    if (!soak_.stop.load()) soak_.error(what);
  }

  Soak& soak_;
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

}  // namespace

int run_soak(const Options& options, pid_t server) {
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
    clients.push_back(std::make_shared<SoakClient>(ioc, soak, options));
    clients.back()->open(endpoint, client_address(i / 4, 1), std::chrono::seconds(60));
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

}  // namespace chihat::bench::load_gen
