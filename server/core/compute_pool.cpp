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
  live_threads_ = workers_;
  threads_.reserve(static_cast<std::size_t>(workers_));
  for (int i = 0; i < workers_; ++i) threads_.emplace_back([this] { work(); });
}

ComputePool::~ComputePool() {
  stop();
  for (auto& t : threads_) {
    if (t.joinable()) t.join();
  }
}

bool ComputePool::submit(std::function<void()> job) { return enqueue(queue_, std::move(job)); }

bool ComputePool::submit_background(std::function<void()> job) { return enqueue(background_, std::move(job)); }

bool ComputePool::enqueue(std::deque<std::function<void()>>& queue, std::function<void()> job) {
  {
    std::lock_guard lock(mutex_);
    if (stopping_) return false;
    queue.push_back(std::move(job));
  }
  wake_.notify_one();
  return true;
}

void ComputePool::stop() {
  std::deque<std::function<void()>> dropped, dropped_background;
  {
    std::lock_guard lock(mutex_);
    stopping_ = true;
    dropped.swap(queue_);
    dropped_background.swap(background_);
  }
  wake_.notify_all();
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
  return queue_.size();
}

std::size_t ComputePool::background_queued() const {
  std::lock_guard lock(mutex_);
  return background_.size();
}

void ComputePool::work() {
  for (;;) {
    std::function<void()> job;
    bool background = false;
    {
      std::unique_lock lock(mutex_);
      wake_.wait(lock, [this] { return stopping_ || !queue_.empty() || (!background_.empty() && !background_running_); });
      if (stopping_) break;
      if (!queue_.empty()) {
        job = std::move(queue_.front());
        queue_.pop_front();
      } else {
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

}  // namespace chihat::server
