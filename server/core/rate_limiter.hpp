#pragma once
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

}  // namespace chihat::server
