// load_gen's shared parts (load_gen.hpp): the chihat.v1 client settings and messages of both
// modes' WebSocket clients, and the statistics.
#include "load_gen.hpp"

#include <algorithm>
#include <cstdio>

#include <boost/asio/strand.hpp>
#include <boost/beast/http.hpp>

namespace chihat::bench::load_gen {

StreamConnection::StreamConnection(net::io_context& ioc, const Options& options)
    : options_(options), ws_(net::make_strand(ioc)) {}

void StreamConnection::open(const tcp::endpoint& server, std::optional<net::ip::address> source,
                            std::chrono::seconds timeout) {
  if (source) {
    auto& socket = beast::get_lowest_layer(ws_).socket();
    beast::error_code ec;
    socket.open(server.protocol(), ec);
    if (!ec) socket.bind({*source, 0}, ec);
    if (ec) return on_failure("bind " + source->to_string() + ": " + ec.message());
  }
  beast::get_lowest_layer(ws_).expires_after(timeout);
  beast::get_lowest_layer(ws_).async_connect(server, [self = shared_from_this()](beast::error_code ec) {
    if (ec) return self->on_failure("connect: " + ec.message());
    auto& stream = beast::get_lowest_layer(self->ws_);
    stream.expires_never();
    // No Nagle delay, Beast's suggested client timeouts, the chihat.v1 subprotocol, frames up to
    // 64 MiB.
    beast::error_code ignored;
    stream.socket().set_option(tcp::no_delay(true), ignored);
    self->ws_.set_option(websocket::stream_base::timeout::suggested(beast::role_type::client));
    self->ws_.set_option(websocket::stream_base::decorator(
        [](websocket::request_type& r) { r.set(beast::http::field::sec_websocket_protocol, "chihat.v1"); }));
    self->ws_.read_message_max(64 << 20);
    self->ws_.async_handshake(self->options_.host + ":" + self->options_.port, "/v1/stream",
                              [self](beast::error_code hec) {
                                if (hec) return self->on_failure("handshake: " + hec.message());
                                self->on_open();
                              });
  });
}

void StreamConnection::send(const chihat::v1::ClientMessage& message) {
  net::post(ws_.get_executor(), [self = shared_from_this(), bytes = message.SerializeAsString()]() mutable {
    self->out_ = std::move(bytes);
    self->ws_.binary(true);
    self->ws_.async_write(net::buffer(self->out_), [self](beast::error_code ec, std::size_t) {
      if (ec) return self->on_failure("write: " + ec.message());
      self->read();
    });
  });
}

void StreamConnection::read() {
  ws_.async_read(buffer_, [self = shared_from_this()](beast::error_code ec, std::size_t bytes) {
    if (ec) return self->on_failure("read: " + ec.message());
    chihat::v1::ServerMessage m;
    const auto data = self->buffer_.data();
    const bool parsed = m.ParseFromArray(data.data(), static_cast<int>(data.size()));
    self->buffer_.consume(self->buffer_.size());
    if (!parsed) return self->on_failure("unparsable message");
    if (self->on_message(m, bytes)) self->read();
  });
}

void StreamConnection::close() {
  net::post(ws_.get_executor(), [self = shared_from_this()] {
    beast::error_code ignored;
    beast::get_lowest_layer(self->ws_).socket().close(ignored);
  });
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
