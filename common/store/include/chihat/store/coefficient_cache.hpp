#pragma once
// CoefficientCache: coefficient bands (bands.hpp) of models, computed lazily and kept in an
// in-memory LRU with a byte budget, backed by an optional on-disk directory that survives
// restarts.
//
// A model is a ModelSource: a mesh, its content hash (content_hash.hpp), a model frame
// (model_frame.hpp) and a triangle selection (selection.hpp). Its ModelKey — content hash,
// frame centre and period, selection hash, cache format version — names its bands; anything
// that changes the coefficients changes the key. Values are the Fourier-series coefficients
// c_k = F(k/L)·exp(2πi k·c/L)/L³ (dimensionless: volume fractions of the period cube) of the
// selection's fan from the frame centre, stored exactly as complex<double>, in the canonical
// order of band_wavenumbers(b).
//
// Disk layout: one file per (key, band), "<sha1(key text)>-<band>.chb", written atomically
// (temporary file in the same directory, write, fsync, rename, fsync of the directory). Each is
// a band file (band_file.hpp, the format of `chihat bands` too) holding that one band in float64,
// the key's frame and the key text, SHA-1 checked, and with CacheOptions::band_key an HMAC of it
// all (a forger without the key cannot write an entry this cache serves).
// A file that fails any check (size, magic, version, key, band, frame, checksum, MAC) is reported
// through CacheOptions::diagnostics, deleted, recomputed and rewritten; it is never served.
// With CacheOptions::shared_store, a miss in memory and on disk reads the shared store next and,
// absent there, takes its lease before computing (another process holding it: poll the store
// until its lease ends); computed and stored bands are saved to it too, and a shared hit is
// kept on disk and in memory like a computed band. Its entries are checked like disk files.
// Disk eviction removes the least recently used files first (file mtime, refreshed on a hit, so
// the order survives restarts) once the directory holds more than disk_budget_bytes.
//
// Thread safety: every method may be called concurrently. Concurrent requests for the same
// missing (key, band) compute it once (single flight): one thread computes, the others wait for
// its result. Returned BandValues are immutable and shared; they stay valid after eviction.
// Several processes may share a directory (atomic renames keep files whole), but each enforces
// the disk budget only over the files it knows of.
//
// Complexity: a memory hit is O(key length); a disk hit reads and checksums O(band size) bytes;
// a miss is computed by the BandPlanner (band_planner.hpp: which engine, in what steps, engines
// kept per model), which the cache calls and stores the results of; it makes no engine decisions
// of its own. band_size(b) ≈ 2π b². A band() may pass the step of a plan (a stream's): the band
// is then computed as that step says — a fill stores every band <= K it makes — so that a stream
// planned once gets exact low bands at once and fills when they pay. bands() plans its range.

#include <complex>
#include <cstddef>
#include <cstdint>
#include <filesystem>
#include <functional>
#include <memory>
#include <string>
#include <string_view>
#include <vector>

#include "chihat/bands/bands.hpp"
#include "chihat/exact/exact_transform.hpp"
#include "chihat/store/band_planner.hpp"
#include "chihat/store/shared_band_store.hpp"
#include "chihat/mesh/mesh.hpp"
#include "chihat/exact/model_frame.hpp"
#include "chihat/base/hmac.hpp"
#include "chihat/base/result.hpp"
#include "chihat/mesh/selection.hpp"

