#pragma once
// A small synchronous Redis client on hiredis 0.14: a URL, a few pooled connections, binary-safe
// commands, reconnection. The only code of the server that includes hiredis.
//
// URLs: redis://HOST:PORT[/DB] (HOST a name or an IPv4 address; PORT 1..65535; DB 0..15) or
// unix:///absolute/path.sock[?db=DB]. parse_redis_url refuses anything else, naming the problem.
//
// Each command takes a free connection of the pool (connecting it when needed, at most once per
// reconnect_interval after a failure), sends the arguments as they are (never formatted: keys
// and values are binary-safe argv entries) and waits up to command_timeout. A network failure or
// timeout drops that connection and marks the client down (up() false) until a command succeeds
// again; a reply of type error is an answer, not a failure.
// Thread safety: every method may be called from any thread; at most pool_size commands run at once.

#include <chrono>
#include <cstdint>
#include <memory>
#include <mutex>
#include <atomic>
#include <string>
#include <string_view>
#include <vector>

#include "chihat/base/result.hpp"

namespace chihat::server {

struct RedisEndpoint {
  std::string host;         // TCP host, or empty for a unix socket
  int port = 6379;
  std::string socket_path;  // unix socket, or empty
  int db = 0;
  std::string describe() const;  // for logs: "redis://host:port/db" or "unix://path?db=N"
};

Result<RedisEndpoint> parse_redis_url(std::string_view url);

// One reply, copied out of hiredis' tree.
struct RedisReply {
  enum class Type { kNil, kString, kInteger, kArray, kStatus, kError };
  Type type = Type::kNil;
  std::string text;  // string, status or error
  long long integer = 0;
  std::vector<RedisReply> elements;
  bool is_error() const { return type == Type::kError; }
};

struct RedisClientOptions {
  std::chrono::milliseconds connect_timeout{1000};
  std::chrono::milliseconds command_timeout{2000};
  std::chrono::milliseconds reconnect_interval{500};
  int pool_size = 4;
};

class RedisClient {
 public:
  RedisClient(RedisEndpoint endpoint, RedisClientOptions options = {});
  ~RedisClient();
  RedisClient(const RedisClient&) = delete;
  RedisClient& operator=(const RedisClient&) = delete;

  // The reply, or kIo naming the endpoint and what failed (connect, send, timeout).
  Result<RedisReply> command(const std::vector<std::string_view>& args);
  // True after the last command succeeded at the network level (initially: not yet known, true).
  bool up() const { return up_.load(); }
  const RedisEndpoint& endpoint() const { return endpoint_; }

 private:
  struct Connection;
  Connection& acquire();
  RedisEndpoint endpoint_;
  RedisClientOptions options_;
  std::vector<std::unique_ptr<Connection>> pool_;
  std::atomic<unsigned> next_{0};
  std::atomic<bool> up_{true};
};

}  // namespace chihat::server
