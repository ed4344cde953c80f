#pragma once
// ComputePool: the computation threads (--workers), apart from the network threads, so that a
// band that takes seconds never delays a socket. The band evaluations inside a job are parallel
// loops of oneTBB's shared pool, which the pool caps at `workers` threads (tbb::global_control,
// process-wide while the pool lives): a lone job spreads its band over the idle threads, many
// jobs share them.
//
// Jobs are deliberately not TBB tasks: a job may block (the coefficient cache's single flight
// waits for another thread's computation), and a blocking task could be picked up by a thread
// waiting inside that very computation's parallel loop — a deadlock. Plain threads block safely.
//
// Fairness: client jobs are queued per client (the peer address) and taken round-robin, one job
// of each waiting client in turn, so a client that queued many jobs delays another client's job
// by at most one job of its own, not by its whole queue. submit() may cap a client's queued jobs
// (the HTTP share, max_queued_computations_per_address). A queued job can be cancelled (its
// requester is gone): it is destroyed unrun.
//
// Background jobs (precomputation, --precompute-bands) wait in a second queue: a worker takes one
// only when no client job is queued, and at most one runs at a time, so a client's request waits
// for at most the one background step in progress (a band, or a fill) and never for the queue.
//
// The store lane: one more thread for jobs that never compute — answering a request from stored
// bands (http_api.hpp, answer_from_store) — so that a request for cached data never waits behind
// computations, however many are queued or running.
//
// Jobs are opaque functions; a job must not throw (one that does is caught and counted) and must
// not wait for another job (the pool would deadlock once every worker waited).
// Thread safety: every method may be called from any thread. Complexity: O(1) per submit and
// take; cancel is O(jobs queued by that client).

#include <atomic>
#include <chrono>
#include <condition_variable>
#include <cstddef>
#include <cstdint>
#include <deque>
#include <functional>
#include <limits>
#include <memory>
#include <mutex>
#include <string>
#include <string_view>
#include <thread>
#include <unordered_map>
#include <vector>

namespace chihat::server {

// What submit() did: a ticket (for cancel) when queued; none when the pool is stopped or the
// client already has its share queued (over_share).
struct Submission {
  std::uint64_t ticket = 0;
  bool over_share = false;
  explicit operator bool() const { return ticket != 0; }
};

class ComputePool {
 public:
  explicit ComputePool(int workers);
  ~ComputePool();  // stop() and join, waiting for running jobs however long they take
  ComputePool(const ComputePool&) = delete;
  ComputePool& operator=(const ComputePool&) = delete;

  // Queues a client job of `client` (a key: the peer address; "" for anonymous work), refused
  // when the pool is stopped or `client` already has `max_queued` jobs waiting.
  Submission submit(std::function<void()> job, std::string_view client = {},
                    std::size_t max_queued = std::numeric_limits<std::size_t>::max());
  // Removes a job of `client` that is still queued (destroyed unrun, on this thread); false when
  // it has started, finished or was never queued.
  bool cancel(std::string_view client, std::uint64_t ticket);
  // Queues a background job (see above); false once the pool is stopped.
  bool submit_background(std::function<void()> job);
  // Queues a job on the store lane (see above); false once the pool is stopped.
  bool submit_store(std::function<void()> job);
  // Takes no more jobs and destroys the queued ones unrun (their captured state is released
  // on this thread); running jobs finish. Idempotent.
  void stop();
  // After stop(): waits up to `timeout` for the running jobs and joins the threads. False when a
  // job is still running at the deadline (the threads are then left to the destructor).
  bool join_for(std::chrono::milliseconds timeout);

  int workers() const { return workers_; }
  std::size_t queued() const;                           // client jobs waiting
  std::size_t queued_for(std::string_view client) const;  // client jobs of `client` waiting
  std::size_t background_queued() const;                // background jobs waiting
  std::size_t running() const { return running_.load(); }  // client and background jobs
  std::uint64_t failed_jobs() const { return failed_jobs_.load(); }
  std::uint64_t cancelled_jobs() const { return cancelled_jobs_.load(); }
  std::uint64_t store_jobs() const { return store_jobs_.load(); }  // store-lane jobs run

 private:
  struct Parallelism;
  struct Queued {
    std::uint64_t ticket = 0;
    std::function<void()> job;
  };
  struct ClientQueue {
    std::deque<Queued> jobs;
    bool in_rotation = false;
  };
  struct KeyHash {  // heterogeneous look-up by string_view
    using is_transparent = void;
    std::size_t operator()(std::string_view key) const { return std::hash<std::string_view>{}(key); }
  };
  void work();
  void store_lane();
  bool take_client_job_locked(std::function<void()>& job);
  bool enqueue(std::deque<std::function<void()>>& queue, std::condition_variable& wake, std::function<void()> job);

  const int workers_;
  std::unique_ptr<Parallelism> parallelism_;
  mutable std::mutex mutex_;
  std::condition_variable wake_;
  std::condition_variable store_wake_;
  std::condition_variable exited_;
  std::unordered_map<std::string, ClientQueue, KeyHash, std::equal_to<>> clients_;
  std::deque<std::string> rotation_;  // clients with queued jobs (or emptied by cancel), next first
  std::size_t queued_ = 0;
  std::uint64_t next_ticket_ = 1;
  std::deque<std::function<void()>> background_;
  std::deque<std::function<void()>> store_;
  bool background_running_ = false;
  bool stopping_ = false;
  int live_threads_ = 0;
  std::atomic<std::size_t> running_{0};
  std::atomic<std::uint64_t> failed_jobs_{0};
  std::atomic<std::uint64_t> cancelled_jobs_{0};
  std::atomic<std::uint64_t> store_jobs_{0};
  std::vector<std::thread> threads_;
};

}  // namespace chihat::server
