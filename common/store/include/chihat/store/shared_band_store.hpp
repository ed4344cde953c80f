#pragma once
// SharedBandStore: a band store several processes share (chihat-server replicas; the server's
// Redis implementation lives in server/store/), consulted by the coefficient cache behind its
// memory and disk tiers and before computing. This header knows no sockets: it is the cache's
// whole view of such a store.
//
// Entries are the cache's band files (band_file.hpp: one band of one ModelKey, its key text and
// SHA-1 inside), named "<sha1(key text)>-<band>.chb" — hex digits and a number, so content-
// addressed and never built from client text. The cache checks every entry it loads as it checks
// its disk files (a damaged one is reported and recomputed). A lease is the cross-process single
// flight: the holder computes the band, the others poll for it until the lease ends (released,
// or expired when its holder died).
//
// Thread safety: implementations are called from any computation thread, concurrently.
// Failure model: an unreachable store loads nothing, saves nothing and grants every lease
// (kUnavailable): the cache then computes locally, as without a shared store.

#include <chrono>
#include <optional>
#include <string>
#include <string_view>

namespace chihat {

class SharedBandStore {
 public:
  enum class Lease {
    kTaken,          // this process computes the band, then release()s
    kHeldElsewhere,  // another process is computing it: poll load() until the lease ends
    kUnavailable,    // the store cannot be reached: compute locally, do not release
  };
  virtual ~SharedBandStore() = default;
  // The bytes of entry `name`; nullopt when absent or unreachable.
  virtual std::optional<std::string> load(const std::string& name) = 0;
  virtual void save(const std::string& name, std::string_view bytes) = 0;
  virtual Lease try_lease(const std::string& name) = 0;
  virtual void release(const std::string& name) = 0;
  // How long a lease lasts unreleased: a waiter gives up polling (and leases itself) after it.
  virtual std::chrono::milliseconds lease_duration() const = 0;
};

}  // namespace chihat
