#include "core/catalog.hpp"

#include <algorithm>
#include <chrono>
#include <system_error>
#include <utility>

#include "chihat/mesh/mesh_io.hpp"
#include "chihat/mesh/solid_check.hpp"
#include "chihat/store/whole_model.hpp"
#include "core/limits.hpp"

namespace chihat::server {

BandAvailability::BandAvailability(int max_band) : ready_(static_cast<std::size_t>(std::max(max_band, 0) + 1)) {}

void BandAvailability::mark(int band) {
  std::lock_guard lock(mutex_);
  if (band < 0 || static_cast<std::size_t>(band) >= ready_.size()) return;
  ready_[static_cast<std::size_t>(band)] = true;
  while (static_cast<std::size_t>(available_) < ready_.size() && ready_[static_cast<std::size_t>(available_)]) {
    ++available_;
  }
}

int BandAvailability::available() const {
  std::lock_guard lock(mutex_);
  return available_;
}

namespace {

ModelPtr make_model_from(std::string id, std::string name, ModelSource source, const ModelStats& stats,
                         CoefficientCache& cache, int max_band) {
  std::shared_ptr<const TriangleMesh> mesh = source.mesh;
  auto model = std::make_shared<Model>(Model{std::move(id), std::move(name), std::move(mesh), stats, std::move(source),
                                             std::make_shared<BandAvailability>(max_band)});
  // Bands left on disk by an earlier run (or stored by an edit, or filled by chihat-fill) count
  // as available. The probe stops at the first gap: availability means a prefix.
  const ModelKey key = model_key(model->source);
  for (int b = 0; b <= max_band; ++b) {
    if (!cache.find(key, b)) break;
    model->availability->mark(b);
  }
  return model;
}

}  // namespace

ModelPtr make_model(std::string id, std::string name, std::shared_ptr<const TriangleMesh> mesh,
                    const ModelStats& stats, const ModelFrame& frame, CoefficientCache& cache, int max_band) {
  return make_model_from(std::move(id), std::move(name), whole_model_source(std::move(mesh), frame), stats, cache,
                         max_band);
}

Result<ModelPtr> make_model(std::string id, std::string name, SolidMesh solid, CoefficientCache& cache,
                            int max_band) {
  const ModelStats stats{solid.report.triangles, solid.report.vertices, solid.report.volume, solid.report.bbox};
  auto source = whole_model_source(std::move(solid));
  if (!source) return source.error();
  return make_model_from(std::move(id), std::move(name), std::move(*source), stats, cache, max_band);
}

ModelPtr ModelCatalog::find(std::string_view id) const {
  std::lock_guard lock(mutex_);
  auto it = models_.find(id);
  return it == models_.end() ? nullptr : it->second;
}

std::vector<ModelPtr> ModelCatalog::list() const {
  std::lock_guard lock(mutex_);
  std::vector<ModelPtr> out;
  out.reserve(models_.size());
  for (const auto& [id, model] : models_) out.push_back(model);
  return out;
}

std::size_t ModelCatalog::size() const {
  std::lock_guard lock(mutex_);
  return models_.size();
}

bool ModelCatalog::put(ModelPtr model) {
  std::lock_guard lock(mutex_);
  const std::string id = model->id;
  return models_.insert_or_assign(id, std::move(model)).second;
}

bool ModelCatalog::replace_if_current(const ModelPtr& expected, ModelPtr replacement) {
  std::lock_guard lock(mutex_);
  auto it = models_.find(expected->id);
  if (it == models_.end() || it->second != expected) return false;
  it->second = std::move(replacement);
  return true;
}

bool ModelCatalog::erase(std::string_view id) {
  std::lock_guard lock(mutex_);
  auto it = models_.find(id);
  if (it == models_.end()) return false;
  models_.erase(it);
  return true;
}

WriteResult ModelCatalog::commit(std::string_view id, ModelPtr model, const ModelPtr* expected) {
  std::lock_guard write_lock(write_mutex_);
  std::uint64_t known = 0;
  bool existed = false;
  {
    std::lock_guard lock(mutex_);
    auto it = models_.find(id);
    existed = it != models_.end();
    if (expected && (!existed || it->second != *expected)) {
      return {WriteOutcome::kConflict, false, 0, "model '" + std::string(id) + "' changed during the edit; retry"};
    }
    if (!model && !existed) return {WriteOutcome::kNotFound, false, 0, "no model '" + std::string(id) + "'"};
    if (auto r = revisions_.find(id); r != revisions_.end()) known = r->second;
  }
  WriteResult result;
  if (backend_) {
    result = backend_->store(id, model.get(), known);
    if (result.outcome != WriteOutcome::kDone) return result;
  } else {
    result.revision = known + 1;
  }
  // Under the write lock still: a change applied from elsewhere meanwhile has a revision the
  // backend refused to overwrite, so the order here is the backend's.
  std::lock_guard lock(mutex_);
  auto& latest = revisions_[std::string(id)];
  auto it = models_.find(id);
  result.created = it == models_.end();
  if (latest > result.revision) return result;  // a later write from elsewhere is already here
  latest = result.revision;
  if (model) {
    models_.insert_or_assign(std::string(id), std::move(model));
  } else if (it != models_.end()) {
    models_.erase(it);
  }
  return result;
}

WriteResult ModelCatalog::write(ModelPtr model) {
  const std::string id = model->id;
  return commit(id, std::move(model), nullptr);
}

WriteResult ModelCatalog::write_replacement(const ModelPtr& expected, ModelPtr replacement) {
  return commit(expected->id, std::move(replacement), &expected);
}

WriteResult ModelCatalog::write_erase(std::string_view id) { return commit(id, nullptr, nullptr); }

bool ModelCatalog::apply(std::string_view id, ModelPtr model, std::uint64_t revision) {
  std::lock_guard lock(mutex_);
  auto& known = revisions_[std::string(id)];
  if (revision <= known) return false;
  known = revision;
  if (model) {
    models_.insert_or_assign(std::string(id), std::move(model));
  } else if (auto it = models_.find(id); it != models_.end()) {
    models_.erase(it);
  }
  return true;
}

std::uint64_t ModelCatalog::revision(std::string_view id) const {
  std::lock_guard lock(mutex_);
  auto it = revisions_.find(id);
  return it == revisions_.end() ? 0 : it->second;
}

std::uint64_t ModelCatalog::highest_revision() const {
  std::lock_guard lock(mutex_);
  std::uint64_t highest = 0;
  for (const auto& [id, revision] : revisions_) highest = std::max(highest, revision);
  return highest;
}

DirectoryLoad load_model_directory(const std::filesystem::path& directory, const MeshLimits& limits,
                                   CoefficientCache& cache, int max_band, bool allow_overlaps) {
  DirectoryLoad out;
  std::error_code ec;
  std::vector<std::filesystem::path> files;
  for (std::filesystem::directory_iterator it(directory, ec), end; !ec && it != end; it.increment(ec)) {
    std::error_code type_ec;
    if (!it->is_regular_file(type_ec)) continue;
    if (format_from_extension(it->path()) == MeshFormat::kUnknown) continue;
    files.push_back(it->path());
  }
  if (ec) {
    out.skipped.push_back({directory, "cannot list directory: " + ec.message()});
    return out;
  }
  std::sort(files.begin(), files.end());
  std::map<std::string, std::filesystem::path> seen;
  for (const auto& path : files) {
    const std::string id = path.stem().string();
    if (!wire::is_valid_model_id(id)) {
      out.skipped.push_back({path, "file stem is not a valid model id ([A-Za-z0-9_-]{1,64})"});
      continue;
    }
    if (auto it = seen.find(id); it != seen.end()) {
      out.skipped.push_back({path, "model id '" + id + "' already taken by " + it->second.filename().string()});
      continue;
    }
    auto solid = load_solid(path, limits);
    if (!solid) {
      out.skipped.push_back({path, solid.error().message});
      continue;
    }
    // As for uploads (http_writes.cpp): a mesh bounding some points twice has the transform of
    // its winding number, not of a solid.
    const auto check_started = std::chrono::steady_clock::now();
    auto checked = require_solid(solid->mesh, path.filename().string());
    out.solid_check_seconds += std::chrono::duration<double>(std::chrono::steady_clock::now() - check_started).count();
    if (!checked) {
      if (!allow_overlaps) {
        out.skipped.push_back({path, checked.error().message + " (--allow-overlaps serves it anyway)"});
        continue;
      }
      out.overlapping.push_back({path, checked.error().message});
    }
    auto model = make_model(id, path.filename().string(), std::move(*solid), cache, max_band);
    if (!model) {
      out.skipped.push_back({path, model.error().message});
      continue;
    }
    seen.emplace(id, path);
    out.models.push_back(std::move(*model));
  }
  return out;
}

}  // namespace chihat::server
