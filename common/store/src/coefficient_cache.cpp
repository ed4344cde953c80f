#include "chihat/store/coefficient_cache.hpp"

#include <fcntl.h>
#include <sys/stat.h>
#include <unistd.h>

#include <algorithm>
#include <bit>
#include <cerrno>
#include <chrono>
#include <cstdio>
#include <cstring>
#include <future>
#include <list>
#include <mutex>
#include <optional>
#include <random>
#include <span>
#include <unordered_map>
#include <utility>

#include "chihat/mesh/content_hash.hpp"
#include "chihat/exact/exact_frame_engine.hpp"
#include "chihat/spectrum/spectrum_engine.hpp"

namespace chihat {

namespace {

constexpr char kMagic[8] = {'C', 'H', 'I', 'H', 'A', 'T', 'C', 'B'};
constexpr std::size_t kFixedHeaderBytes = 8 + 4 + 4 + 8 + 4;
constexpr std::size_t kDigestBytes = 20;
constexpr std::size_t kValueBytes = 16;
constexpr std::string_view kFileSuffix = ".chb";
constexpr std::string_view kTempSuffix = ".tmp";
// Temporaries younger than this may belong to a writer in another process sharing the directory.
constexpr auto kStaleTemporaryAge = std::chrono::minutes(10);
// Bookkeeping per memory entry beyond the values (list node, map node, id string).
constexpr std::size_t kMemoryEntryOverhead = 128;
// While band files cannot be written, how often the condition is logged again.
constexpr auto kFailureReportInterval = std::chrono::seconds(60);

void append_number(std::string& s, double v) {
  char buffer[40];
  std::snprintf(buffer, sizeof buffer, "%.17g", v + 0.0);  // + 0.0 turns -0 into +0
  s += buffer;
}

std::string file_name(const std::string& digest, int band) {
  return digest + "-" + std::to_string(band) + std::string(kFileSuffix);
}

std::string errno_text(int error) { return std::strerror(error); }

class ByteWriter {
 public:
  explicit ByteWriter(std::vector<std::byte>& out) : out_(out) {}
  void u32(std::uint32_t v) {
    for (int i = 0; i < 4; ++i) out_.push_back(static_cast<std::byte>(v >> (8 * i)));
  }
  void u64(std::uint64_t v) {
    for (int i = 0; i < 8; ++i) out_.push_back(static_cast<std::byte>(v >> (8 * i)));
  }
  void f64(double v) { u64(std::bit_cast<std::uint64_t>(v)); }
  void bytes(std::string_view s) {
    for (char c : s) out_.push_back(static_cast<std::byte>(c));
  }

 private:
  std::vector<std::byte>& out_;
};

class ByteReader {
 public:
  explicit ByteReader(std::span<const std::byte> in) : in_(in) {}
  std::uint32_t u32() {
    std::uint32_t v = 0;
    for (int i = 0; i < 4; ++i) v |= std::uint32_t(std::to_integer<std::uint8_t>(in_[pos_++])) << (8 * i);
    return v;
  }
  std::uint64_t u64() {
    std::uint64_t v = 0;
    for (int i = 0; i < 8; ++i) v |= std::uint64_t(std::to_integer<std::uint8_t>(in_[pos_++])) << (8 * i);
    return v;
  }
  double f64() { return std::bit_cast<double>(u64()); }
  std::string_view text(std::size_t n) {
    std::string_view s(reinterpret_cast<const char*>(in_.data() + pos_), n);
    pos_ += n;
    return s;
  }
  std::size_t position() const { return pos_; }