namespace chihat {

// Bumped whenever the meaning of stored values changes: old files then no longer match any key
// (and are reported and deleted when met). It is part of the key text, hence of the HTTP ETags,
// so a change of the file layout alone does not bump it: the band file carries its own version,
// and entries in the layout before band files ("CHIHATCB") are deleted and recomputed when met.
inline constexpr std::uint32_t kCoefficientCacheFormatVersion = 1;

struct BandValues {
  int band = 0;
  std::vector<std::complex<double>> values;  // c_k for band_wavenumbers(band), same order
  // Memory charged to the cache budget for this entry.
  std::size_t bytes() const { return sizeof(BandValues) + values.capacity() * sizeof(std::complex<double>); }
};
using BandPtr = std::shared_ptr<const BandValues>;

struct ModelKey {
  std::string content_hash;    // content_hash(mesh)
  Vec3 centre{};               // frame centre, mesh units
  double period = 0;           // frame period L, mesh units
  std::string selection_hash;  // selection_hash(selection); "all" for the whole model
  std::uint32_t format_version = kCoefficientCacheFormatVersion;
  // The tolerance of full-spectrum fills, relative to V/L³: 0, the planner's spectrum_tolerance
  // (the default, tightest); > 0, a looser one asked for (ModelSource::fill_tolerance). Bands
  // keyed with a loose tolerance are never served for the default key; the default key's bands
  // serve loose requests too (CoefficientCache's look-ups fall back to default_tolerance()).
  double fill_tolerance = 0;

