#include "core/rate_limiter.hpp"

#include <algorithm>
#include <vector>

namespace chihat::server {

RateLimiter::RateLimiter(double rate, double burst, std::size_t max_clients)
    : rate_(rate > 0 ? rate : 0), burst_(std::max(burst, 1.0)), max_clients_(std::max<std::size_t>(max_clients, 1)) {}

bool RateLimiter::allow(std::string_view client, Clock::time_point now) {
  if (!enabled()) return true;
  std::lock_guard lock(mutex_);
  auto it = buckets_.find(client);
  if (it == buckets_.end()) {
    if (buckets_.size() >= max_clients_) sweep_locked(now);
    it = buckets_.emplace(std::string(client), Bucket{burst_, now}).first;
  }
  Bucket& b = it->second;
  const double elapsed = std::chrono::duration<double>(now - b.updated).count();
  // A clock that goes backwards between callers (now taken outside the lock) must not drain.
  if (elapsed > 0) {
    b.tokens = std::min(burst_, b.tokens + elapsed * rate_);
    b.updated = now;
  }
  if (b.tokens < 1) return false;
  b.tokens -= 1;
  return true;
}

std::size_t RateLimiter::tracked_clients() const {
  std::lock_guard lock(mutex_);
  return buckets_.size();
}

void RateLimiter::sweep_locked(Clock::time_point now) {
  const auto full_after = std::chrono::duration<double>(burst_ / rate_);
  for (auto it = buckets_.begin(); it != buckets_.end();) {
    const std::chrono::duration<double> idle = now - it->second.updated;
    if (it->second.tokens + idle.count() * rate_ >= burst_ || idle >= full_after) {
      it = buckets_.erase(it);
    } else {
      ++it;
    }
  }
  if (buckets_.size() < max_clients_) return;
  // Every tracked client is active: forget the least recently seen quarter, so the sweep is
  // not repeated on every new client.
  std::vector<std::pair<Clock::time_point, std::string>> by_age;
  by_age.reserve(buckets_.size());
  for (const auto& [key, bucket] : buckets_) by_age.emplace_back(bucket.updated, key);
  const std::size_t drop = std::max<std::size_t>(by_age.size() / 4, 1);
  std::nth_element(by_age.begin(), by_age.begin() + static_cast<std::ptrdiff_t>(drop - 1), by_age.end());
  for (std::size_t i = 0; i < drop; ++i) buckets_.erase(by_age[i].second);
}

AddressShares::AddressShares(std::size_t total_limit, std::size_t per_address_limit)
    : total_limit_(total_limit), per_address_limit_(per_address_limit) {}

AddressShares::Admit AddressShares::try_acquire(std::string_view address) {
  std::lock_guard lock(mutex_);
  if (total_ >= total_limit_) return Admit::kTotalFull;
  auto it = held_.find(address);
  if (it != held_.end() && it->second >= per_address_limit_) return Admit::kAddressFull;
  if (it == held_.end()) it = held_.emplace(std::string(address), 0).first;
  ++it->second;
  ++total_;
  return Admit::kYes;
}

void AddressShares::release(std::string_view address) {
  std::lock_guard lock(mutex_);
  auto it = held_.find(address);
  if (it == held_.end()) return;
  --total_;
  if (--it->second == 0) held_.erase(it);
}

std::size_t AddressShares::held(std::string_view address) const {
  std::lock_guard lock(mutex_);
  auto it = held_.find(address);
  return it == held_.end() ? 0 : it->second;
}

std::size_t AddressShares::total() const {
  std::lock_guard lock(mutex_);
  return total_;
}

}  // namespace chihat::server
