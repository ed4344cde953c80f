#include "core/compute_pool.hpp"

#include <algorithm>
#include <utility>

#include <tbb/global_control.h>

namespace chihat::server {

struct ComputePool::Parallelism {
  explicit Parallelism(int threads)
      : control(tbb::global_control::max_allowed_parallelism, static_cast<std::size_t>(threads)) {}
  tbb::global_control control;
};

ComputePool::ComputePool(int workers)
    : workers_(std::max(workers, 1)), parallelism_(std::make_unique<Parallelism>(workers_)) {
  live_threads_ = workers_ + 1;
  threads_.reserve(static_cast<std::size_t>(workers_) + 1);
  for (int i = 0; i < workers_; ++i) threads_.emplace_back([this] { work(); });
  threads_.emplace_back([this] { store_lane(); });
}

ComputePool::~ComputePool() {
  stop();
  for (auto& t : threads_) {
    if (t.joinable()) t.join();
  }
}

Submission ComputePool::submit(std::function<void()> job, std::string_view client, std::size_t max_queued) {
  Submission made;
  {
    std::lock_guard lock(mutex_);
    if (stopping_) return made;
    auto it = clients_.find(client);
    if (it == clients_.end()) it = clients_.emplace(std::string(client), ClientQueue{}).first;
    ClientQueue& queue = it->second;
    if (queue.jobs.size() >= max_queued) {
      made.over_share = true;
      return made;
    }
    made.ticket = next_ticket_++;
    queue.jobs.push_back({made.ticket, std::move(job)});
    ++queued_;
    if (!queue.in_rotation) {
      queue.in_rotation = true;
      rotation_.push_back(it->first);
    }
  }
  wake_.notify_one();
  return made;
}

bool ComputePool::cancel(std::string_view client, std::uint64_t ticket) {
  std::function<void()> dropped;
  {
    std::lock_guard lock(mutex_);
    auto it = clients_.find(client);
    if (it == clients_.end()) return false;
    auto& jobs = it->second.jobs;
    auto job = std::find_if(jobs.begin(), jobs.end(), [&](const Queued& q) { return q.ticket == ticket; });
    if (job == jobs.end()) return false;
    dropped = std::move(job->job);
    jobs.erase(job);
    --queued_;
    // An emptied client stays in the rotation; the next take skips and forgets it.
  }
  ++cancelled_jobs_;
  return true;  // `dropped` dies here, outside the lock (it may hold a session)
}

bool ComputePool::submit_background(std::function<void()> job) { return enqueue(background_, wake_, std::move(job)); }

bool ComputePool::submit_store(std::function<void()> job) { return enqueue(store_, store_wake_, std::move(job)); }

bool ComputePool::enqueue(std::deque<std::function<void()>>& queue, std::condition_variable& wake,
                          std::function<void()> job) {
  {
    std::lock_guard lock(mutex_);
    if (stopping_) return false;
    queue.push_back(std::move(job));
  }
  wake.notify_one();
  return true;
}

void ComputePool::stop() {
  std::unordered_map<std::string, ClientQueue, KeyHash, std::equal_to<>> dropped;
  std::deque<std::function<void()>> dropped_background, dropped_store;
  {
    std::lock_guard lock(mutex_);
    stopping_ = true;
    dropped.swap(clients_);
    rotation_.clear();
    queued_ = 0;
    dropped_background.swap(background_);
    dropped_store.swap(store_);
  }
  wake_.notify_all();
  store_wake_.notify_all();
  // `dropped` dies here, outside the lock: the captured sessions may run destructors that
  // touch other locks.
}

bool ComputePool::join_for(std::chrono::milliseconds timeout) {
  std::unique_lock lock(mutex_);
  const bool all_exited = exited_.wait_for(lock, timeout, [this] { return live_threads_ == 0; });
  lock.unlock();
  if (!all_exited) return false;
  for (auto& t : threads_) {
    if (t.joinable()) t.join();
  }
  return true;
}

std::size_t ComputePool::queued() const {
  std::lock_guard lock(mutex_);
  return queued_;
}

std::size_t ComputePool::queued_for(std::string_view client) const {
  std::lock_guard lock(mutex_);
  auto it = clients_.find(client);
  return it == clients_.end() ? 0 : it->second.jobs.size();
}

std::size_t ComputePool::background_queued() const {
  std::lock_guard lock(mutex_);
  return background_.size();
}

// Round-robin: the client at the front of the rotation gives its oldest job and goes to the back
// while it has more. Clients emptied by cancel() are forgotten on the way.
bool ComputePool::take_client_job_locked(std::function<void()>& job) {
  while (!rotation_.empty()) {
    std::string client = std::move(rotation_.front());
    rotation_.pop_front();
    auto it = clients_.find(client);
    if (it == clients_.end()) continue;
    ClientQueue& queue = it->second;
    if (queue.jobs.empty()) {
      clients_.erase(it);
      continue;
    }
    job = std::move(queue.jobs.front().job);
    queue.jobs.pop_front();
    --queued_;
    if (queue.jobs.empty()) {
      clients_.erase(it);
    } else {
      rotation_.push_back(std::move(client));
    }
    return true;
  }
  return false;
}

void ComputePool::work() {
  for (;;) {
    std::function<void()> job;
    bool background = false;
    {
      std::unique_lock lock(mutex_);
      wake_.wait(lock, [this] { return stopping_ || queued_ > 0 || (!background_.empty() && !background_running_); });
      if (stopping_) break;
      if (!take_client_job_locked(job)) {
        job = std::move(background_.front());
        background_.pop_front();
        background = background_running_ = true;
      }
      ++running_;
    }
    try {
      job();
    } catch (...) {
      // A job is documented not to throw; one that does (out of memory) must not take the
      // worker thread down with it.
      ++failed_jobs_;
    }
    job = nullptr;
    --running_;
    if (background) {
      {
        std::lock_guard lock(mutex_);
        background_running_ = false;
      }
      wake_.notify_one();  // the next background job may start
    }
  }
  std::lock_guard lock(mutex_);
  --live_threads_;
  exited_.notify_all();
}

void ComputePool::store_lane() {
  for (;;) {
    std::function<void()> job;
    {
      std::unique_lock lock(mutex_);
      store_wake_.wait(lock, [this] { return stopping_ || !store_.empty(); });
      if (stopping_) break;
      job = std::move(store_.front());
      store_.pop_front();
    }
    try {
      job();
    } catch (...) {
      ++failed_jobs_;
    }
    job = nullptr;
    ++store_jobs_;
  }
  std::lock_guard lock(mutex_);
  --live_threads_;
  exited_.notify_all();
}

}  // namespace chihat::server
