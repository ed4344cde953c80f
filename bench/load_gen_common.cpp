// load_gen's shared parts (load_gen.hpp): the chihat.v1 client settings and messages of both
// modes' WebSocket clients, and the statistics.
#include "load_gen.hpp"

#include <algorithm>
#include <cstdio>

#include <boost/beast/http.hpp>

namespace chihat::bench::load_gen {

void configure_client(websocket::stream<beast::tcp_stream>& ws) {
  beast::error_code ignored;
  beast::get_lowest_layer(ws).socket().set_option(tcp::no_delay(true), ignored);
  ws.set_option(websocket::stream_base::timeout::suggested(beast::role_type::client));
  ws.set_option(websocket::stream_base::decorator(
      [](websocket::request_type& r) { r.set(beast::http::field::sec_websocket_protocol, "chihat.v1"); }));
  ws.read_message_max(64 << 20);
}

chihat::v1::ClientMessage band_request(const Options& options, std::uint32_t stream_id, std::uint64_t rate) {
  chihat::v1::ClientMessage m;
  auto* r = m.mutable_stream_request();
  r->set_stream_id(stream_id);
  r->set_model_id(options.model);
  r->set_first_band(options.first_band);
  r->set_last_band(options.last_band);
  r->set_encoding(options.encoding);
  r->set_max_bytes_per_second(rate);
  return m;
}

std::optional<chihat::v1::ServerMessage> take_message(beast::flat_buffer& buffer) {
  chihat::v1::ServerMessage m;
  const auto data = buffer.data();
  const bool parsed = m.ParseFromArray(data.data(), static_cast<int>(data.size()));
  buffer.consume(buffer.size());
  if (!parsed) return std::nullopt;
  return m;
}

double percentile(std::vector<double> v, double p) {
  if (v.empty()) return 0;
  std::sort(v.begin(), v.end());
  const double rank = p * static_cast<double>(v.size() - 1);
  const auto lo = static_cast<std::size_t>(rank);
  const auto hi = std::min(lo + 1, v.size() - 1);
  return v[lo] + (v[hi] - v[lo]) * (rank - static_cast<double>(lo));
}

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

}  // namespace chihat::bench::load_gen
