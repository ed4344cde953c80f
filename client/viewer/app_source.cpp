// chihat-view's band source (app.hpp): the options checked for what they must agree on, and
// exactly one source opened from them (a server stream, a mesh computed here, or a band file)
// before any window exists, so that bad usage exits 2 without touching the display.

#include <algorithm>
#include <cstdio>
#include <filesystem>
#include <memory>
#include <optional>
#include <string>
#include <utility>

#include "chihat/bands/bands.hpp"
#include "chihat/mesh/mesh_io.hpp"

#include "app.hpp"

namespace chihat::viewer {

int App::open_source() {
  Result<Window> window = parse_window(opt_.window);
  if (!window) return fail("--window: " + window.error().message, kExitUsage);
  recon_.window = *window;
  if (!opt_.no_simplify) recon_.simplify = SimplifyOptions{.max_triangles = opt_.max_triangles};
  const int modes = (!opt_.url.empty() ? 1 : 0) + (!opt_.mesh_file.empty() ? 1 : 0) + (!opt_.bands_file.empty() ? 1 : 0);
  if (modes != 1) return fail("give either URL MODEL, --mesh FILE or --bands-file FILE (see --help)", kExitUsage);
  if (!opt_.url.empty() && opt_.model.empty()) return fail("URL given without MODEL (see --help)", kExitUsage);

  if (opt_.view_mode == "frustum") mode_ = ViewMode::kFrustum;
  else if (opt_.view_mode == "box") mode_ = ViewMode::kBox;
  else if (opt_.view_mode != "whole") return fail("--view-mode '" + opt_.view_mode + "': expected whole, frustum or box", kExitUsage);
  if (mode_ != ViewMode::kWhole && opt_.url.empty()) return fail("--view-mode " + opt_.view_mode + " needs a server (URL MODEL)", kExitUsage);
  std::optional<client::BandRange> range;
  if (!opt_.bands.empty()) {
    Result<client::BandRange> r = client::parse_band_range(opt_.bands);
    if (!r) return fail("--bands: " + r.error().message, kExitUsage);
    range = *r;
  }
  if (!opt_.original_file.empty()) {
    Result<TriangleMesh> m = read_mesh(opt_.original_file);
    if (!m) return fail(m.error().message);
    original_ = std::move(*m);
  }

  if (!opt_.mesh_file.empty()) {
    if (range && range->first != 0) return fail("--bands with --mesh: computing starts at band 0", kExitUsage);
    const int last = range && range->last >= 0 ? range->last : 16;
    Result<std::unique_ptr<MeshSource>> s = MeshSource::open(opt_.mesh_file, last);
    if (!s) return fail(s.error().message);
    mesh_source_ = std::move(*s);
    source_ = &mesh_source_->store();
    origin_ = mesh_source_->frame().centre();
    bbox_ = bounding_box(mesh_source_->mesh());
    if (!original_) original_ = mesh_source_->mesh();
    title_ = std::filesystem::path(opt_.mesh_file).filename().string();
  } else if (!opt_.bands_file.empty()) {
    if (range) return fail("--bands does not apply to --bands-file (the file holds its bands)", kExitUsage);
    Result<std::unique_ptr<BandStore>> s = open_band_file(opt_.bands_file);
    if (!s) return fail(s.error().message);
    file_store_ = std::move(*s);
    source_ = file_store_.get();
    origin_ = file_store_->frame()->centre();
    title_ = std::filesystem::path(opt_.bands_file).filename().string();
  } else {
    Result<client::ServerUrl> url = client::parse_server_url(opt_.url);
    if (!url) return fail(url.error().message, kExitUsage);
    Result<Selection> selection = client::parse_selection_text(opt_.selection);
    if (!selection) return fail("--selection: " + selection.error().message, kExitUsage);
    Result<BandEncoding> encoding = parse_band_encoding(opt_.encoding);
    if (!encoding) return fail("--encoding: " + encoding.error().message, kExitUsage);
    client::ClientOptions co;
    co.url = *url;
    client::StreamRequestOptions ro;
    ro.model_id = opt_.model;
    ro.bands = range ? *range : client::BandRange{0, 24};
    ro.encoding = *encoding;
    ro.tolerance = opt_.tolerance;
    if (opt_.final_mesh) ro.final_mesh_bits = opt_.final_mesh_bits;
    network_ = std::make_unique<NetworkSource>(co, ro);
    if (mode_ == ViewMode::kWhole) {
      Result<std::uint64_t> g = network_->request(std::move(*selection));
      if (!g) return fail(g.error().message, kExitUsage);
    } else {
      // The view's selection needs the model's frame before the first request: ask for the
      // model info over HTTP (bounded by its timeout) instead of streaming the whole model first.
      Result<client::ModelSummary> info = client::fetch_model_info(*url, opt_.model);
      if (!info) return fail(info.error().message);
      summary_ = *info;
    }
    source_ = network_.get();
    title_ = opt_.model + " @ " + url->text();
  }
  if (!opt_.box.empty()) {
    float v[6];
    char extra = 0;
    if (std::sscanf(opt_.box.c_str(), "%f,%f,%f,%f,%f,%f%c", &v[0], &v[1], &v[2], &v[3], &v[4], &v[5], &extra) != 6 ||
        !std::all_of(v, v + 6, [](float x) { return x >= 0.0f && x <= 1.0f; })) {
      return fail("--box '" + opt_.box + "': expected six fractions x0,y0,z0,x1,y1,z1 in [0, 1]", kExitUsage);
    }
    for (int i = 0; i < 3; ++i) {
      box_.min[i] = v[i];
      box_.max[i] = v[3 + i];
    }
    last_box_ = box_;
  }
  if (!(opt_.zoom > 0.01 && opt_.zoom <= 100)) return fail("--zoom must be in (0.01, 100]", kExitUsage);
  if (original_) show_original_ = opt_.overlay;
  return 0;
}

}  // namespace chihat::viewer
