#pragma once
// The server tests' in-process server: chihat's Service and Server over a fresh ModelDirectory
// on 127.0.0.1:0 with two I/O threads, run on a thread of its own until stop() (or the
// destructor), and what the tests read back from it: every stream of one connection collected
// until it ends, bands decoded, values held against the library's. One test thread drives each
// LiveServer; the server's own threads are its business.

#include <gtest/gtest.h>

#include <algorithm>
#include <chrono>
#include <complex>
#include <cstdint>
#include <map>
#include <memory>
#include <optional>
#include <thread>
#include <vector>

#include "chihat/bands/band_codec.hpp"
#include "chihat/v1/chihat.pb.h"
#include "chihat/wire/codes.hpp"
#include "net/server.hpp"
#include "net_test_client.hpp"
#include "server_test_support.hpp"

namespace chihat::server::test {

struct StreamLog {
  std::optional<v1::ModelInfo> info;
  std::vector<v1::Band> bands;
  std::optional<v1::EndOfStream> end;
  std::optional<v1::Error> error;
  bool finished() const { return end.has_value() || error.has_value(); }
};

// Reads messages until every stream of `ids` has ended (EndOfStream or an Error carrying its
// id). ModelInfo messages are attributed to the stream opened next in `ids` order.
inline std::map<std::uint32_t, StreamLog> collect(WsClient& client, std::vector<std::uint32_t> ids,
                                           std::vector<v1::Error>* stray_errors = nullptr) {
  std::map<std::uint32_t, StreamLog> logs;
  std::size_t infos = 0;
  auto all_done = [&] {
    return std::all_of(ids.begin(), ids.end(), [&](std::uint32_t id) { return logs[id].finished(); });
  };
  while (!all_done()) {
    auto message = client.receive();
    if (!message) {
      ADD_FAILURE() << "connection ended: " << client.last_error.message();
      break;
    }
    switch (message->kind_case()) {
      case v1::ServerMessage::kModelInfo:
        if (infos < ids.size()) logs[ids[infos++]].info = message->model_info();
        break;
      case v1::ServerMessage::kBand:
        logs[message->band().stream_id()].bands.push_back(message->band());
        break;
      case v1::ServerMessage::kEndOfStream:
        logs[message->end_of_stream().stream_id()].end = message->end_of_stream();
        break;
      case v1::ServerMessage::kError:
        if (message->error().has_stream_id()) {
          logs[message->error().stream_id()].error = message->error();
        } else if (stray_errors) {
          stray_errors->push_back(message->error());
        } else {
          ADD_FAILURE() << "error without stream id: " << message->error().message();
        }
        break;
      default:
        ADD_FAILURE() << "unexpected message";
    }
  }
  return logs;
}

// The server computes whole-model bands with the vectorised surface engine, equal to the fan of
// fourier_coefficients to rounding: within 1e-13 of c_0 = V/L³ (exact_frame_engine.hpp).
inline void expect_library_values(const std::vector<std::complex<double>>& got,
                           const std::vector<std::complex<double>>& expected, double scale, int band) {
  ASSERT_EQ(got.size(), expected.size()) << "band " << band;
  for (std::size_t j = 0; j < got.size(); ++j) {
    EXPECT_LE(std::abs(got[j] - expected[j]), 1e-13 * scale) << "band " << band << " #" << j;
  }
}

inline std::vector<std::complex<double>> decoded(const v1::Band& band) {
  auto encoding = wire::encoding_from_proto(band.encoding());
  EXPECT_TRUE(encoding.ok());
  auto values = decode_band(band.payload(), *encoding, static_cast<int>(band.band()));
  EXPECT_TRUE(values.ok()) << (values ? "" : values.error().message);
  return values ? *values : std::vector<std::complex<double>>{};
}

class LiveServer {
 public:
  explicit LiveServer(ServiceOptions options = test::test_options()) {
    service_ = test::make_service(dir_, std::move(options));
    ListenOptions listen;
    listen.address = "127.0.0.1";
    listen.port = 0;
    listen.io_threads = 2;
    listen.handle_signals = false;
    server_ = std::make_unique<Server>(*service_, listen);
    auto started = server_->start();
    EXPECT_TRUE(started.ok()) << (started ? "" : started.error().message);
    thread_ = std::thread([this] { server_->run(); });
  }
  ~LiveServer() { stop(); }

  // Requests the shutdown and waits for run() to return; the time it took.
  std::chrono::milliseconds stop() {
    if (!thread_.joinable()) return {};
    const auto start = std::chrono::steady_clock::now();
    server_->request_shutdown();
    thread_.join();
    return std::chrono::duration_cast<std::chrono::milliseconds>(std::chrono::steady_clock::now() - start);
  }
  std::uint16_t port() const { return server_->port(); }
  Service& service() { return *service_; }
  const ModelDirectory& dir() const { return dir_; }

 private:
  ModelDirectory dir_;
  std::unique_ptr<Service> service_;
  std::unique_ptr<Server> server_;
  std::thread thread_;
};

}  // namespace chihat::server::test
