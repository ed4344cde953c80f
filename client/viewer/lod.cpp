#include "lod.hpp"

#include <algorithm>
#include <cmath>

#include "chihat/bands/bands.hpp"

namespace chihat::viewer {

std::uint64_t BandStore::reset(const ModelFrame& frame, int first_band, int last_band, std::string status) {
  std::lock_guard lock(mutex_);
  ++generation_;
  ++version_;
  frame_ = frame;
  bands_.clear();
  figures_ = StreamFigures{};
  figures_.status = std::move(status);
  figures_.first_band = first_band;
  figures_.last_band = last_band;
  start_ = Clock::now();
  changed_.notify_all();
  return generation_;
}

void BandStore::add_band(std::uint64_t generation, int b, std::vector<std::complex<double>> values,
                         std::size_t bytes) {
  std::lock_guard lock(mutex_);
  if (generation != generation_ || b < 0 || b > kMaxSupportedBand) return;
  const auto index = static_cast<std::size_t>(b);
  if (bands_.size() <= index) bands_.resize(index + 1);
  if (!bands_[index]) ++figures_.bands_received;
  figures_.coefficients += values.size();
  figures_.bytes += bytes;
  figures_.seconds = std::chrono::duration<double>(Clock::now() - start_).count();
  bands_[index] = std::move(values);
  ++version_;
  changed_.notify_all();
}

void BandStore::set_status(std::uint64_t generation, std::string status) {
  std::lock_guard lock(mutex_);
  if (generation != generation_) return;
  figures_.status = std::move(status);
  ++version_;
  changed_.notify_all();
}

void BandStore::fail(std::uint64_t generation, std::string error) {
  std::lock_guard lock(mutex_);
  if (generation != generation_) return;
  figures_.status = "failed";
  figures_.error = std::move(error);
  figures_.finished = true;
  ++version_;
  changed_.notify_all();
}

void BandStore::finish(std::uint64_t generation, std::string status) {
  std::lock_guard lock(mutex_);
  if (generation != generation_) return;
  figures_.status = std::move(status);
  figures_.finished = true;
  ++version_;
  changed_.notify_all();
}

std::uint64_t BandStore::generation() const {
  std::lock_guard lock(mutex_);
  return generation_;
}

std::optional<ModelFrame> BandStore::frame() const {
  std::lock_guard lock(mutex_);
  return frame_;
}

StreamFigures BandStore::figures() const {
  std::lock_guard lock(mutex_);
  return figures_;
}

int BandStore::contiguous_band() const {
  std::lock_guard lock(mutex_);
  int b = -1;
  while (static_cast<std::size_t>(b + 1) < bands_.size() && bands_[static_cast<std::size_t>(b + 1)]) ++b;
  return b;
}

std::optional<ModelBands> BandStore::prefix(int b, std::uint64_t* generation) const {
  std::lock_guard lock(mutex_);
  if (generation) *generation = generation_;
  if (!frame_ || b < 0 || static_cast<std::size_t>(b) >= bands_.size()) return std::nullopt;
  ModelBands out{*frame_, {}};
  out.bands.reserve(static_cast<std::size_t>(b) + 1);
  for (int i = 0; i <= b; ++i) {
    const auto& band = bands_[static_cast<std::size_t>(i)];
    if (!band) return std::nullopt;
    out.bands.push_back(*band);
  }
  return out;
}

void BandStore::wait_for_change(std::uint64_t seen_version, std::chrono::milliseconds timeout) const {
  std::unique_lock lock(mutex_);
  changed_.wait_for(lock, timeout, [&] { return version_ != seen_version; });
}

std::uint64_t BandStore::version() const {
  std::lock_guard lock(mutex_);
  return version_;
}

LodMesh make_lod_mesh(const TriangleMesh& mesh, Vec3 origin, std::span<const Vec3> normals) {
  LodMesh out;
  const std::size_t nv = mesh.vertices.size();
  out.positions.resize(3 * nv);
  for (std::size_t i = 0; i < nv; ++i) {
    const Vec3 p = mesh.vertices[i] - origin;
    out.positions[3 * i] = static_cast<float>(p.x);
    out.positions[3 * i + 1] = static_cast<float>(p.y);
    out.positions[3 * i + 2] = static_cast<float>(p.z);
  }
  // Area-weighted normals in double (the cross product's length is twice the area), so that
  // the tiny triangles marching tetrahedra makes near grid samples do not tilt their vertices.
  std::vector<Vec3> sum(nv, Vec3{0, 0, 0});
  out.indices.reserve(3 * mesh.triangles.size());
  for (const Triangle& t : mesh.triangles) {
    if (t[0] >= nv || t[1] >= nv || t[2] >= nv) continue;  // not from make_solid: skip, never read out of range
    const Vec3 a = mesh.vertices[t[0]], b = mesh.vertices[t[1]], c = mesh.vertices[t[2]];
    const Vec3 n = cross(b - a, c - a);
    for (std::uint32_t v : t) sum[v] = sum[v] + n;
    out.indices.insert(out.indices.end(), t.begin(), t.end());
  }
  out.normals.resize(3 * nv);
  const bool given = normals.size() == nv;
  for (std::size_t i = 0; i < nv; ++i) {
    const double len = norm(sum[i]);
    const Vec3 n = given ? normals[i] : (len > 0 ? (1.0 / len) * sum[i] : Vec3{0, 0, 1});
    out.normals[3 * i] = static_cast<float>(n.x);
    out.normals[3 * i + 1] = static_cast<float>(n.y);
    out.normals[3 * i + 2] = static_cast<float>(n.z);
  }
  return out;
}

LodWorker::LodWorker(const BandSource& source, ReconstructOptions options)
    : store_(source), options_(options), thread_([this] { run(); }) {}

LodWorker::~LodWorker() {
  {
    std::lock_guard lock(mutex_);
    stop_ = true;
  }
  wake_.notify_all();
  thread_.join();
}

void LodWorker::want(int band) {
  std::lock_guard lock(mutex_);
  if (wanted_ == band) return;
  wanted_ = band;
  wake_.notify_all();
}

std::shared_ptr<const LodMesh> LodWorker::latest() const {
  std::lock_guard lock(mutex_);
  return latest_;
}

std::shared_ptr<const LodMesh> LodWorker::cached(int band) const {
  std::lock_guard lock(mutex_);
  if (cache_generation_ != store_.generation()) return nullptr;
  auto it = cache_.find(band);
  return it == cache_.end() ? nullptr : it->second;
}

bool LodWorker::busy() const {
  std::lock_guard lock(mutex_);
  return busy_;
}

std::string LodWorker::error() const {
  std::lock_guard lock(mutex_);
  return error_;
}

void LodWorker::run() {
  constexpr std::size_t kCacheLevels = 24;
  std::uint64_t seen = 0;
  for (;;) {
    // Wait for a store change or a new wish; the store has its own condition variable, so poll
    // it in short slices rather than coupling the two locks.
    {
      std::unique_lock lock(mutex_);
      if (stop_) return;
    }
    const std::uint64_t version = store_.version();
    int wanted;
    {
      std::lock_guard lock(mutex_);
      wanted = wanted_;
    }
    const int available = store_.contiguous_band();
    const int band = wanted < 0 ? available : std::min(wanted, available);
    const std::uint64_t generation = store_.generation();
    bool have;
    {
      std::lock_guard lock(mutex_);
      if (cache_generation_ != generation) {
        cache_.clear();
        cache_generation_ = generation;
      }
      have = band < 0 || cache_.count(band) != 0;
      if (have && band >= 0 && (!latest_ || latest_->band != band || latest_->generation != generation)) {
        latest_ = cache_[band];
      }
    }
    if (have) {
      if (version == seen) {
        std::unique_lock lock(mutex_);
        wake_.wait_for(lock, std::chrono::milliseconds(20), [&] { return stop_ || wanted_ != wanted; });
      } else {
        store_.wait_for_change(version, std::chrono::milliseconds(20));
      }
      seen = version;
      continue;
    }
    std::uint64_t prefix_generation = 0;
    std::optional<ModelBands> bands = store_.prefix(band, &prefix_generation);
    if (!bands) continue;
    {
      std::lock_guard lock(mutex_);
      busy_ = true;
    }
    const auto start = std::chrono::steady_clock::now();
    ReconstructOptions options = options_;
    options.band = band;
    Result<Reconstruction> recon = reconstruct(*bands, options);
    const double seconds = std::chrono::duration<double>(std::chrono::steady_clock::now() - start).count();
    std::lock_guard lock(mutex_);
    busy_ = false;
    if (!recon) {
      error_ = "band " + std::to_string(band) + ": " + recon.error().message;
      // Remember the failure as an empty level so the worker does not retry it in a loop.
      auto empty = std::make_shared<LodMesh>();
      empty->generation = prefix_generation;
      empty->band = band;
      if (cache_generation_ == prefix_generation) cache_[band] = empty;
      continue;
    }
    auto lod = std::make_shared<LodMesh>(make_lod_mesh(recon->mesh, bands->frame.centre(), recon->normals));
    lod->generation = prefix_generation;
    lod->band = band;
    lod->coefficients = cumulative_size(band);
    lod->seconds = seconds;
    lod->grid = recon->timings.grid;
    lod->isosurface_triangles = recon->isosurface_triangles;
    if (cache_generation_ != prefix_generation) continue;
    cache_[band] = lod;
    latest_ = lod;
    while (cache_.size() > kCacheLevels) {
      // Evict the level farthest from the one just made: the slider moves locally.
      auto far = std::max_element(cache_.begin(), cache_.end(), [&](const auto& x, const auto& y) {
        return std::abs(x.first - band) < std::abs(y.first - band);
      });
      cache_.erase(far);
    }
  }
}

}  // namespace chihat::viewer
