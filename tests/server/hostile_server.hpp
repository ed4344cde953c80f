#pragma once
// The hostile-network tests' tools (docs/RELIABILITY.md, "Bad input catalogue"): a raw TCP
// connection for hand-made HTTP and WebSocket frames, the process's resident memory, and
// HostileServer, a LiveServer whose after_row() is the check run after every row of the
// catalogue. One test thread each.

#include <gtest/gtest.h>

#include <poll.h>
#include <sys/socket.h>
#include <unistd.h>

#include <chrono>
#include <cmath>
#include <complex>
#include <cstdint>
#include <fstream>
#include <optional>
#include <string>
#include <vector>

#include <boost/asio/io_context.hpp>
#include <boost/asio/ip/tcp.hpp>
#include <boost/beast/core.hpp>
#include <boost/beast/http.hpp>

#include "chihat/bands/band_codec.hpp"
#include "live_server.hpp"
#include "net_test_client.hpp"
#include "server_test_support.hpp"

namespace chihat::server::test {

// A blocking TCP connection for hand-made HTTP (slow-loris, floods, oversize headers).
class RawTcp {
 public:
  // `source`: the local address to connect from (any 127.x.y.z works on Linux loopback), so that a
  // test can play a second client address; null: the kernel's choice (127.0.0.1).
  explicit RawTcp(std::uint16_t port, const char* source = nullptr) : socket_(ioc_) {
    if (source) {
      socket_.open(boost::asio::ip::tcp::v4(), error);
      if (!error) socket_.bind({boost::asio::ip::make_address(source), 0}, error);
      if (error) return;
    }
    socket_.connect({boost::asio::ip::make_address("127.0.0.1"), port}, error);
  }
  bool send(const std::string& bytes) {
    return ::send(socket_.native_handle(), bytes.data(), bytes.size(), MSG_NOSIGNAL) == static_cast<ssize_t>(bytes.size());
  }
  // Waits up to `timeout` for data or the end of the connection; what was read ("" at the end).
  // nullopt when nothing happened in time.
  std::optional<std::string> read_some(std::chrono::milliseconds timeout) {
    pollfd p{socket_.native_handle(), POLLIN, 0};
    if (::poll(&p, 1, static_cast<int>(timeout.count())) <= 0) return std::nullopt;
    char buf[4096];
    const ssize_t n = ::recv(socket_.native_handle(), buf, sizeof buf, 0);
    return n <= 0 ? std::string() : std::string(buf, static_cast<std::size_t>(n));
  }
  // Everything until the server closes (or `timeout`).
  std::string read_all(std::chrono::milliseconds timeout = kNetTimeout) {
    std::string out;
    const auto deadline = std::chrono::steady_clock::now() + timeout;
    while (std::chrono::steady_clock::now() < deadline) {
      auto some = read_some(std::chrono::duration_cast<std::chrono::milliseconds>(deadline - std::chrono::steady_clock::now()));
      if (!some || some->empty()) break;
      out += *some;
    }
    return out;
  }
  void close() {
    boost::beast::error_code ignored;
    socket_.close(ignored);
  }
  boost::beast::error_code error;

 private:
  boost::asio::io_context ioc_;
  boost::asio::ip::tcp::socket socket_;
};

// A masked client frame header (RFC 6455 §5.2) with a zero mask key, claiming `length` bytes.
inline std::string frame_header(std::uint8_t opcode, bool fin, std::uint64_t length) {
  std::string h;
  h += static_cast<char>((fin ? 0x80 : 0) | opcode);
  if (length < 126) {
    h += static_cast<char>(0x80 | length);
  } else if (length <= 0xFFFF) {
    h += static_cast<char>(0x80 | 126);
    h += static_cast<char>(length >> 8);
    h += static_cast<char>(length & 0xFF);
  } else {
    h += static_cast<char>(0x80 | 127);
    for (int shift = 56; shift >= 0; shift -= 8) h += static_cast<char>((length >> shift) & 0xFF);
  }
  return h + std::string(4, '\0');  // mask key 0: the payload goes as is
}

inline std::size_t resident_bytes() {
  std::ifstream in("/proc/self/statm");
  std::size_t pages = 0, resident = 0;
  in >> pages >> resident;
  return resident * static_cast<std::size_t>(sysconf(_SC_PAGESIZE));
}

class HostileServer {
 public:
  explicit HostileServer(ServerLimits limits = test_limits()) : server_(test_options(limits)) {
    auto cube = server_.service().catalog().find("unit-cube");
    for (int b = 0; b <= 3; ++b) expected_.push_back(library_band(*cube->mesh, cube->source.frame, b));
    scale_ = std::abs(expected_[0][0]);
  }
  std::uint16_t port() const { return server_.port(); }
  Service& service() { return server_.service(); }
  const ModelDirectory& dir() const { return server_.dir(); }

  // The check after every row: /healthz answers 200 and a fresh connection streams bands 0..3
  // of unit-cube, in order, equal to the library's values within 1e-13 · c_0.
  void after_row(const std::string& row) {
    SCOPED_TRACE("after row: " + row);
    ++rows_;
    const HttpResult health = http_request(port(), boost::beast::http::verb::get, "/healthz");
    ASSERT_FALSE(health.ec) << health.ec.message();
    EXPECT_EQ(health.status(), 200u);
    WsClient ws(port());
    ASSERT_TRUE(ws.open()) << ws.handshake_error.message();
    ASSERT_FALSE(ws.send(stream_request(77, "unit-cube", 0, 3)));
    int next = 0;
    for (;;) {
      auto m = ws.receive();
      ASSERT_TRUE(m.has_value()) << ws.last_error.message();
      if (m->has_model_info()) continue;
      if (m->has_end_of_stream()) break;
      ASSERT_TRUE(m->has_band()) << (m->has_error() ? m->error().message() : "unexpected message");
      const v1::Band& band = m->band();
      ASSERT_EQ(band.band(), static_cast<std::uint32_t>(next));
      auto values = decode_band(band.payload(), BandEncoding::kFloat64, next);
      ASSERT_TRUE(values.ok()) << values.error().message;
      ASSERT_EQ(values->size(), expected_[next].size());
      for (std::size_t j = 0; j < values->size(); ++j) {
        EXPECT_LE(std::abs((*values)[j] - expected_[next][j]), 1e-13 * scale_) << "band " << next << " #" << j;
      }
      ++next;
    }
    EXPECT_EQ(next, 4);
  }
  int rows() const { return rows_; }

 private:
  LiveServer server_;
  std::vector<std::vector<std::complex<double>>> expected_;
  double scale_ = 1;
  int rows_ = 0;
};

}  // namespace chihat::server::test
