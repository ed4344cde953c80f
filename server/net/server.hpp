#pragma once
// Server: the listening socket, the network threads, the sessions and the shutdown sequence,
// around a Service (core/service.hpp). HTTP and WebSocket share the one port: a request with
// "Upgrade: websocket" on /v1/stream becomes a WebSocket session (http_session.cpp).
//
// Shutdown (SIGINT/SIGTERM when handle_signals, or request_shutdown(); a second signal exits at
// once with status 1):
//   1. stop accepting; the Service starts draining (/readyz 503, no new streams or uploads);
//   2. queued computations are dropped; running ones finish (they cannot be interrupted);
//   3. WebSocket sessions close with 1001 (going away); idle HTTP connections close, busy ones
//      after their response;
//   4. once no session is left, or at limits().shutdown_timeout, remaining sockets are closed
//      and run() returns. run() then waits up to shutdown_timeout again for running
//      computations; abandoned_computations() says whether some were still running (main then
//      exits without waiting: the cache's files are written atomically, nothing is left torn).
// This header has no Beast in it, so main.cpp and the tests compile without it.
// Thread safety: request_shutdown() from any thread; the rest from the owning thread.

#include <cstdint>
#include <memory>
#include <string>

#include "chihat/base/result.hpp"
#include "core/service.hpp"

namespace chihat::server {

struct ListenOptions {
  std::string address = "127.0.0.1";
  std::uint16_t port = 8080;  // 0: any free port (see port())
  int io_threads = 1;         // network threads
  bool handle_signals = true; // SIGINT/SIGTERM start the shutdown
};

class Server {
 public:
  Server(Service& service, ListenOptions options);
  ~Server();
  Server(const Server&) = delete;
  Server& operator=(const Server&) = delete;

  // Binds and listens. kIo when the address cannot be used.
  Result<bool> start();
  std::uint16_t port() const;        // the bound port, after start()
  const std::string& address() const;
  // Serves on io_threads threads (the caller is one of them) until the shutdown completes.
  void run();
  // Starts the shutdown sequence; idempotent, callable from any thread (and signal-safe
  // through the signal_set, not from a raw signal handler).
  void request_shutdown();
  bool abandoned_computations() const;

 private:
  void wait_for_signal();
  struct Impl;
  std::unique_ptr<Impl> impl_;
};

}  // namespace chihat::server