 private:
  std::span<const std::byte> in_;
  std::size_t pos_ = 0;
};

std::size_t file_bytes(std::size_t key_length, std::size_t count) {
  return kFixedHeaderBytes + key_length + kDigestBytes + kValueBytes * count;
}

std::vector<std::byte> encode(const std::string& key_text, const BandValues& v) {
  std::vector<std::byte> out;
  out.reserve(file_bytes(key_text.size(), v.values.size()));
  ByteWriter w(out);
  w.bytes(std::string_view(kMagic, sizeof kMagic));
  w.u32(kCoefficientCacheFormatVersion);
  w.u32(static_cast<std::uint32_t>(v.band));
  w.u64(v.values.size());
  w.u32(static_cast<std::uint32_t>(key_text.size()));
  w.bytes(key_text);
  const std::size_t digest_at = out.size();
  out.resize(out.size() + kDigestBytes);
  for (const std::complex<double>& c : v.values) {
    w.f64(c.real());
    w.f64(c.imag());
  }
  // The checksum covers the header too, so a damaged count or band is caught even when the
  // damage happens to keep the file size plausible.
  Sha1 sha;
  sha.update(std::span<const std::byte>(out.data(), digest_at));
  sha.update(std::span<const std::byte>(out.data() + digest_at + kDigestBytes, out.size() - digest_at - kDigestBytes));
  const Sha1Digest digest = sha.finish();
  std::memcpy(out.data() + digest_at, digest.data(), kDigestBytes);
  return out;
}

// nullopt and a reason when the bytes are not exactly the file of (key_text, band).
std::optional<BandValues> decode(std::span<const std::byte> in, const std::string& key_text, int band,
                                 std::string& reason) {
  const std::size_t count = band_size(band);
  const std::size_t expected = file_bytes(key_text.size(), count);
  if (in.size() != expected) {
    reason = "size " + std::to_string(in.size()) + " bytes, expected " + std::to_string(expected) +
             " (truncated or damaged)";
    return std::nullopt;
  }
  ByteReader r(in);
  if (r.text(sizeof kMagic) != std::string_view(kMagic, sizeof kMagic)) {
    reason = "bad magic";
    return std::nullopt;
  }
  if (const std::uint32_t version = r.u32(); version != kCoefficientCacheFormatVersion) {
    reason = "format version " + std::to_string(version) + ", expected " +
             std::to_string(kCoefficientCacheFormatVersion);
    return std::nullopt;
  }
  if (const std::uint32_t b = r.u32(); b != static_cast<std::uint32_t>(band)) {
    reason = "band " + std::to_string(b) + ", expected " + std::to_string(band);
    return std::nullopt;
  }
  if (const std::uint64_t n = r.u64(); n != count) {
    reason = "count " + std::to_string(n) + ", expected " + std::to_string(count);
    return std::nullopt;
  }
  if (const std::uint32_t n = r.u32(); n != key_text.size() || r.text(n) != key_text) {
    reason = "key does not match";
    return std::nullopt;
  }
  const std::size_t digest_at = r.position();
  Sha1 sha;
  sha.update(in.subspan(0, digest_at));
  sha.update(in.subspan(digest_at + kDigestBytes));
  const Sha1Digest digest = sha.finish();
  if (std::memcmp(digest.data(), in.data() + digest_at, kDigestBytes) != 0) {
    reason = "checksum mismatch";
    return std::nullopt;
  }
  r.text(kDigestBytes);
  BandValues v;
  v.band = band;
  v.values.resize(count);
  for (std::complex<double>& c : v.values) {
    const double re = r.f64();
    const double im = r.f64();
    c = {re, im};
  }
  return v;
}

// write(2) until done; false with errno set on failure.
bool write_all(int fd, const std::vector<std::byte>& bytes) {
  std::size_t done = 0;
  while (done < bytes.size()) {
    const ssize_t n = ::write(fd, bytes.data() + done, bytes.size() - done);
    if (n < 0) {
      if (errno == EINTR) continue;
      return false;
    }
    done += static_cast<std::size_t>(n);
  }
  return true;
}

bool read_all(int fd, std::vector<std::byte>& bytes) {
  std::size_t done = 0;
  while (done < bytes.size()) {
    const ssize_t n = ::read(fd, bytes.data() + done, bytes.size() - done);
    if (n < 0) {
      if (errno == EINTR) continue;
      return false;
    }
    if (n == 0) {
      bytes.resize(done);  // shrank since fstat: reported as a size mismatch
      return true;
    }
    done += static_cast<std::size_t>(n);
  }
  return true;
}

// The evaluator of one call, built on its first miss: the vectorised surface-form engine for a
// whole (closed) model — measured 10–40x faster than the fan on 10k–86k triangles
// (bench/exact_bench) — and the fan for a selection, whose open triangle set needs it.
struct TransformSlot {
  int max_band = 0;  // the highest band of the call, sizes the frame engine's phase tables
  bool single = false;  // band(): bands other than the one asked for are stored as a prefetch
  bool walk = false;    // band(b) right after band(b − 1) of the same model: a client walking up
  std::optional<ExactTransform> transform;
  std::optional<ExactFrameEngine> frame_engine;
  bool spectrum_decided = false;  // the cost model ran for this call
  std::optional<CoefficientGrid> grid;  // a full-spectrum fill, bands <= grid->K come from it
};

// K of a full-spectrum fill started by band(b) alone: the next of a few fixed sizes, so that a
// client walking up the bands one request at a time (the server) pays ~1.5x one final fill
// instead of one fill per band.
int lookahead_band(int b) {
  for (int k : {16, 32, 64, 96, 128}) {
    if (b <= k) return k;
  }
  return b;
}

}  // namespace

std::string ModelKey::text() const {
  std::string s = "chihat-bands v" + std::to_string(format_version) + " mesh=" + content_hash + " centre=";
  append_number(s, centre.x);
  s += ',';
  append_number(s, centre.y);
  s += ',';
  append_number(s, centre.z);
  s += " period=";
  append_number(s, period);
  s += " selection=" + selection_hash;
  return s;
}

std::string ModelKey::digest() const { return sha1_hex(text()); }

ModelKey model_key(const ModelSource& source) {
  return ModelKey{source.content_hash, source.frame.centre(), source.frame.period(), source.selection_hash,
                  kCoefficientCacheFormatVersion};
}

Result<ModelSource> make_model_source(std::shared_ptr<const TriangleMesh> mesh, const ModelFrame& frame,
                                      const Selection& selection, const SelectionOptions& options) {
  if (!mesh) return make_error(ErrorCode::kInvalidArgument, "model source: no mesh");
  std::shared_ptr<const std::vector<std::uint32_t>> triangles;
  std::string selection_key = "all";
  if (!selection.is_all()) {
    auto picked = select_triangles(*mesh, selection, options);
    if (!picked) return picked.error();
    // Sorted and unique, so as many as the mesh has means all of them.
    if (picked->size() != mesh->triangles.size()) {
      selection_key = selection_hash(selection);
      triangles = std::make_shared<const std::vector<std::uint32_t>>(std::move(*picked));
    }
  }
  std::string hash = content_hash(*mesh);
  return ModelSource{std::move(mesh), std::move(hash), frame, std::move(triangles), std::move(selection_key)};
}

struct CoefficientCache::State {
  explicit State(CacheOptions o) : options(std::move(o)) {}

