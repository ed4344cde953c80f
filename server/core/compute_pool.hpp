#pragma once
// ComputePool: the computation threads (--workers), apart from the network threads, so that a
// band that takes seconds never delays a socket. Jobs run first-in first-out on `workers` plain
// threads. The band evaluations inside a job are parallel loops of oneTBB's shared pool, which
// the pool caps at `workers` threads (tbb::global_control, process-wide while the pool lives): a
// lone job spreads its band over the idle threads, many jobs share them.
//
// Jobs are deliberately not TBB tasks: a job may block (the coefficient cache's single flight
// waits for another thread's computation), and a blocking task could be picked up by a thread
// waiting inside that very computation's parallel loop — a deadlock. Plain threads block safely.
//
// Background jobs (precomputation, --precompute-bands) wait in a second queue: a worker takes one
// only when no client job is queued, and at most one runs at a time, so a client's request waits
// for at most the one background step in progress (a band, or a fill) and never for the queue.
//
// Jobs are opaque functions; a job must not throw (one that does is caught and counted) and must
// not wait for another job (the pool would deadlock once every worker waited).
// Thread safety: every method may be called from any thread. Complexity: O(1) per submit.

#include <atomic>
#include <chrono>
#include <condition_variable>
#include <cstddef>
#include <deque>
#include <functional>
#include <memory>
#include <mutex>
#include <thread>
#include <vector>

namespace chihat::server {

class ComputePool {
 public:
  explicit ComputePool(int workers);
  ~ComputePool();  // stop() and join, waiting for running jobs however long they take
  ComputePool(const ComputePool&) = delete;
  ComputePool& operator=(const ComputePool&) = delete;

  // Queues a job; false (the job is destroyed unrun) once the pool is stopped.
  bool submit(std::function<void()> job);
  // Queues a background job (see above); false once the pool is stopped.
  bool submit_background(std::function<void()> job);
  // Takes no more jobs and destroys the queued ones unrun (their captured state is released
  // on this thread); running jobs finish. Idempotent.
  void stop();
  // After stop(): waits up to `timeout` for the running jobs and joins the threads. False when a
  // job is still running at the deadline (the threads are then left to the destructor).
  bool join_for(std::chrono::milliseconds timeout);

  int workers() const { return workers_; }
  std::size_t queued() const;             // client jobs waiting
  std::size_t background_queued() const;  // background jobs waiting
  std::size_t running() const { return running_.load(); }
  std::uint64_t failed_jobs() const { return failed_jobs_.load(); }

 private:
  struct Parallelism;
  void work();
  bool enqueue(std::deque<std::function<void()>>& queue, std::function<void()> job);

  const int workers_;
  std::unique_ptr<Parallelism> parallelism_;
  mutable std::mutex mutex_;
  std::condition_variable wake_;
  std::condition_variable exited_;
  std::deque<std::function<void()>> queue_;
  std::deque<std::function<void()>> background_;
  bool background_running_ = false;
  bool stopping_ = false;
  int live_threads_ = 0;
  std::atomic<std::size_t> running_{0};
  std::atomic<std::uint64_t> failed_jobs_{0};
  std::vector<std::thread> threads_;
};

}  // namespace chihat::server
