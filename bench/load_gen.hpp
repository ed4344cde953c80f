#pragma once
// load_gen's parts shared by its two modes (load_gen.cpp: the table of --streams and main;
// load_gen_soak.cpp: --soak): the options, the chihat.v1 client settings and messages both
// modes' WebSocket clients use, and the statistics. One process; the Options are read-only once
// parsed, shared by every client thread.

#include <sys/types.h>

#include <chrono>
#include <memory>
#include <cstdint>
#include <optional>
#include <string>
#include <utility>
#include <vector>

#include <boost/beast/core.hpp>
#include <boost/beast/websocket.hpp>

#include "chihat/v1/chihat.pb.h"

namespace chihat::bench::load_gen {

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

// A StreamRequest for the options' model, band range and encoding (rate 0: the server's default).
chihat::v1::ClientMessage band_request(const Options& options, std::uint32_t stream_id, std::uint64_t rate = 0);

// One chihat.v1 WebSocket client, asynchronous on its own strand: the one connect-and-stream path
// of both modes. open() connects to `server` (from `source` when set: the soak spreads its clients
// over loopback addresses) and handshakes /v1/stream; send() writes a ClientMessage and reads the
// server's messages, handing each to on_message until it returns false. The hooks run on the
// strand. Owned by shared_ptr (the pending operations hold one).
class StreamConnection : public std::enable_shared_from_this<StreamConnection> {
 public:
  virtual ~StreamConnection() = default;
  void open(const tcp::endpoint& server, std::optional<net::ip::address> source, std::chrono::seconds timeout);
  void send(const chihat::v1::ClientMessage& message);
  void close();

 protected:
  StreamConnection(net::io_context& ioc, const Options& options);
  virtual void on_open() = 0;
  // `bytes`: the message's size on the wire; false stops reading.
  virtual bool on_message(const chihat::v1::ServerMessage& message, std::size_t bytes) = 0;
  // "bind …", "connect: …", "handshake: …", "write: …", "read: …", "unparsable message".
  virtual void on_failure(const std::string& what) = 0;
  const Options& options_;

 private:
  void read();
  websocket::stream<beast::tcp_stream> ws_;
  beast::flat_buffer buffer_;
  std::string out_;
};

// The p-quantile of v by linear interpolation between ranks (0 for an empty v). O(n log n).
double percentile(std::vector<double> v, double p);

// Resident and peak resident memory of a local process in MiB (VmRSS, VmHWM of /proc/PID/status);
// {-1, -1} when it is not ours to read (a --connect run).
std::pair<double, double> server_memory_mib(pid_t pid);

// The soak mode (--soak): the run against a server at options.host:options.port (`server`: its
// pid when this process started it, for its memory; -1 otherwise). The exit status.
int run_soak(const Options& options, pid_t server);

}  // namespace chihat::bench::load_gen
