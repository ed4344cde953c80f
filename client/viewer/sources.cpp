#include "sources.hpp"

#include <chrono>

#include "chihat/bands/band_file.hpp"
#include "chihat/bands/bands.hpp"
#include "chihat/exact/exact_frame_engine.hpp"
#include "chihat/mesh/mesh_check.hpp"

namespace chihat::viewer {

Result<std::unique_ptr<MeshSource>> MeshSource::open(const std::filesystem::path& path, int last_band) {
  if (last_band < 0 || last_band > kMaxSupportedBand) {
    return make_error(ErrorCode::kInvalidArgument,
                      "--bands: last band " + std::to_string(last_band) + " outside 0.." + std::to_string(kMaxSupportedBand));
  }
  Result<SolidMesh> solid = load_solid(path);
  if (!solid) return solid.error();
  Result<ModelFrame> frame = ModelFrame::around(solid->report.bbox);
  if (!frame) return make_error(frame.error().code, path.string() + ": " + frame.error().message);
  return std::unique_ptr<MeshSource>(
      new MeshSource(std::move(solid->mesh), *frame, last_band, path.filename().string()));
}

MeshSource::MeshSource(TriangleMesh mesh, ModelFrame frame, int last_band, std::string name)
    : mesh_(std::move(mesh)), frame_(frame), last_band_(last_band), name_(std::move(name)) {
  generation_ = store_.reset(frame_, 0, last_band_, "computing bands of " + name_);
}

MeshSource::~MeshSource() {
  stop_ = true;
  if (thread_.joinable()) thread_.join();
}

void MeshSource::start() {
  if (!thread_.joinable()) thread_ = std::thread([this] { run(); });
}

// One engine for the whole range (its phase tables are built once) and one band per call, so
// that the first levels appear after milliseconds, as they would from a server.
void MeshSource::run() {
  const ExactFrameEngine engine(mesh_, frame_, last_band_);
  for (int b = 0; b <= last_band_ && !stop_; ++b) {
    const std::vector<Wavenumber> ks = band_wavenumbers(b);
    store_.add_band(generation_, b, engine.coefficients(ks), 0);
  }
  if (stop_) return;
  store_.finish(generation_, "computed bands 0.." + std::to_string(last_band_) + " of " + name_);
}

Result<std::unique_ptr<BandStore>> open_band_file(const std::filesystem::path& path) {
  Result<ModelBands> bands = load_bands(path);
  if (!bands) return bands.error();
  auto store = std::make_unique<BandStore>();
  const std::uint64_t g = store->reset(bands->frame, 0, bands->max_band(), "reading " + path.string());
  for (int b = 0; b < bands->band_count(); ++b) {
    store->add_band(g, b, std::move(bands->bands[static_cast<std::size_t>(b)]), 0);
  }
  store->finish(g, "read bands 0.." + std::to_string(bands->max_band()) + " from " + path.filename().string());
  return store;
}

NetworkSource::NetworkSource(client::ClientOptions options, client::StreamRequestOptions request)
    : base_(std::move(request)), client_(std::move(options)) {}

Result<std::uint64_t> NetworkSource::request(Selection selection) {
  client::StreamRequestOptions r = base_;
  r.selection = std::move(selection);
  return client_.request(std::move(r));
}

std::uint64_t NetworkSource::generation() const { return client_.snapshot().generation; }

StreamFigures NetworkSource::figures() const {
  const client::StreamSnapshot s = client_.snapshot();
  StreamFigures f;
  // The client's message already names the state ("complete: bands 0..20, ..."); the bare
  // state is the fallback.
  f.status = s.message.empty() ? std::string(client::to_string(s.state)) : s.message;
  if (s.state == client::StreamState::kFailed) f.error = s.message.empty() ? f.status : s.message;
  f.first_band = s.bands.first;
  f.last_band = s.bands.last;
  f.bands_received = s.complete_band >= s.bands.first ? s.complete_band - s.bands.first + 1 : 0;
  f.coefficients = s.coefficients;
  f.bytes = s.payload_bytes;
  f.seconds = s.seconds_since_connect;
  f.finished = s.state == client::StreamState::kComplete || s.state == client::StreamState::kCancelled ||
               s.state == client::StreamState::kFailed || s.state == client::StreamState::kStopped;
  return f;
}

int NetworkSource::contiguous_band() const { return client_.snapshot().complete_band; }

// bands_through copies under the client's lock but may belong to a newer request than the
// generation read before it; reading the generation on both sides rejects such a mix.
std::optional<ModelBands> NetworkSource::prefix(int b, std::uint64_t* generation) const {
  const std::uint64_t before = client_.snapshot().generation;
  std::optional<ModelBands> bands = client_.bands_through(b);
  const std::uint64_t after = client_.snapshot().generation;
  if (generation) *generation = after;
  if (before != after) return std::nullopt;
  return bands;
}

// As prefix: the generation read on both sides of the copy keeps a newer request's mesh out.
std::pair<std::uint64_t, std::shared_ptr<const TriangleMesh>> NetworkSource::final_mesh() const {
  const std::uint64_t before = client_.snapshot().generation;
  std::shared_ptr<const TriangleMesh> mesh = client_.final_mesh();
  if (!mesh || client_.snapshot().generation != before) return {0, nullptr};
  return {before, std::move(mesh)};
}

std::uint64_t NetworkSource::version() const { return client_.snapshot().version; }

void NetworkSource::wait_for_change(std::uint64_t seen_version, std::chrono::milliseconds timeout) const {
  (void)client_.wait_for_update(seen_version, timeout);
}

}  // namespace chihat::viewer