  struct MemoryEntry {
    std::string id;
    BandPtr values;
    std::size_t bytes = 0;
  };
  struct DiskEntry {
    std::string name;
    std::uint64_t bytes = 0;
  };
  struct Flight {
    std::promise<Result<BandPtr>> promise;
    std::shared_future<Result<BandPtr>> future;
  };

  const CacheOptions options;
  bool disk_enabled = false;  // fixed after construction
  std::filesystem::path directory;
  std::string nonce;

  mutable std::mutex mutex;  // guards everything below
  std::list<MemoryEntry> lru;  // front: least recently used
  std::unordered_map<std::string, std::list<MemoryEntry>::iterator> memory;
  std::size_t memory_bytes = 0;
  std::unordered_map<std::string, std::shared_ptr<Flight>> flights;
  std::list<DiskEntry> disk_lru;  // front: least recently used
  std::unordered_map<std::string, std::list<DiskEntry>::iterator> disk;
  std::uint64_t disk_bytes = 0;
  std::uint64_t temp_counter = 0;
  // Last band asked for through band() per model key text: a client streaming bands one request
  // at a time (the server) shows up as b − 1, b, b + 1, ..., which the cost model weighs as a range.
  std::unordered_map<std::string, int> last_single;
  CacheStats stats;
  // Reporting of failed writes (disk_store): when the last line was logged, the failure count
  // then, and whether a logged failure still awaits its "written again" line.
  bool failure_reported = false;
  bool failure_unresolved = false;
  std::chrono::steady_clock::time_point last_failure_report{};
  std::uint64_t failures_at_last_report = 0;

  void report(std::string_view line) const {
    if (options.diagnostics) options.diagnostics(line);
  }

  void open_directory();
  BandPtr memory_get_locked(const std::string& id);
  void memory_put_locked(const std::string& id, BandPtr values);
  void disk_touch_locked(const std::string& name, std::uint64_t bytes);
  void disk_forget_locked(const std::string& name);
  std::vector<std::string> disk_evict_locked();
  BandPtr disk_load(const std::string& key_text, const std::string& digest, int band);
  void disk_store(const std::string& key_text, const std::string& digest, const BandValues& values);
  Result<BandPtr> compute(const ModelSource& source, const ModelKey& key, int band, TransformSlot& slot);
  void consider_spectrum(const ModelSource& source, const ModelKey& key, int band, TransformSlot& slot);
  void prefetch(const ModelKey& key, int asked, const CoefficientGrid& grid);
  const SpectrumEngine& spectrum_engine();

