#include "core/catalog_store.hpp"

#include <algorithm>
#include <fstream>
#include <iterator>
#include <system_error>

#include "chihat/base/atomic_file.hpp"
#include "chihat/mesh/mesh_check.hpp"

namespace chihat::server {

namespace {

constexpr std::string_view kRecordSuffix = ".chm";
constexpr std::string_view kProbeName = ".write-probe";

}  // namespace

Result<ModelPtr> model_from_record(CatalogRecord record, CoefficientCache& cache, int max_band) {
  if (record.deleted || !record.frame) return make_error(ErrorCode::kInvalidArgument, "catalog record: a tombstone");
  const std::size_t triangles = record.mesh.triangles.size();
  auto solid = make_solid(record.mesh, record.id);
  if (!solid) return solid.error();
  if (solid->report.flipped || solid->mesh.triangles.size() != triangles) {
    return make_error(ErrorCode::kInvalidMesh, "catalog record: the stored mesh is not exactly a valid solid");
  }
  const ModelStats stats{solid->report.triangles, solid->report.vertices, solid->report.volume, solid->report.bbox};
  auto mesh = std::make_shared<const TriangleMesh>(std::move(record.mesh));
  return make_model(std::move(record.id), std::move(record.name), std::move(mesh), stats, *record.frame, cache,
                    max_band);
}

void apply_overlay(ModelCatalog& catalog, const CatalogOverlay& overlay) {
  for (const std::string& id : overlay.deleted) catalog.erase(id);
  for (const ModelPtr& model : overlay.models) catalog.put(model);
}

Result<std::unique_ptr<DirectoryCatalogStore>> DirectoryCatalogStore::open(const std::filesystem::path& directory) {
  std::error_code ec;
  std::filesystem::create_directories(directory, ec);
  if (ec || !std::filesystem::is_directory(directory, ec)) {
    return make_error(ErrorCode::kIo, directory.string() + ": cannot create the data directory (" + ec.message() + ")");
  }
  for (std::filesystem::directory_iterator it(directory, ec), end; !ec && it != end; it.increment(ec)) {
    // Temporaries of write_file_atomically ("<id>.chm.tmp.PID") left by a process that died
    // between create and rename: never a record, and this process owns the directory.
    if (it->path().filename().string().find(".tmp.") != std::string::npos) {
      std::error_code remove_ec;
      std::filesystem::remove(it->path(), remove_ec);
    }
  }
  if (ec) return make_error(ErrorCode::kIo, directory.string() + ": cannot list the data directory (" + ec.message() + ")");
  if (auto probe = write_file_atomically(directory / kProbeName, "probe"); !probe) return probe.error();
  std::filesystem::remove(directory / kProbeName, ec);
  return std::unique_ptr<DirectoryCatalogStore>(new DirectoryCatalogStore(directory));
}

WriteResult DirectoryCatalogStore::store(std::string_view id, const Model* model, std::uint64_t expected) {
  const std::string bytes = model ? encode_catalog_record(*model) : encode_catalog_tombstone(id);
  const auto path = directory_ / (std::string(id) + std::string(kRecordSuffix));
  if (auto written = write_file_atomically(path, bytes); !written) {
    return {WriteOutcome::kUnavailable, false, 0, "the write could not be made durable: " + written.error().message};
  }
  return {WriteOutcome::kDone, false, expected + 1, {}};
}

CatalogOverlay DirectoryCatalogStore::load(const MeshLimits& limits, CoefficientCache& cache, int max_band) const {
  CatalogOverlay out;
  std::error_code ec;
  std::vector<std::filesystem::path> files;
  for (std::filesystem::directory_iterator it(directory_, ec), end; !ec && it != end; it.increment(ec)) {
    std::error_code type_ec;
    if (it->is_regular_file(type_ec) && it->path().extension() == kRecordSuffix) files.push_back(it->path());
  }
  if (ec) {
    out.skipped.push_back({directory_, "cannot list the data directory: " + ec.message()});
    return out;
  }
  std::sort(files.begin(), files.end());
  MeshLimits record_limits = limits;
  record_limits.max_file_bytes = kCatalogRecordHeaderBytes + 2 * 2 + 64 + kCatalogRecordMaxName + 48 +
                                 limits.max_vertices * 24 + limits.max_triangles * 12;
  for (const auto& path : files) {
    std::error_code size_ec;
    const auto size = std::filesystem::file_size(path, size_ec);
    if (size_ec || size > record_limits.max_file_bytes) {
      out.skipped.push_back({path, size_ec ? "cannot read: " + size_ec.message() : "larger than any record allowed"});
      continue;
    }
    std::ifstream in(path, std::ios::binary);
    std::string bytes((std::istreambuf_iterator<char>(in)), std::istreambuf_iterator<char>());
    if (!in.good() && !in.eof()) {
      out.skipped.push_back({path, "cannot read"});
      continue;
    }
    auto record = decode_catalog_record(bytes, record_limits);
    if (!record) {
      out.skipped.push_back({path, record.error().message});
      continue;
    }
    if (path.stem().string() != record->id) {
      out.skipped.push_back({path, "holds the record of id '" + record->id + "', not of its file name"});
      continue;
    }
    if (record->deleted) {
      out.deleted.push_back(record->id);
      continue;
    }
    auto model = model_from_record(std::move(*record), cache, max_band);
    if (!model) {
      out.skipped.push_back({path, model.error().message});
      continue;
    }
    out.models.push_back(std::move(*model));
  }
  return out;
}

}  // namespace chihat::server
