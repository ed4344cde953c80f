// The disk tier of CoefficientCache: band files in the cache directory (cache_entry_file.hpp),
// an LRU index of them under a byte budget, and crash-safe writes (base/atomic_file.hpp).
#include <fcntl.h>
#include <sys/stat.h>
#include <unistd.h>

#include <algorithm>
#include <cerrno>
#include <cmath>
#include <complex>
#include <cstdio>
#include <cstring>
#include <random>
#include <utility>

#include "cache_entry_file.hpp"
#include "cache_state.hpp"
#include "chihat/bands/bands.hpp"
#include "chihat/base/atomic_file.hpp"

namespace chihat {
namespace {

using namespace store_detail;

std::string errno_text(int error) { return std::strerror(error); }

}  // namespace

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

// A file can pass every check of its format — a forged one carries a recomputed checksum — and
// still hold values no solid has: a whole model's coefficients satisfy |c_k| <= c_0 = V/L³ <= 1
// (|F(ω)| <= V; the solid lies in its period cube), with c_0 itself when band 0 is in memory.
// A value above the bound is damage, never data. (Selections' fans have no such simple bound.)
bool CoefficientCache::State::within_bound_of_solid(const ModelKey& key, const std::string& key_text,
                                                    const BandValues& values, std::string& reason) {
  if (key.selection_hash != "all") return true;
  double bound = 1;
  if (values.band != 0) {
    std::lock_guard lock(mutex);
    if (BandPtr zero = memory_get_locked(key_text + "#0"); zero && !zero->values.empty()) {
      bound = std::abs(zero->values[0]);
    }
  }
  const double limit = bound * (1 + 1e-9);
  for (std::size_t i = 0; i < values.values.size(); ++i) {
    if (!(std::abs(values.values[i]) <= limit)) {
      char text[160];
      std::snprintf(text, sizeof text, "coefficient #%zu has |c| = %.6g, above the bound V/L^3 = %.6g of its solid", i,
                    std::abs(values.values[i]), bound);
      reason = text;
      return false;
    }
  }
  return true;
}

BandPtr CoefficientCache::State::disk_load(const ModelKey& key, const std::string& key_text, const std::string& digest,
                                           int band) {
  const std::string name = file_name(digest, band);
  const std::filesystem::path path = directory / name;
  // O_NONBLOCK: a FIFO under a band file's name must not block the worker (or the start-up
  // scan of bands_available) waiting for a writer; it is refused below as not a regular file.
  const int fd = ::open(path.c_str(), O_RDONLY | O_CLOEXEC | O_NONBLOCK);
  if (fd < 0) {
    const int error = errno;
    if (error != ENOENT) report("coefficient cache: " + path.string() + ": cannot open (" + errno_text(error) + ")");
    std::lock_guard lock(mutex);
    disk_forget_locked(name);  // evicted or removed by someone else
    return nullptr;
  }
  struct stat st {};
  std::string bytes;
  std::string reason;
  // The larger of the two layouts (with and without a MAC): decode tells which the file has.
  const std::size_t expected = file_bytes(key_text.size(), band, true);
  bool read_ok = ::fstat(fd, &st) == 0;
  if (read_ok && !S_ISREG(st.st_mode)) {
    ::close(fd);
    report("coefficient cache: " + path.string() +
           ": damaged file (not a regular file: a FIFO, device or directory under a band file's name); removed, "
           "recomputing");
    ::unlink(path.c_str());  // fails for a directory, which then stays: every write will report it
    std::lock_guard lock(mutex);
    disk_forget_locked(name);
    ++stats.corrupt_files;
    return nullptr;
  }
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
  EntryProblem problem = EntryProblem::kDamaged;
  std::optional<BandValues> decoded = decode(bytes, key, key_text, band, options.band_key.get(), problem, reason);
  if (decoded && !within_bound_of_solid(key, key_text, *decoded, reason)) decoded.reset();
  if (!decoded) {
    const bool damaged = problem == EntryProblem::kDamaged;
    report("coefficient cache: " + path.string() + (damaged ? ": damaged file (" : ": outdated file (") + reason +
           "); deleted, recomputing");
    ::unlink(path.c_str());
    std::lock_guard lock(mutex);
    disk_forget_locked(name);
    if (damaged) ++stats.corrupt_files;
    return nullptr;
  }
  // Refresh the mtime so least-recently-used order survives a restart; failure only costs order.
  ::utimensat(AT_FDCWD, path.c_str(), nullptr, 0);
  {
    std::lock_guard lock(mutex);
    disk_touch_locked(name, bytes.size());
  }
  return std::make_shared<const BandValues>(std::move(*decoded));
}

void CoefficientCache::State::disk_store(const ModelKey& key, const std::string& key_text, const std::string& digest,
                                         const BandValues& values) {
  const Result<std::string> encoded = encode(key, key_text, values, options.band_key.get());
  if (!encoded) {
    report("coefficient cache: band " + std::to_string(values.band) + " of " + key_text + " not persisted (" +
           encoded.error().message + ")");
    return;
  }
  const std::string& bytes = *encoded;
  const std::string name = file_name(digest, values.band);
  std::uint64_t serial = 0;
  {
    std::lock_guard lock(mutex);
    serial = ++temp_counter;
  }
  const std::filesystem::path path = directory / name;
  const std::filesystem::path temp = directory / ("." + name + "." + nonce + "-" + std::to_string(serial) +
                                                  std::string(kTempSuffix));
  // replace_file has removed the temporary.
  auto fail = [&](std::string_view what, int error) {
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
      report("coefficient cache: " + temp.string() + ": " + std::string(what) + " failed (" + errno_text(error) +
             "); band not persisted, serving from memory (" + std::to_string(failed) +
             " failed write(s) since the last report; counted in chihat_cache_disk_write_failures_total, "
             "reported at most once a minute)");
    }
  };
  if (const auto failure = replace_file(path, temp, std::as_bytes(std::span(bytes)), TemporaryMode::kExclusive)) {
    return fail(failure->step, failure->error);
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

}  // namespace chihat