  // "chihat-bands v<version> mesh=<hash> centre=<x>,<y>,<z> period=<L> selection=<hash>"
  // [" fill-tolerance=<t>" when fill_tolerance > 0], numbers in %.17g: equal texts ⇔ equal keys.
  std::string text() const;
  // This key with fill_tolerance 0.
  ModelKey default_tolerance() const;
  // SHA-1 of text(), 40 hex digits (disk file names).
  std::string digest() const;
  friend bool operator==(const ModelKey&, const ModelKey&) = default;
};

// What the cache computes from. Owns shared references, so a source may outlive its creator.
// The cache trusts content_hash and selection_hash to describe mesh and triangles (as
// make_model_source makes them); it validates the indices before computing.
struct ModelSource {
  std::shared_ptr<const TriangleMesh> mesh;
  std::string content_hash;
  ModelFrame frame;
  std::shared_ptr<const std::vector<std::uint32_t>> triangles;  // selected indices; null: every triangle
  std::string selection_hash = "all";
  // Full-spectrum fills of this source within fill_tolerance·V/L³ (0: the planner's default).
  // Only a tolerance looser than the planner's spectrum_tolerance makes a difference; the caller
  // bounds it (the server: ServerLimits). Exact, volume and derived bands are exact whatever it is.
  double fill_tolerance = 0;
};

// Builds a source: hashes the mesh (O(V + T)) and selects (selection.hpp). A selection that
// picks every triangle is keyed as "all", so it shares the whole model's cache entries.
Result<ModelSource> make_model_source(std::shared_ptr<const TriangleMesh> mesh, const ModelFrame& frame,
                                      const Selection& selection = Selection::all(),
                                      const SelectionOptions& options = {});
ModelKey model_key(const ModelSource& source);

enum class BandOrigin {
  kMemory,    // served from the in-memory LRU
  kDisk,      // read back from the cache directory
  kComputed,  // computed by this call
  kShared,    // computed by a concurrent call for the same band, which this one waited for
  kSharedStore,  // read from the shared band store (another process computed it)
};

struct CacheOptions {
  std::size_t memory_budget_bytes = std::size_t{512} << 20;
  std::filesystem::path disk_directory;                      // empty: memory only; created if missing
  std::uint64_t disk_budget_bytes = std::uint64_t{4} << 30;
  // Receives one line per problem met (damaged file, failed write, unusable directory). May be
  // called from any requesting thread, concurrently; must not call back into the cache.
  std::function<void(std::string_view)> diagnostics;
  // Called before each band is computed (not for hits); for tests and instrumentation.
  std::function<void(const ModelKey&, int band)> on_compute;
  // A store shared with other processes, consulted after memory and disk and before computing,
  // with its leases as single flight across processes (shared_band_store.hpp); null: none.
  std::shared_ptr<SharedBandStore> shared_store;
  // A key for the band files this cache writes and reads, disk and shared store alike: non-null,
  // every entry written carries an HMAC-SHA-256 under it (band file version 3) and an entry read
  // whose MAC is missing or wrong is damage (reported, deleted, recomputed, never served); null,
  // entries carry the SHA-1 only and any MAC is ignored. docs/RELIABILITY.md, "Keyed band files".
  std::shared_ptr<const SecretKey> band_key;
  // The planner's options (engines, fills, kept engines) when the cache makes its own planner;
  // its diagnostics default to the cache's.
  PlannerOptions planner;
};

struct CacheStats {
  std::uint64_t memory_hits = 0;
  std::uint64_t disk_hits = 0;
  std::uint64_t shared_waits = 0;          // requests that waited for another thread's computation
  std::uint64_t computed_bands = 0;
  std::uint64_t computed_coefficients = 0;
  std::uint64_t memory_evictions = 0;
  std::uint64_t disk_writes = 0;
  std::uint64_t disk_write_failures = 0;
  // True from a failed band-file write (disk full, EFBIG, EIO, ...) until the next one succeeds.
  // Failed writes are reported through diagnostics once a minute at most (with the count since
  // the last report), and the next successful write after a report says so once.
  bool disk_write_failing = false;
  std::uint64_t disk_evictions = 0;
  std::uint64_t corrupt_files = 0;         // detected, reported and deleted
  std::uint64_t spectrum_fills = 0;        // full-spectrum (SpectrumEngine) computations
  std::uint64_t prefetched_bands = 0;      // bands a band() fill stored beyond the one asked for
  std::uint64_t derived_bands = 0;         // selection bands derived from a nearby selection's
  std::uint64_t shared_hits = 0;           // bands read from the shared store
  std::uint64_t shared_writes = 0;         // bands saved to it
  std::uint64_t shared_lease_waits = 0;    // misses that waited for another process's lease
  std::uint64_t shared_damaged = 0;        // entries refused by the checks (recomputed)
  std::size_t memory_entries = 0;
  std::size_t memory_bytes = 0;
  std::size_t disk_files = 0;
  std::uint64_t disk_bytes = 0;
  bool disk_enabled = false;
};

// Called once per band as it becomes available, in increasing band order, on the calling thread.
using CacheProgress = std::function<void(int band, BandOrigin origin)>;

class CoefficientCache {
 public:
  // Never fails: an unusable disk directory is reported through diagnostics and disables the
  // disk tier (stats().disk_enabled). Scans the directory (O(files)), removes stale temporaries
  // and evicts down to the disk budget.
  // `planner`: the planner computing misses (shared, e.g. with a server's precomputation);
  // nullptr: one made from options.planner.
  explicit CoefficientCache(CacheOptions options, std::shared_ptr<BandPlanner> planner = nullptr);
  ~CoefficientCache();
  CoefficientCache(const CoefficientCache&) = delete;
  CoefficientCache& operator=(const CoefficientCache&) = delete;

  // Band b (0 <= b <= kMaxSupportedBand) of the source, from memory, disk or computed (as `step`
  // of a plan says when given and covering b, else as a plan of b alone).
  Result<BandPtr> band(const ModelSource& source, int b, BandOrigin* origin = nullptr, const PlanStep* step = nullptr);
  // The planner's plan for bands from..to given what this cache holds now.
  Result<BandPlan> plan(const ModelSource& source, int from, int to);
  BandPlanner& planner();
  // Bands from..to inclusive, planned once; only the missing ones are computed.
  Result<std::vector<BandPtr>> bands(const ModelSource& source, int from, int to,
                                     const CacheProgress& progress = {});
  // Stores values obtained elsewhere (an incremental update, mesh_edit.hpp) under `key`, in
  // memory and on disk. kInvalidArgument when the band or the value count is wrong.
  Result<bool> put(const ModelKey& key, BandPtr values);
  // Memory or disk only, never computes; nullptr when absent.
  BandPtr find(const ModelKey& key, int b);
  // Drops every in-memory entry (the disk tier is kept).
  void clear_memory();

  CacheStats stats() const;

 private:
  struct State;
  std::unique_ptr<State> state_;
};

}  // namespace chihat
