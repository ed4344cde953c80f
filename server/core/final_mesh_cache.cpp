#include "core/final_mesh_cache.hpp"

#include <exception>
#include <string>
#include <utility>

namespace chihat::server {

FinalMeshPtr FinalMeshCache::find_locked(const FinalMeshKey& key) {
  auto it = entries_.find(key);
  if (it == entries_.end()) return nullptr;
  lru_.splice(lru_.begin(), lru_, it->second.position);
  ++hits_;
  return it->second.mesh;
}

FinalMeshPtr FinalMeshCache::find(const FinalMeshKey& key) {
  std::lock_guard lock(mutex_);
  return find_locked(key);
}

void FinalMeshCache::keep_locked(const FinalMeshKey& key, const FinalMeshPtr& mesh) {
  const std::size_t size = mesh->draco.size();
  if (size > max_bytes_ || entries_.count(key)) return;
  while (bytes_ + size > max_bytes_ && !lru_.empty()) {
    auto oldest = entries_.find(lru_.back());
    bytes_ -= oldest->second.mesh->draco.size();
    entries_.erase(oldest);
    lru_.pop_back();
  }
  lru_.push_front(key);
  entries_.emplace(key, Entry{mesh, lru_.begin()});
  bytes_ += size;
}

Result<FinalMeshPtr> FinalMeshCache::get(const FinalMeshKey& key, const std::function<Result<FinalMeshPtr>()>& encode) {
  std::promise<Result<FinalMeshPtr>> promise;
  {
    std::unique_lock lock(mutex_);
    if (FinalMeshPtr kept = find_locked(key)) return kept;
    if (auto it = in_flight_.find(key); it != in_flight_.end()) {
      std::shared_future<Result<FinalMeshPtr>> pending = it->second;
      ++hits_;
      lock.unlock();
      return pending.get();
    }
    in_flight_.emplace(key, promise.get_future().share());
    ++encodes_;
  }
  // Waiters must always be released: an exception (bad_alloc on a huge mesh) becomes an error.
  Result<FinalMeshPtr> result = make_error(ErrorCode::kInternal, "final mesh: encoding failed");
  try {
    result = encode();
  } catch (const std::exception& e) {
    result = make_error(ErrorCode::kInternal, std::string("final mesh: encoding failed: ") + e.what());
  }
  {
    std::lock_guard lock(mutex_);
    if (result) keep_locked(key, *result);
    in_flight_.erase(key);
  }
  promise.set_value(result);
  return result;
}

FinalMeshCacheStats FinalMeshCache::stats() const {
  std::lock_guard lock(mutex_);
  return {entries_.size(), bytes_, hits_, encodes_};
}

}  // namespace chihat::server
