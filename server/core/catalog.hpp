#pragma once
// The model catalog: the solids this server streams, by id.
//
// A Model is immutable once built (mesh, report, frame, whole-model cache source) apart from its
// band availability counter; the catalog hands out shared_ptr<const Model>, so a stream keeps
// serving the content it started with while an upload replaces or deletes the id.
//
// Model ids follow wire::is_valid_model_id ([A-Za-z0-9_-]{1,64}, chihat/wire/model_id.hpp).
// Thread safety: ModelCatalog and BandAvailability are safe to use from any thread.
// Complexity: lookups O(log n); list O(n); make_model O(V + T) (content hash) plus the
// availability probe (at most max_band + 1 cache look-ups).

#include <cstddef>
#include <cstdint>
#include <filesystem>
#include <map>
#include <memory>
#include <mutex>
#include <string>
#include <string_view>
#include <vector>

#include "chihat/store/coefficient_cache.hpp"
#include "chihat/mesh/mesh.hpp"
#include "chihat/mesh/mesh_check.hpp"
#include "chihat/exact/model_frame.hpp"
#include "chihat/base/result.hpp"
#include "chihat/wire/model_id.hpp"

namespace chihat::server {

// Which bands of a whole model are known to be in the cache: bands 0..available()-1 are.
// Updated as bands are obtained (in any order); monotone.
class BandAvailability {
 public:
  explicit BandAvailability(int max_band);
  void mark(int band);
  int available() const;

 private:
  mutable std::mutex mutex_;
  std::vector<bool> ready_;
  int available_ = 0;
};

struct ModelStats {
  std::size_t triangles = 0;
  std::size_t vertices = 0;
  double volume = 0;
  BoundingBox bbox{};
};

struct Model {
  std::string id;
  std::string name;  // display name: the file name, or the upload's ?name=
  std::shared_ptr<const TriangleMesh> mesh;
  ModelStats stats;
  ModelSource source;  // the whole model: content hash, frame, selection "all"
  std::shared_ptr<BandAvailability> availability;
};

using ModelPtr = std::shared_ptr<const Model>;

// Builds a model around a validated mesh: frame around its bounding box (or `frame` when given:
// an edit keeps its model's frame), content hash, and the availability probed in `cache`.
ModelPtr make_model(std::string id, std::string name, std::shared_ptr<const TriangleMesh> mesh,
                    const ModelStats& stats, const ModelFrame& frame, CoefficientCache& cache, int max_band);
Result<ModelPtr> make_model(std::string id, std::string name, SolidMesh solid, CoefficientCache& cache,
                            int max_band);

// What a catalog write came to.
enum class WriteOutcome {
  kDone,
  kNotFound,     // DELETE or PATCH of an id the catalog does not hold
  kConflict,     // another write to the id came first (this process or another replica)
  kUnavailable,  // the backend could not make it durable (disk error, Redis unreachable)
};

struct WriteResult {
  WriteOutcome outcome = WriteOutcome::kDone;
  bool created = false;     // a PUT of an id that was not there
  std::uint64_t revision = 0;
  std::string message;      // why, when not kDone
};

// Where the catalog's writes are kept before they are acknowledged: a --data-dir directory
// (catalog_store.hpp) or Redis (server/store/). Implementations are thread-safe.
class CatalogBackend {
 public:
  virtual ~CatalogBackend() = default;
  // What an acknowledged write survives: "disk" (a restart, a crash of the process or machine) or
  // "redis" (what the Redis server's persistence keeps); without a backend, "memory".
  virtual const char* durability() const = 0;
  // Makes the record of `model` (a tombstone of `id` when null) durable, provided the id's
  // revision there is still `expected` (0: never written); kDone with the new revision, else
  // kConflict or kUnavailable with a message. Called under the catalog's write lock.
  virtual WriteResult store(std::string_view id, const Model* model, std::uint64_t expected) = 0;
};

class ModelCatalog {
 public:
  ModelPtr find(std::string_view id) const;
  std::vector<ModelPtr> list() const;  // sorted by id
  std::size_t size() const;
  // Inserts or replaces; true when the id was new.
  bool put(ModelPtr model);
  // Replaces the model only if the id still maps to `expected` (an edit built from it); false
  // when another write came first.
  bool replace_if_current(const ModelPtr& expected, ModelPtr replacement);
  bool erase(std::string_view id);

  // The writes of PUT, PATCH and DELETE: the backend makes each durable first, then it becomes
  // visible; one at a time (a write lock: a backend's fsyncs or round trip each). Without a
  // backend they are memory only. `backend` is not owned and is set before any write.
  void set_backend(CatalogBackend* backend) { backend_ = backend; }
  const char* durability() const { return backend_ ? backend_->durability() : "memory"; }
  WriteResult write(ModelPtr model);
  // kConflict when the id no longer maps to `expected` (the model the edit was built from).
  WriteResult write_replacement(const ModelPtr& expected, ModelPtr replacement);
  WriteResult write_erase(std::string_view id);
  // A change made elsewhere (another replica, through the backend) at `revision`: applied when
  // newer than what this catalog has of the id (then true). `model` null: the id was deleted.
  bool apply(std::string_view id, ModelPtr model, std::uint64_t revision);
  // The id's last revision known here (0: never written through a backend).
  std::uint64_t revision(std::string_view id) const;
  std::uint64_t highest_revision() const;

 private:
  WriteResult commit(std::string_view id, ModelPtr model, const ModelPtr* expected);

  mutable std::mutex mutex_;
  std::map<std::string, ModelPtr, std::less<>> models_;
  std::map<std::string, std::uint64_t, std::less<>> revisions_;  // deleted ids too
  std::mutex write_mutex_;  // taken before mutex_; held across the backend's store
  CatalogBackend* backend_ = nullptr;
};

struct SkippedFile {
  std::filesystem::path path;
  std::string reason;
};

struct DirectoryLoad {
  std::vector<ModelPtr> models;
  std::vector<SkippedFile> skipped;
  std::vector<SkippedFile> overlapping;  // failed the solid check, served anyway (allow_overlaps)
  double solid_check_seconds = 0;        // check_solid over every file that reached it
};

// Every regular file of `directory` (not recursive) with a mesh extension (.obj .off .ply .stl)
// that reads and validates as a solid within `limits` and passes the solid check (check_solid,
// solid_check.hpp: no duplicate, nested or crossing shells — as uploads) becomes a model; id =
// file stem. Files with an invalid or duplicate stem, unreadable or invalid content are skipped
// with the reason; so are those failing the solid check unless `allow_overlaps`, which loads them
// and lists them in `overlapping` with the problem. Files are visited in name order, so which
// duplicate wins is deterministic. The solid check is O(T) expected per mesh (docs/server.md).
DirectoryLoad load_model_directory(const std::filesystem::path& directory, const MeshLimits& limits,
                                   CoefficientCache& cache, int max_band, bool allow_overlaps = false);

}  // namespace chihat::server
