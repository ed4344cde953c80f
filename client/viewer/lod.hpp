#pragma once
// The viewer's data path: where bands come from (BandSource: BandStore for the offline modes,
// filled by a loader thread; the network source wraps chihat::client::StreamClient) and the
// reconstruction of levels of detail off the GUI thread (LodWorker).
//
// Units: positions in mesh units; LodMesh stores them as float32 relative to an origin (the model
// frame's centre) so that the GPU keeps its precision. Times in seconds (steady clock).
// Ownership: LodWorker borrows its BandSource (which must outlive it); LodMesh results are shared,
// immutable. Thread safety: every BandSource, BandStore and LodWorker member may be called from
// any thread.

#include <chrono>
#include <complex>
#include <condition_variable>
#include <cstdint>
#include <map>
#include <memory>
#include <mutex>
#include <optional>
#include <span>
#include <string>
#include <thread>
#include <vector>

#include "chihat/mesh/mesh.hpp"
#include "chihat/recon/reconstruct.hpp"

namespace chihat::viewer {

// Counters of the stream feeding the store, for the panel and the screenshot's wait.
struct StreamFigures {
  std::string status;            // "connecting", "streaming", "complete", ... one line
  std::string error;             // non-empty once the source failed; one line naming the cause
  int first_band = 0, last_band = -1;  // the range requested (last_band = -1: not known yet)
  int bands_received = 0;
  std::size_t coefficients = 0;  // values received
  std::size_t bytes = 0;         // payload bytes received (0 offline)
  double seconds = 0;            // since the source started, to the latest band
  bool finished = false;         // the source will add nothing more to this generation
};

// What the LodWorker and the panel read. A generation is one stream (a new selection starts a
// new one); bands of an older generation are never mixed into a newer one.
class BandSource {
 public:
  virtual ~BandSource() = default;
  virtual std::uint64_t generation() const = 0;
  virtual StreamFigures figures() const = 0;
  // The highest b with bands 0..b all present (-1 when band 0 is missing).
  virtual int contiguous_band() const = 0;
  // A copy of bands 0..b of the current generation when all are present (its number in
  // *generation). O(cumulative_size(b)).
  virtual std::optional<ModelBands> prefix(int b, std::uint64_t* generation) const = 0;
  // Increases with every change; wait_for_change returns once it differs from seen_version.
  virtual std::uint64_t version() const = 0;
  virtual void wait_for_change(std::uint64_t seen_version, std::chrono::milliseconds timeout) const = 0;
};

class BandStore final : public BandSource {
 public:
  // Starts a new generation (a new stream, e.g. another selection): forgets the bands held.
  // Returns the generation number, which every later call for that stream passes back.
  std::uint64_t reset(const ModelFrame& frame, int first_band, int last_band, std::string status);
  // Adds band `b` (its values in canonical order) to `generation`; ignored for an older one.
  void add_band(std::uint64_t generation, int b, std::vector<std::complex<double>> values, std::size_t bytes);
  void set_status(std::uint64_t generation, std::string status);
  void fail(std::uint64_t generation, std::string error);
  void finish(std::uint64_t generation, std::string status);

  std::optional<ModelFrame> frame() const;
  std::uint64_t generation() const override;
  StreamFigures figures() const override;
  int contiguous_band() const override;
  std::optional<ModelBands> prefix(int b, std::uint64_t* generation) const override;
  std::uint64_t version() const override;
  void wait_for_change(std::uint64_t seen_version, std::chrono::milliseconds timeout) const override;

 private:
  using Clock = std::chrono::steady_clock;
  mutable std::mutex mutex_;
  mutable std::condition_variable changed_;
  std::uint64_t generation_ = 0, version_ = 0;
  std::optional<ModelFrame> frame_;
  std::vector<std::optional<std::vector<std::complex<double>>>> bands_;
  StreamFigures figures_;
  Clock::time_point start_ = Clock::now();
};

// A level of detail ready to upload: float32 positions relative to `origin`, per-vertex unit
// normals (a level's from its field's gradient, Reconstruction::normals), 32-bit indices.
struct LodMesh {
  std::uint64_t generation = 0;
  int band = -1;
  std::vector<float> positions;  // xyz per vertex
  std::vector<float> normals;    // unit xyz per vertex
  std::vector<std::uint32_t> indices;
  std::size_t triangles() const { return indices.size() / 3; }
  std::size_t coefficients = 0;  // cumulative_size(band)
  double seconds = 0;            // reconstruction wall time (field + isosurface), seconds
  int grid = 0;                  // samples per axis
  std::size_t isosurface_triangles = 0;  // before simplification
  bool exact = false;            // the stream's final mesh (the model's own triangles), not a level
};

// Positions relative to `origin` and smooth normals of any triangle mesh (also the original
// mesh of the overlay): `normals` when it has one per vertex (a level's field normals), else
// area-weighted triangle normals. O(V + T).
LodMesh make_lod_mesh(const TriangleMesh& mesh, Vec3 origin, std::span<const Vec3> normals = {});

class LodWorker {
 public:
  LodWorker(const BandSource& source, ReconstructOptions options);
  ~LodWorker();
  LodWorker(const LodWorker&) = delete;
  LodWorker& operator=(const LodWorker&) = delete;

  // The band to show: -1 follows the newest contiguous band. Cheap; the worker reconstructs the
  // wanted band once its bands are present (skipping levels it cannot keep up with).
  void want(int band);
  // The newest finished level (or nullptr), for the GUI thread to upload.
  std::shared_ptr<const LodMesh> latest() const;
  // A finished level of the current generation for `band`, if it was reconstructed already.
  std::shared_ptr<const LodMesh> cached(int band) const;
  bool busy() const;
  std::string error() const;  // the last reconstruction error, empty if none

 private:
  void run();
  const BandSource& store_;
  const ReconstructOptions options_;
  mutable std::mutex mutex_;
  std::condition_variable wake_;
  int wanted_ = -1;
  bool stop_ = false, busy_ = false;
  std::uint64_t cache_generation_ = 0;
  std::map<int, std::shared_ptr<const LodMesh>> cache_;  // band → level, current generation only
  std::shared_ptr<const LodMesh> latest_;
  std::string error_;
  std::thread thread_;
};

}  // namespace chihat::viewer
