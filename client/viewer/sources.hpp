#pragma once
// Where chihat-view's bands come from: a mesh file (bands computed here, band after band, on a
// loader thread: the same progressive path as a stream, without a server), a band file (all
// bands at once), or chihat-server through chihat::client::StreamClient, whose stream can be
// restarted with a view-dependent Selection.
//
// Units: mesh units; ModelSummary-like figures as in stream_client.hpp. Ownership: each source
// owns its thread or client; MeshSource borrows nothing. Thread safety: all members may be
// called from any thread (the GUI thread and the LodWorker).

#include <atomic>
#include <filesystem>
#include <memory>
#include <string>
#include <thread>
#include <utility>

#include "chihat/client/stream_client.hpp"
#include "chihat/mesh/mesh.hpp"
#include "chihat/base/result.hpp"
#include "lod.hpp"

namespace chihat::viewer {

// Bands first..last of a mesh file, computed with the exact frame engine in the model frame
// around the mesh (ModelFrame::around), published band by band into a BandStore.
class MeshSource {
 public:
  // Reads and validates the mesh (load_solid) synchronously; errors name the file.
  static Result<std::unique_ptr<MeshSource>> open(const std::filesystem::path& path, int last_band);
  ~MeshSource();  // stops after the band in progress
  MeshSource(const MeshSource&) = delete;
  MeshSource& operator=(const MeshSource&) = delete;

  const BandStore& store() const { return store_; }
  const TriangleMesh& mesh() const { return mesh_; }
  const ModelFrame& frame() const { return frame_; }
  void start();  // launches the loader thread (once)

 private:
  MeshSource(TriangleMesh mesh, ModelFrame frame, int last_band, std::string name);
  void run();
  TriangleMesh mesh_;
  ModelFrame frame_;
  int last_band_;
  std::string name_;
  BandStore store_;
  std::uint64_t generation_ = 0;
  std::atomic<bool> stop_{false};
  std::thread thread_;
};

// All bands of a .chb file (band_file.hpp), published at once.
Result<std::unique_ptr<BandStore>> open_band_file(const std::filesystem::path& path);

// chihat-server: one StreamClient; request() replaces the current stream (e.g. with the
// selection of the current view).
class NetworkSource final : public BandSource {
 public:
  NetworkSource(client::ClientOptions options, client::StreamRequestOptions request);
  Result<std::uint64_t> request(Selection selection);  // same model, range and encoding
  client::StreamSnapshot snapshot() const { return client_.snapshot(); }
  const client::StreamRequestOptions& base_request() const { return base_; }
  void stop() { client_.stop(); }
  // The final mesh of the current stream with its generation, once received; else {0, null}.
  std::pair<std::uint64_t, std::shared_ptr<const TriangleMesh>> final_mesh() const;

  std::uint64_t generation() const override;
  StreamFigures figures() const override;
  int contiguous_band() const override;
  std::optional<ModelBands> prefix(int b, std::uint64_t* generation) const override;
  std::uint64_t version() const override;
  void wait_for_change(std::uint64_t seen_version, std::chrono::milliseconds timeout) const override;

 private:
  client::StreamRequestOptions base_;
  client::StreamClient client_;
};

}  // namespace chihat::viewer
