#pragma once
// Per-client bounds, keyed by the peer IP address: RateLimiter (how often) and AddressShares
// (how much at once).
//
// RateLimiter: one token bucket per client key (the peer IP address). Each request takes one
// token; a bucket holds at most `burst` tokens and refills at `rate` tokens per second. A rate
// of 0 disables limiting.
//
// Memory is bounded: at most `max_clients` buckets are kept; beyond that, buckets that have
// refilled completely (clients idle long enough to be indistinguishable from new ones) are
// dropped first, then the least recently seen.
// Thread safety: allow() may be called from any thread. Complexity: O(log n) per call, O(n)
// for the occasional sweep when the table is full.

#include <chrono>
#include <cstddef>
#include <map>
#include <mutex>
#include <string>
#include <string_view>

namespace chihat::server {

inline constexpr std::size_t kDefaultMaxRateLimitedClients = 100'000;

class RateLimiter {
 public:
  using Clock = std::chrono::steady_clock;

  RateLimiter(double rate, double burst, std::size_t max_clients = kDefaultMaxRateLimitedClients);

  // Takes a token for `client` at `now`; false when its bucket is empty.
  bool allow(std::string_view client, Clock::time_point now = Clock::now());
  bool enabled() const { return rate_ > 0; }
  std::size_t tracked_clients() const;

 private:
  struct Bucket {
    double tokens = 0;
    Clock::time_point updated{};
  };
  void sweep_locked(Clock::time_point now);

  const double rate_;
  const double burst_;
  const std::size_t max_clients_;
  mutable std::mutex mutex_;
  std::map<std::string, Bucket, std::less<>> buckets_;
};

// AddressShares: slots of one kind (connections, streams) held per address, under a total and a
// per-address cap, so that one address cannot take every slot of the server. An address's entry
// exists only while it holds slots (memory O(addresses holding slots)).
// Thread safety: every method may be called from any thread. Complexity: O(1) expected.
class AddressShares {
 public:
  enum class Admit { kYes, kTotalFull, kAddressFull };
  AddressShares(std::size_t total_limit, std::size_t per_address_limit);

  Admit try_acquire(std::string_view address);
  void release(std::string_view address);  // one slot acquired by try_acquire
  std::size_t held(std::string_view address) const;
  std::size_t total() const;
  std::size_t total_limit() const { return total_limit_; }
  std::size_t per_address_limit() const { return per_address_limit_; }

 private:
  const std::size_t total_limit_;
  const std::size_t per_address_limit_;
  mutable std::mutex mutex_;
  std::size_t total_ = 0;
  std::map<std::string, std::size_t, std::less<>> held_;
};

}  // namespace chihat::server
