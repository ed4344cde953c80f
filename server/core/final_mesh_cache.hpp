#pragma once
// FinalMeshCache: the recent Draco encodings of final meshes (StreamRequest.final_mesh), kept in
// memory so that repeated viewers of a model (or of the same selection) do not encode it again.
// Keyed by what determines the bytes: the model's content hash, the resolved selection's hash and
// the position bits. Bounded by bytes (least recently used first out; an encoding larger than the
// whole bound is not kept). Single flight: a second request for an encoding in progress waits for
// it instead of encoding too (the encoder is running on another thread, so this never waits for a
// queued job). Errors are not kept.
// Thread safety: every method may be called from any thread. Complexity: O(log entries) per call
// plus the encoding itself.

#include <cstddef>
#include <cstdint>
#include <functional>
#include <future>
#include <list>
#include <map>
#include <memory>
#include <mutex>
#include <string>
#include <tuple>

#include "chihat/base/result.hpp"
#include "chihat/wire/final_mesh.hpp"

namespace chihat::server {

struct FinalMeshKey {
  std::string content_hash;
  std::string selection_hash;  // ModelSource::selection_hash ("all" for the whole model)
  int position_bits = 0;
  auto operator<=>(const FinalMeshKey&) const = default;
};

using FinalMeshPtr = std::shared_ptr<const wire::EncodedFinalMesh>;

struct FinalMeshCacheStats {
  std::size_t entries = 0;
  std::size_t bytes = 0;        // Draco bytes held
  std::uint64_t hits = 0;       // answered from a kept encoding (or one in progress)
  std::uint64_t encodes = 0;    // encodings run
};

class FinalMeshCache {
 public:
  explicit FinalMeshCache(std::size_t max_bytes) : max_bytes_(max_bytes) {}

  // The kept encoding of `key`, or null (counts a hit when found).
  FinalMeshPtr find(const FinalMeshKey& key);
  // The kept encoding of `key`; or the one another thread is making, waited for; or `encode()`
  // run on this thread and kept when it succeeds and fits.
  Result<FinalMeshPtr> get(const FinalMeshKey& key, const std::function<Result<FinalMeshPtr>()>& encode);

  FinalMeshCacheStats stats() const;

 private:
  using Lru = std::list<FinalMeshKey>;
  struct Entry {
    FinalMeshPtr mesh;
    Lru::iterator position;
  };
  FinalMeshPtr find_locked(const FinalMeshKey& key);
  void keep_locked(const FinalMeshKey& key, const FinalMeshPtr& mesh);

  const std::size_t max_bytes_;
  mutable std::mutex mutex_;
  std::map<FinalMeshKey, Entry> entries_;
  Lru lru_;  // most recently used first
  std::map<FinalMeshKey, std::shared_future<Result<FinalMeshPtr>>> in_flight_;
  std::size_t bytes_ = 0;
  std::uint64_t hits_ = 0;
  std::uint64_t encodes_ = 0;
};

}  // namespace chihat::server
