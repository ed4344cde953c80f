#pragma once
// Shared pieces of the network layer: namespace aliases, the Session interface the shutdown
// sequence drives, the registry of live sessions, and the one error sink. Internal to
// server/net (only its .cpp files include this header: it pulls in Beast).

#include <atomic>
#include <cstdint>
#include <memory>
#include <mutex>
#include <string>
#include <unordered_map>
#include <utility>
#include <vector>

#include <boost/asio/ip/tcp.hpp>
#include <boost/beast/core/error.hpp>

#include "core/service.hpp"

namespace chihat::server::detail {

namespace beast = boost::beast;
namespace net = boost::asio;
using tcp = net::ip::tcp;

// A connection the server can ask to wind down (SIGTERM) or cut (drain deadline). Both may be
// called from any thread; implementations post to their strand.
class Session {
 public:
  virtual ~Session() = default;
  // Finish politely: HTTP answers the request in progress with Connection: close; WebSocket
  // sends close 1001 (going away) after the frame being written.
  virtual void shutdown() = 0;
  // Close the socket now.
  virtual void force_close() = 0;
};

class SessionRegistry {
 public:
  std::uint64_t add(std::weak_ptr<Session> session);
  void remove(std::uint64_t id);
  std::vector<std::shared_ptr<Session>> live() const;
  std::size_t size() const;

 private:
  mutable std::mutex mutex_;
  std::uint64_t next_id_ = 1;
  std::unordered_map<std::uint64_t, std::weak_ptr<Session>> sessions_;
};

// One connection slot of a client address (Service::connection_shares), released when
// destroyed; it moves from the HTTP session to the WebSocket session on an upgrade. Empty for a
// connection that was refused a slot.
class ConnectionSlot {
 public:
  ConnectionSlot() = default;
  ConnectionSlot(AddressShares& shares, std::string address) : shares_(&shares), address_(std::move(address)) {}
  ConnectionSlot(ConnectionSlot&& other) noexcept
      : shares_(std::exchange(other.shares_, nullptr)), address_(std::move(other.address_)) {}
  ConnectionSlot& operator=(ConnectionSlot&& other) noexcept {
    if (this != &other) {
      reset();
      shares_ = std::exchange(other.shares_, nullptr);
      address_ = std::move(other.address_);
    }
    return *this;
  }
  ~ConnectionSlot() { reset(); }
  void reset() {
    if (shares_) shares_->release(address_);
    shares_ = nullptr;
  }

 private:
  AddressShares* shares_ = nullptr;
  std::string address_;
};

// What every session shares; owned by the Server, outlives every session.
struct NetContext {
  explicit NetContext(Service& s) : service(s) {}
  Service& service;
  SessionRegistry sessions;
  std::atomic<bool> shutting_down{false};
};

// The one sink for network errors: the expected ends of a connection (closed, reset, timed out,
// cancelled by shutdown) are not worth a line above debug.
void fail(beast::error_code ec, const char* what, const std::string& peer);

}  // namespace chihat::server::detail
