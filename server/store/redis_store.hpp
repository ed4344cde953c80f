#pragma once
// RedisStore: what replicas of chihat-server share through one Redis (--redis URL): the catalog
// (uploads, edits, deletes with their meshes) and the band store behind each replica's memory
// and disk tiers, with leases as single flight across replicas. docs/scaling.md, "Replicas".
//
// Keys (prefix "chihat:v1:"; ids are wire::is_valid_model_id, everything else hex or digits, so
// no key holds unchecked client text):
//   catalog            hash: id -> "<revision> <sha1 of the record>" or "<revision> -" (deleted)
//   catalog:revision   counter: the last revision given (revisions grow across all ids)
//   record:<sha1>      a catalog record (catalog_record.hpp), content-addressed, checked twice
//                      (the key is its SHA-1; the record holds its body's SHA-1)
//   band:<name>        a band file (the disk tier's format, SHA-1 checked), name
//                      "<sha1(key text)>-<band>.chb"
//   lease:<name>       the replica computing that band: a token, SET NX PX (expires unreleased)
// A write is one Lua script: it succeeds only while the id's revision in Redis is the one this
// replica last saw (or the id has no entry), so of two replicas writing one id at once one wins
// and the other gets kConflict (409): the rule is "a write based on a stale view is refused".
// Replicas follow the catalog by polling catalog:revision every poll_interval (200 ms): when it
// moved, the hash is read and every entry newer than the replica's is applied (records fetched,
// decoded and validated as at start; a damaged one is logged once and skipped).
//
// Failures: a command that cannot reach Redis marks the store down (up() false, the metric and
// /readyz say so); band loads then miss, saves are dropped and leases granted (the cache computes
// locally), and writes return kUnavailable (503). The next command that succeeds marks it up,
// and the follower catches up on the catalog.
// Thread safety: every method may be called from any thread; follow() once, stop() once.

#include <atomic>
#include <chrono>
#include <condition_variable>
#include <cstdint>
#include <functional>
#include <map>
#include <memory>
#include <mutex>
#include <string>
#include <thread>

#include "chihat/mesh/mesh_io.hpp"
#include "chihat/store/shared_band_store.hpp"
#include "core/catalog.hpp"
#include "core/metrics.hpp"
#include "store/redis_client.hpp"

namespace chihat::server {

struct RedisStoreOptions {
  std::chrono::milliseconds poll_interval{200};
  std::chrono::milliseconds lease{30000};
  RedisClientOptions client;
};

class RedisStore final : public CatalogBackend, public SharedBandStore {
 public:
  using Log = std::function<void(bool error, const std::string& line)>;
  RedisStore(RedisEndpoint endpoint, RedisStoreOptions options, Log log = {});
  ~RedisStore() override;

  // CatalogBackend.
  const char* durability() const override { return "redis"; }
  WriteResult store(std::string_view id, const Model* model, std::uint64_t expected) override;

  // SharedBandStore.
  std::optional<std::string> load(const std::string& name) override;
  void save(const std::string& name, std::string_view bytes) override;
  Lease try_lease(const std::string& name) override;
  void release(const std::string& name) override;
  std::chrono::milliseconds lease_duration() const override { return options_.lease; }

  // Follows the shared catalog into `catalog`: one round now (false when Redis could not be
  // read: the thread catches up later), then one every poll_interval on a thread of its own.
  // Models are built with `cache` within `limits`; `on_model` gets each one applied, `on_gone`
  // each model an applied entry deleted or replaced (to release what was prepared for it).
  bool follow(ModelCatalog& catalog, CoefficientCache& cache, const MeshLimits& limits, int max_band,
              std::function<void(ModelPtr)> on_model, std::function<void(ModelPtr)> on_gone = {});
  void stop();

  // "" when Redis answers PING, else why not.
  std::string ping();
  bool up() const { return client_.up(); }
  SharedStoreStatus status() const;
  const RedisEndpoint& endpoint() const { return client_.endpoint(); }

 private:
  bool sync_once();
  Result<RedisReply> run(const std::vector<std::string_view>& args);

  RedisStoreOptions options_;
  Log log_;
  RedisClient client_;
  std::string token_;  // this process's lease value
  std::atomic<std::uint64_t> errors_{0};
  std::atomic<std::uint64_t> applied_{0};
  std::atomic<bool> was_up_{true};

  // The follower's state (its thread only, after follow()).
  ModelCatalog* catalog_ = nullptr;
  CoefficientCache* cache_ = nullptr;
  MeshLimits limits_;
  int max_band_ = 0;
  std::function<void(ModelPtr)> on_model_, on_gone_;
  long long seen_revision_ = -1;
  std::map<std::string, std::uint64_t> refused_;  // id -> revision of a record logged as damaged

  std::mutex stop_mutex_;
  std::condition_variable stop_cv_;
  bool stopping_ = false;
  std::thread thread_;
};

}  // namespace chihat::server
