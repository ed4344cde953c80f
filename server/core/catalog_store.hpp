#pragma once
// The catalog's writes on one machine (--data-dir DIR): one file per written id, "<id>.chm",
// holding its catalog record (catalog_record.hpp: the model, or the tombstone of a delete),
// replaced atomically (temporary, fsync, rename, fsync of the directory: atomic_file.hpp) before
// the write is acknowledged. --models stays read-only: at start the records are laid over it
// (a model replaces or adds its id, a tombstone removes it). A file that does not decode, or
// whose mesh is no longer exactly a valid solid, is reported and skipped (left in place for
// inspection; the next write to its id replaces it), never served.
//
// Ids are wire::is_valid_model_id ([A-Za-z0-9_-]{1,64}), so a file name is never client text
// beyond that alphabet. Thread safety: store() is called under the catalog's write lock; load()
// before serving. Complexity: store O(record size) plus two fsyncs; load O(total size).

#include <filesystem>
#include <memory>
#include <string>
#include <vector>

#include "chihat/base/result.hpp"
#include "core/catalog.hpp"
#include "core/catalog_record.hpp"

namespace chihat::server {

// What a backend holds at start, to lay over --models.
struct CatalogOverlay {
  std::vector<ModelPtr> models;
  std::vector<std::string> deleted;
  std::vector<SkippedFile> skipped;  // damaged records, with the reason
};

// A model from a decoded record: its mesh must be a valid solid exactly as stored (no triangle
// dropped, no flip), so it keys the same bands as when it was written; kInvalidMesh otherwise.
Result<ModelPtr> model_from_record(CatalogRecord record, CoefficientCache& cache, int max_band);

// Tombstones erase, models replace (in memory: these are already durable).
void apply_overlay(ModelCatalog& catalog, const CatalogOverlay& overlay);

class DirectoryCatalogStore final : public CatalogBackend {
 public:
  // Creates `directory` when missing and removes temporaries left by a writer that died; kIo
  // when it cannot be created or written (checked by an atomic probe write).
  static Result<std::unique_ptr<DirectoryCatalogStore>> open(const std::filesystem::path& directory);

  const char* durability() const override { return "disk"; }
  WriteResult store(std::string_view id, const Model* model, std::uint64_t expected) override;
  CatalogOverlay load(const MeshLimits& limits, CoefficientCache& cache, int max_band) const;
  const std::filesystem::path& directory() const { return directory_; }

 private:
  explicit DirectoryCatalogStore(std::filesystem::path directory) : directory_(std::move(directory)) {}
  std::filesystem::path directory_;
};

}  // namespace chihat::server