  std::once_flag spectrum_once;
  std::optional<SpectrumEngine> spectrum;
  Result<BandPtr> get(const ModelSource& source, const ModelKey& key, const std::string& key_text,
                      const std::string& digest, int band, TransformSlot& slot, BandOrigin* origin);
};

void CoefficientCache::State::open_directory() {
  if (options.disk_directory.empty()) return;
  directory = options.disk_directory;
  std::error_code ec;
  std::filesystem::create_directories(directory, ec);
  if (ec || !std::filesystem::is_directory(directory, ec)) {
    report("coefficient cache: " + directory.string() + ": unusable cache directory (" + ec.message() +
           "); disk tier disabled");
    return;
  }
  struct Found {
    std::filesystem::file_time_type time;
    std::string name;
    std::uint64_t bytes;
  };
  std::vector<Found> found;
  const auto now = std::filesystem::file_time_type::clock::now();
  for (std::filesystem::directory_iterator it(directory, ec), end; !ec && it != end; it.increment(ec)) {
    std::error_code entry_ec;
    if (!it->is_regular_file(entry_ec)) continue;
    const std::string name = it->path().filename().string();
    const auto time = it->last_write_time(entry_ec);
    if (entry_ec) continue;
    if (name.starts_with('.') && name.ends_with(kTempSuffix)) {
      // Left behind by a writer that died between create and rename.
      if (now - time > kStaleTemporaryAge) std::filesystem::remove(it->path(), entry_ec);
      continue;
    }
    if (!name.ends_with(kFileSuffix)) continue;
    const std::uint64_t bytes = it->file_size(entry_ec);
    if (entry_ec) continue;
    found.push_back({time, name, bytes});
  }
  if (ec) {
    report("coefficient cache: " + directory.string() + ": cannot list (" + ec.message() + "); disk tier disabled");
    return;
  }
  std::sort(found.begin(), found.end(), [](const Found& a, const Found& b) { return a.time < b.time; });
  std::random_device entropy;
  char buffer[64];
  std::snprintf(buffer, sizeof buffer, "%ld-%08x%08x", static_cast<long>(::getpid()), entropy(), entropy());
  nonce = buffer;
  disk_enabled = true;
  std::vector<std::string> problems;
  {
    std::lock_guard lock(mutex);
    for (const Found& f : found) disk_touch_locked(f.name, f.bytes);
    problems = disk_evict_locked();
  }
  for (const std::string& p : problems) report(p);
}

BandPtr CoefficientCache::State::memory_get_locked(const std::string& id) {
  auto it = memory.find(id);
  if (it == memory.end()) return nullptr;
  lru.splice(lru.end(), lru, it->second);
  return it->second->values;
}

void CoefficientCache::State::memory_put_locked(const std::string& id, BandPtr values) {
  if (auto it = memory.find(id); it != memory.end()) {
    memory_bytes -= it->second->bytes;
    lru.erase(it->second);
    memory.erase(it);
  }
  const std::size_t bytes = values->bytes() + id.size() + kMemoryEntryOverhead;
  // An entry larger than the whole budget is not kept: admitting it would flush everything else.
  if (bytes > options.memory_budget_bytes) return;
  lru.push_back({id, std::move(values), bytes});
  memory.emplace(id, std::prev(lru.end()));
  memory_bytes += bytes;
  while (memory_bytes > options.memory_budget_bytes) {
    memory_bytes -= lru.front().bytes;
    memory.erase(lru.front().id);
    lru.pop_front();
    ++stats.memory_evictions;
  }
}

void CoefficientCache::State::disk_touch_locked(const std::string& name, std::uint64_t bytes) {
  if (auto it = disk.find(name); it != disk.end()) {
    disk_bytes -= it->second->bytes;
    it->second->bytes = bytes;
    disk_bytes += bytes;
    disk_lru.splice(disk_lru.end(), disk_lru, it->second);
    return;
  }
  disk_lru.push_back({name, bytes});
  disk.emplace(name, std::prev(disk_lru.end()));
  disk_bytes += bytes;
}

void CoefficientCache::State::disk_forget_locked(const std::string& name) {
  auto it = disk.find(name);
  if (it == disk.end()) return;
  disk_bytes -= it->second->bytes;
  disk_lru.erase(it->second);
  disk.erase(it);
}

std::vector<std::string> CoefficientCache::State::disk_evict_locked() {
  // Unlinking under the lock keeps the index and the directory in step (a concurrent rewrite of
  // the same name cannot be unlinked by a stale eviction); it is one syscall per evicted file.
  std::vector<std::string> problems;
  while (disk_bytes > options.disk_budget_bytes && !disk_lru.empty()) {
    const DiskEntry victim = disk_lru.front();
    disk_forget_locked(victim.name);
    const std::filesystem::path path = directory / victim.name;
    if (::unlink(path.c_str()) != 0 && errno != ENOENT) {
      problems.push_back("coefficient cache: " + path.string() + ": cannot evict (" + errno_text(errno) + ")");
    }
    ++stats.disk_evictions;
  }
  return problems;
}

BandPtr CoefficientCache::State::disk_load(const std::string& key_text, const std::string& digest, int band) {
  const std::string name = file_name(digest, band);
  const std::filesystem::path path = directory / name;
  const int fd = ::open(path.c_str(), O_RDONLY | O_CLOEXEC);
  if (fd < 0) {
    const int error = errno;
    if (error != ENOENT) report("coefficient cache: " + path.string() + ": cannot open (" + errno_text(error) + ")");
    std::lock_guard lock(mutex);
    disk_forget_locked(name);  // evicted or removed by someone else
    return nullptr;
  }
  struct stat st {};
  std::vector<std::byte> bytes;
  std::string reason;
  const std::size_t expected = file_bytes(key_text.size(), band_size(band));
  bool read_ok = ::fstat(fd, &st) == 0;
  if (read_ok) {
    // Never allocate what a damaged size field of the filesystem claims: one byte more than
    // expected is enough to know the file is wrong.
    bytes.resize(std::min<std::uint64_t>(static_cast<std::uint64_t>(st.st_size), expected + 1));
    read_ok = read_all(fd, bytes);
  }
  const int read_error = errno;
  ::close(fd);
  if (!read_ok) {
    report("coefficient cache: " + path.string() + ": cannot read (" + errno_text(read_error) + ")");
    return nullptr;
  }
  std::optional<BandValues> decoded = decode(bytes, key_text, band, reason);
  if (!decoded) {
    report("coefficient cache: " + path.string() + ": damaged file (" + reason + "); deleted, recomputing");
    ::unlink(path.c_str());
    std::lock_guard lock(mutex);
    disk_forget_locked(name);
    ++stats.corrupt_files;
    return nullptr;
  }
  // Refresh the mtime so least-recently-used order survives a restart; failure only costs order.
  ::utimensat(AT_FDCWD, path.c_str(), nullptr, 0);
  {
    std::lock_guard lock(mutex);
    disk_touch_locked(name, expected);
  }
  return std::make_shared<const BandValues>(std::move(*decoded));
}

void CoefficientCache::State::disk_store(const std::string& key_text, const std::string& digest,
                                         const BandValues& values) {
  const std::vector<std::byte> bytes = encode(key_text, values);
  const std::string name = file_name(digest, values.band);
  std::uint64_t serial = 0;
  {
    std::lock_guard lock(mutex);
    serial = ++temp_counter;
  }
  const std::filesystem::path path = directory / name;
  const std::filesystem::path temp = directory / ("." + name + "." + nonce + "-" + std::to_string(serial) +
                                                  std::string(kTempSuffix));
  auto fail = [&](const char* what, int error) {
    ::unlink(temp.c_str());
    // A full disk fails every band of every stream, and small files may still fit between
    // failures: one line a minute at most, not one per band or per flap, so the log stays
    // readable while bands are served from memory.
    bool log = false;
    std::uint64_t failed = 0;
    {
      std::lock_guard lock(mutex);
      ++stats.disk_write_failures;
      stats.disk_write_failing = true;
      const auto now = std::chrono::steady_clock::now();
      if (!failure_reported || now - last_failure_report >= kFailureReportInterval) {
        log = true;
        failure_reported = true;
        last_failure_report = now;
        failed = stats.disk_write_failures - failures_at_last_report;
        failures_at_last_report = stats.disk_write_failures;
      }
      failure_unresolved = failure_unresolved || log;
    }
    if (log) {
      report("coefficient cache: " + temp.string() + ": " + what + " failed (" + errno_text(error) +
             "); band not persisted, serving from memory (" + std::to_string(failed) +
             " failed write(s) since the last report; counted in chihat_cache_disk_write_failures_total, "
             "reported at most once a minute)");
    }
  };
  const int fd = ::open(temp.c_str(), O_WRONLY | O_CREAT | O_EXCL | O_CLOEXEC, 0644);
  if (fd < 0) return fail("create", errno);
  if (!write_all(fd, bytes)) {
    const int error = errno;
    ::close(fd);
    return fail("write", error);
  }
  if (::fsync(fd) != 0) {
    const int error = errno;
    ::close(fd);
    return fail("fsync", error);
  }
  if (::close(fd) != 0) return fail("close", errno);
  if (::rename(temp.c_str(), path.c_str()) != 0) return fail("rename", errno);
  // The rename is durable only once the directory entry is.
  const int dir_fd = ::open(directory.c_str(), O_RDONLY | O_DIRECTORY | O_CLOEXEC);
  if (dir_fd >= 0) {
    ::fsync(dir_fd);
    ::close(dir_fd);
  }
  std::vector<std::string> problems;
  bool recovered = false;
  {
    std::lock_guard lock(mutex);
    ++stats.disk_writes;
    stats.disk_write_failing = false;
    // Said once per reported failure, so a flapping disk logs one pair a minute at most.
    recovered = std::exchange(failure_unresolved, false);
    disk_touch_locked(name, bytes.size());
    problems = disk_evict_locked();
  }
  if (recovered) report("coefficient cache: " + directory.string() + ": band files are written again");
  for (const std::string& p : problems) report(p);
}

Result<BandPtr> CoefficientCache::State::compute(const ModelSource& source, const ModelKey& key, int band,
                                                 TransformSlot& slot) {
  if (!slot.transform && !slot.frame_engine && !slot.spectrum_decided) {
    if (!source.mesh) return make_error(ErrorCode::kInvalidArgument, "coefficient cache: model source has no mesh");
    const TriangleMesh& mesh = *source.mesh;
    std::vector<std::uint32_t> all;
    std::span<const std::uint32_t> picked;
    if (source.triangles) {
      picked = *source.triangles;
    } else {
      all.resize(mesh.triangles.size());
      for (std::size_t i = 0; i < all.size(); ++i) all[i] = static_cast<std::uint32_t>(i);
      picked = all;
    }
    // ExactTransform indexes with at(): validate here so bad input is a Result, not an exception.
    for (std::uint32_t t : picked) {
      if (t >= mesh.triangles.size()) {
        return make_error(ErrorCode::kInvalidArgument,
                          "coefficient cache: selected triangle " + std::to_string(t) + " out of range");
      }
      for (std::uint32_t v : mesh.triangles[t]) {
        if (v >= mesh.vertices.size()) {
          return make_error(ErrorCode::kInvalidMesh, "coefficient cache: triangle " + std::to_string(t) +
                                                         " has a vertex index out of range");
        }
      }
    }
    if (source.triangles) {
      // Apex at the frame centre: the coefficients then need no phase, and the fans of a
      // partition of the triangles sum to the whole.
      slot.transform.emplace(mesh, picked, source.frame.centre());
    }
  }
  if (!source.triangles && !slot.spectrum_decided) consider_spectrum(source, key, band, slot);
  const bool from_grid = slot.grid && band <= slot.grid->K;
  if (!from_grid && !source.triangles && (!slot.frame_engine || slot.frame_engine->max_band() < band)) {
    // Built only when needed: its phase tables cost O(V·max_band), wasted when a spectrum serves.
    slot.frame_engine.emplace(*source.mesh, source.frame, std::max(slot.max_band, band));
  }
  if (options.on_compute) options.on_compute(key, band);
  const std::vector<Wavenumber> ks = band_wavenumbers(band);
  auto values = std::make_shared<BandValues>();
  values->band = band;
  if (from_grid) {
    values->values.reserve(ks.size());
    for (const Wavenumber& k : ks) values->values.push_back(slot.grid->at(k));
  } else {
    values->values = slot.frame_engine ? slot.frame_engine->coefficients(ks, options.eval)
                                       : fourier_coefficients(*slot.transform, source.frame, ks, options.eval);
  }
  {
    std::lock_guard lock(mutex);
    ++stats.computed_bands;
    stats.computed_coefficients += ks.size();
  }
  return BandPtr(std::move(values));
}

const SpectrumEngine& CoefficientCache::State::spectrum_engine() {
  std::call_once(spectrum_once, [this] {
    SpectrumOptions o;
    o.tolerance = options.spectrum_tolerance;
    o.threads = options.eval.threads;
    o.fft_effort = options.spectrum_measure_fft ? nufft::FftEffort::kMeasure : nufft::FftEffort::kEstimate;
    // Fills are rare and a server should not hold a 0.5 GB grid between them.
    o.keep_fine_grids = false;
    // Planning a K = 64 grid with FFTW_MEASURE takes seconds; wisdom next to the bands makes
    // that a one-time cost per machine rather than per process.
    if (disk_enabled && options.spectrum_measure_fft) o.fftw_wisdom_file = (directory / ".fftw-wisdom").string();
    spectrum.emplace(std::move(o));
  });
  return *spectrum;
}

void CoefficientCache::State::consider_spectrum(const ModelSource& source, const ModelKey& key, int band,
                                                TransformSlot& slot) {
  slot.spectrum_decided = true;
  if (!(options.spectrum_tolerance > 0) || options.spectrum_max_band < 1) return;
  const int cap = std::min(options.spectrum_max_band, SpectrumEngine::kMaxBand);
  const int K = std::min(cap, slot.single ? lookahead_band(band) : slot.max_band);
  if (K < band) return;
  // What the exact engine would do: band alone for an isolated band(), band..K for bands() or a
  // walk (bands above K are computed exactly either way).
  std::size_t pairs_per_triangle = 0;
  for (int b = band; b <= (slot.single && !slot.walk ? band : K); ++b) pairs_per_triangle += band_size(b);
  const TriangleMesh& mesh = *source.mesh;
  const double exact =
      SpectrumEngine::estimated_frame_seconds(mesh.triangles.size(), pairs_per_triangle, options.eval.threads);
  // Cheap triage before the O(T) estimate: the spectrum costs at least its FFT.
  if (exact < SpectrumEngine::kMinSpectrumSeconds) return;
  const SpectrumEngine& engine = spectrum_engine();
  const double full = engine.estimated_seconds(mesh, source.frame, K, options.eval.threads);
  if (!(full * SpectrumEngine::kFillMargin < exact)) return;
  if (slot.single && slot.walk) {
    // A streaming client sees band b only after the whole fill: allow at most walk_latency times
    // band b's own exact time, so low bands stay quick and only expensive bands trigger fills.
    const double alone =
        SpectrumEngine::estimated_frame_seconds(mesh.triangles.size(), band_size(band), options.eval.threads);
    if (!(full * SpectrumEngine::kFillMargin < options.spectrum_walk_latency * alone)) return;
  }
  auto grid = engine.coefficients(mesh, source.frame, K);
  if (!grid) {
    // Out of memory for the fine grid, say: the exact engine still answers.
    report("coefficient cache: full-spectrum fill of K = " + std::to_string(K) + " failed (" + grid.error().message +
           "); computing bands exactly");
    return;
  }
  slot.grid.emplace(std::move(*grid));
  {
    std::lock_guard lock(mutex);
    ++stats.spectrum_fills;
  }
  if (slot.single) prefetch(key, band, *slot.grid);
}

void CoefficientCache::State::prefetch(const ModelKey& key, int asked, const CoefficientGrid& grid) {
  const std::string key_text = key.text();
  const std::string digest = sha1_hex(key_text);
  for (int b = 0; b <= grid.K; ++b) {
    if (b == asked) continue;
    const std::string id = key_text + '#' + std::to_string(b);
    bool on_disk = false;
    {
      std::lock_guard lock(mutex);
      if (memory.count(id)) continue;
      on_disk = disk.count(file_name(digest, b)) != 0;
    }
    auto values = std::make_shared<BandValues>();
    values->band = b;
    const std::vector<Wavenumber> ks = band_wavenumbers(b);
    values->values.reserve(ks.size());
    for (const Wavenumber& k : ks) values->values.push_back(grid.at(k));
    {
      std::lock_guard lock(mutex);
      memory_put_locked(id, values);
      ++stats.prefetched_bands;
    }
    if (disk_enabled && !on_disk) disk_store(key_text, digest, *values);
  }
}

Result<BandPtr> CoefficientCache::State::get(const ModelSource& source, const ModelKey& key,
                                             const std::string& key_text, const std::string& digest, int band,
                                             TransformSlot& slot, BandOrigin* origin) {
  const std::string id = key_text + '#' + std::to_string(band);
  std::shared_ptr<Flight> flight;
  bool leader = false;
  {
    std::lock_guard lock(mutex);
    if (BandPtr hit = memory_get_locked(id)) {
      ++stats.memory_hits;
      if (origin) *origin = BandOrigin::kMemory;
      return hit;
    }
    auto [it, inserted] = flights.try_emplace(id);
    if (inserted) {
      it->second = std::make_shared<Flight>();
      it->second->future = it->second->promise.get_future().share();
      leader = true;
    } else {
      ++stats.shared_waits;
    }
    flight = it->second;
  }
  if (!leader) {
    if (origin) *origin = BandOrigin::kShared;
    return flight->future.get();
  }
  BandOrigin how = BandOrigin::kComputed;
  std::optional<Result<BandPtr>> result;
  try {
    if (BandPtr loaded = disk_enabled ? disk_load(key_text, digest, band) : nullptr) {
      how = BandOrigin::kDisk;
      result.emplace(std::move(loaded));
    } else {
      result.emplace(compute(source, key, band, slot));
    }
  } catch (...) {
    // Waiters must not hang on a leader that failed by exception (out of memory).
    {
      std::lock_guard lock(mutex);
      flights.erase(id);
    }
    flight->promise.set_exception(std::current_exception());
    throw;
  }
  {
    std::lock_guard lock(mutex);
    if (result->ok()) {
      memory_put_locked(id, result->value());
      if (how == BandOrigin::kDisk) ++stats.disk_hits;
    }
  }
  flight->promise.set_value(*result);
  // Waiters are released before the file is written (they need not wait for the fsyncs), but
  // the flight stays registered until it is: a request arriving after a memory eviction and
  // before the rename gets the finished value instead of computing it again.
  struct Unregister {
    State& state;
    const std::string& id;
    ~Unregister() {
      std::lock_guard lock(state.mutex);
      state.flights.erase(id);
    }
  } unregister{*this, id};
  if (how == BandOrigin::kComputed && result->ok() && disk_enabled) disk_store(key_text, digest, *result->value());
  if (origin) *origin = how;
  return std::move(*result);
}

CoefficientCache::CoefficientCache(CacheOptions options) : state_(std::make_unique<State>(std::move(options))) {
  state_->open_directory();
}

CoefficientCache::~CoefficientCache() = default;

Result<BandPtr> CoefficientCache::band(const ModelSource& source, int b, BandOrigin* origin) {
  if (b < 0 || b > kMaxSupportedBand) {
    return make_error(ErrorCode::kInvalidArgument, "coefficient cache: band " + std::to_string(b) +
                                                       " outside 0.." + std::to_string(kMaxSupportedBand));
  }
  const ModelKey key = model_key(source);
  const std::string text = key.text();
  TransformSlot slot;
  slot.max_band = b;
  slot.single = true;
  {
    std::lock_guard lock(state_->mutex);
    // Bounded: forgetting a walk only costs one band computed the exact way.
    if (state_->last_single.size() > 4096) state_->last_single.clear();
    auto [it, inserted] = state_->last_single.try_emplace(text, b);
    slot.walk = !inserted && it->second == b - 1;
    it->second = b;
  }
  return state_->get(source, key, text, sha1_hex(text), b, slot, origin);
}

Result<std::vector<BandPtr>> CoefficientCache::bands(const ModelSource& source, int from, int to,
                                                     const CacheProgress& progress) {
  if (from < 0 || to > kMaxSupportedBand || from > to) {
    return make_error(ErrorCode::kInvalidArgument, "coefficient cache: band range " + std::to_string(from) + ".." +
                                                       std::to_string(to) + " invalid (0 <= from <= to <= " +
                                                       std::to_string(kMaxSupportedBand) + ")");
  }
  const ModelKey key = model_key(source);
  const std::string text = key.text();
  const std::string digest = sha1_hex(text);
  TransformSlot slot;  // built on the first miss, shared by the rest of the range
  slot.max_band = to;
  std::vector<BandPtr> out;
  out.reserve(static_cast<std::size_t>(to - from + 1));
  for (int b = from; b <= to; ++b) {
    BandOrigin origin = BandOrigin::kComputed;
    auto r = state_->get(source, key, text, digest, b, slot, &origin);
    if (!r) return r.error();
    out.push_back(std::move(r.value()));
    if (progress) progress(b, origin);
  }
  return out;
}

Result<bool> CoefficientCache::put(const ModelKey& key, BandPtr values) {
  if (!values || values->band < 0 || values->band > kMaxSupportedBand ||
      values->values.size() != band_size(values->band)) {
    return make_error(ErrorCode::kInvalidArgument, "coefficient cache: put of a malformed band");
  }
  const std::string text = key.text();
  {
    std::lock_guard lock(state_->mutex);
    state_->memory_put_locked(text + '#' + std::to_string(values->band), values);
  }
  if (state_->disk_enabled) state_->disk_store(text, sha1_hex(text), *values);
  return true;
}

BandPtr CoefficientCache::find(const ModelKey& key, int b) {
  if (b < 0 || b > kMaxSupportedBand) return nullptr;
  const std::string text = key.text();
  const std::string id = text + '#' + std::to_string(b);
  {
    std::lock_guard lock(state_->mutex);
    if (BandPtr hit = state_->memory_get_locked(id)) {
      ++state_->stats.memory_hits;
      return hit;
    }
  }
  if (!state_->disk_enabled) return nullptr;
  BandPtr loaded = state_->disk_load(text, sha1_hex(text), b);
  if (loaded) {
    std::lock_guard lock(state_->mutex);
    ++state_->stats.disk_hits;
    state_->memory_put_locked(id, loaded);
  }
  return loaded;
}

void CoefficientCache::clear_memory() {
  std::lock_guard lock(state_->mutex);
  state_->lru.clear();
  state_->memory.clear();
  state_->memory_bytes = 0;
}

CacheStats CoefficientCache::stats() const {
  std::lock_guard lock(state_->mutex);
  CacheStats s = state_->stats;
  s.memory_entries = state_->memory.size();
  s.memory_bytes = state_->memory_bytes;
  s.disk_files = state_->disk.size();
  s.disk_bytes = state_->disk_bytes;
  s.disk_enabled = state_->disk_enabled;
  return s;
}

}  // namespace chihat
