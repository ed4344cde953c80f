// chihat-view's main loop (app.hpp). The GUI thread only polls, uploads and draws; bands arrive
// on the client's network thread (or a loader thread offline) and levels are reconstructed on
// the LodWorker's.

#define GL_GLEXT_PROTOTYPES 1
#include <GL/glcorearb.h>
#include <GLFW/glfw3.h>
#include <imgui.h>
#include <backends/imgui_impl_glfw.h>
#include <backends/imgui_impl_opengl3.h>

#include <algorithm>
#include <chrono>
#include <cmath>
#include <cstdio>
#include <memory>
#include <string>
#include <vector>

#include "app.hpp"

namespace chihat::viewer {

int fail(const std::string& message, int code) {
  std::fprintf(stderr, "chihat-view: %s\n", message.c_str());
  return code;
}

int App::last_requested_band() const {
  const StreamFigures f = source_->figures();
  return f.last_band;
}

// Frames the model's bounding box once it is known: from the mesh, the server's model info, or
// (band files carry only the frame) the frame's cube without its padding.
void App::frame_camera() {
  if (camera_framed_) return;
  if (network_) {
    if (!summary_) summary_ = network_->snapshot().model;
    if (!summary_) return;
    origin_ = summary_->frame_centre;
    bbox_ = BoundingBox{summary_->bbox_min, summary_->bbox_max};
  }
  if (!bbox_) {
    std::optional<ModelFrame> frame = file_store_ ? file_store_->frame() : std::nullopt;
    if (!frame) return;
    const double half = 0.5 * frame->period() / (1 + 2 * ModelFrame::kDefaultPadding);
    bbox_ = BoundingBox{frame->centre() - Vec3{half, half, half}, frame->centre() + Vec3{half, half, half}};
  }
  const Vec3 c = bbox_->centre() - origin_;
  camera_.frame(glm::vec3(c.x, c.y, c.z), static_cast<float>(0.5 * norm(bbox_->extent())));
  if (!std::isnan(opt_.yaw) || !std::isnan(opt_.pitch)) {
    camera_.orbit(std::isnan(opt_.yaw) ? 0.0f : static_cast<float>(opt_.yaw * M_PI / 180.0) - 0.6f,
                  std::isnan(opt_.pitch) ? 0.0f : static_cast<float>(opt_.pitch * M_PI / 180.0) - 0.35f);
  }
  if (opt_.zoom != 1) camera_.zoom(static_cast<float>(opt_.zoom));
  last_camera_ = camera_;
  camera_framed_ = true;
  // The overlay shares the levels' origin, known only now for a stream (the model info's frame).
  if (original_) {
    original_gpu_ = std::make_unique<GpuMesh>();
    original_gpu_->upload(make_lod_mesh(*original_, origin_));
  }
}

// Picks the level to show: the newest while following the stream, else the slider's band
// (reconstructed on demand, instantly when the worker still has it).
void App::update_lod() {
  if (!worker_) {
    if (opt_.screenshot.empty()) {
      worker_ = std::make_unique<LodWorker>(*source_, recon_);
    } else {
      // A screenshot needs exactly one level: wait for its bands instead of reconstructing the
      // levels on the way there (they would only slow the stream on shared cores).
      const int want = opt_.at_band >= 0 ? opt_.at_band : last_requested_band();
      if (want < 0 || source_->contiguous_band() < want) return;
      worker_ = std::make_unique<LodWorker>(*source_, recon_);
      worker_->want(want);
    }
  }
  const int available = source_->contiguous_band();
  if (opt_.screenshot.empty()) {
    if (follow_) slider_band_ = std::max(available, 0);
    worker_->want(follow_ ? -1 : slider_band_);
  }
  // The final mesh, once it arrived, is the last level while the view follows the stream (or the
  // screenshot asked for it): the exact triangles instead of the last band's isosurface.
  if (network_) {
    auto [generation, mesh] = network_->final_mesh();
    if (mesh && generation == source_->generation() && (!final_lod_ || final_lod_->generation != generation)) {
      auto lod = std::make_shared<LodMesh>(make_lod_mesh(*mesh, origin_));
      lod->generation = generation;
      lod->band = source_->figures().last_band;
      lod->exact = true;
      final_lod_ = std::move(lod);
    }
  }
  const bool final_due = final_lod_ && final_lod_->generation == source_->generation() &&
                         (opt_.screenshot.empty() ? show_final_ && follow_ : opt_.at_final);
  if (final_due) {
    if (shown_ != final_lod_) {
      lod_gpu_->upload(*final_lod_);
      shown_ = final_lod_;
      // A small selection's final mesh may come before any of its levels: it is what the view shows.
      if (opt_.tour > 0) tour_level_shown();
    }
    return;
  }
  std::shared_ptr<const LodMesh> next = worker_->latest();
  if (!opt_.screenshot.empty() && next) slider_band_ = next->band;
  if (next && (next != shown_ || (shown_ && shown_->exact)) && next->generation == source_->generation()) {
    lod_gpu_->upload(*next);
    shown_ = next;
    if (opt_.tour > 0) tour_level_shown();
  }
}

Selection App::view_selection(float aspect) const {
  if (mode_ == ViewMode::kFrustum) return Selection::frustum(camera_.frustum(origin_, aspect));
  if (mode_ == ViewMode::kBox && bbox_) {
    const Vec3 lo = bbox_->min, ext = bbox_->extent();
    Vec3 a{}, b{};
    for (int i = 0; i < 3; ++i) {
      a[i] = lo[i] + ext[i] * std::min(box_.min[i], box_.max[i]);
      b[i] = lo[i] + ext[i] * std::max(box_.min[i], box_.max[i]);
    }
    return Selection::box(a, b);
  }
  return Selection::all();
}

// Re-requests the stream once the view (or the box) has been still for settle_seconds_ and
// differs from what the current stream was requested for: a drag does not flood the server.
void App::update_view_dependent() {
  if (!network_) return;
  const auto now = Clock::now();
  if (!camera_.same_pose(last_camera_)) {
    last_camera_ = camera_;
    camera_still_since_ = now;
  }
  if (!(box_ == last_box_)) {
    last_box_ = box_;
    box_still_since_ = now;
  }
  // A screenshot does not move: its view is settled at once.
  const float settle = opt_.screenshot.empty() ? settle_seconds_ : 0.0f;
  const bool settled = std::chrono::duration<float>(now - camera_still_since_).count() >= settle &&
                       std::chrono::duration<float>(now - box_still_since_).count() >= settle;
  bool stale = mode_ != requested_mode_;
  if (mode_ == ViewMode::kFrustum && !camera_.same_pose(requested_camera_)) stale = true;
  if (mode_ == ViewMode::kBox && !(box_ == requested_box_)) stale = true;
  if (!stale || !settled) return;
  int w = 1, h = 1;
  glfwGetFramebufferSize(window_, &w, &h);
  Result<std::uint64_t> g = network_->request(view_selection(static_cast<float>(w) / static_cast<float>(std::max(h, 1))));
  request_status_ = g ? "requested stream " + std::to_string(*g) : "request refused: " + g.error().message;
  if (g) view_generation_ = *g;
  if (g && opt_.tour > 0) {
    tour_streams_.push_back({*g, std::chrono::duration<double>(now - tour_start_).count()});
  }
  requested_mode_ = mode_;
  requested_camera_ = camera_;
  requested_box_ = box_;
}

void App::draw_scene(int width, int height, float aspect) {
  renderer_->begin_frame(width, height, glm::vec3(0.13f, 0.14f, 0.16f));
  const glm::mat4 view = camera_.view(), proj = camera_.projection(aspect);
  DrawStyle lod_style;
  lod_style.colour = glm::vec3(colour_[0], colour_[1], colour_[2]);
  lod_style.flat = flat_;
  renderer_->draw(*lod_gpu_, view, proj, lod_style);
  if (show_original_ && original_gpu_) {
    DrawStyle o;
    o.colour = glm::vec3(0.35f, 0.75f, 1.0f);
    o.wireframe = original_wire_;
    o.alpha = original_wire_ ? 1.0f : 0.35f;
    renderer_->draw(*original_gpu_, view, proj, o);
  }
}

// One step of the screenshot mode; returns -1 to keep going, else the exit status.
int App::screenshot_step() {
  const StreamFigures f = source_->figures();
  const int want = opt_.at_band >= 0 ? opt_.at_band : f.last_band;
  if (opt_.at_final && !network_) return fail("--at-band final needs a stream from chihat-server", kExitUsage);
  if (f.last_band >= 0 && want > f.last_band) {
    return fail("--at-band " + std::to_string(want) + " is beyond the last band requested (" +
                    std::to_string(f.last_band) + ")",
                kExitUsage);
  }
  if (!f.error.empty()) return fail(f.error);
  if (f.finished && source_->contiguous_band() < want) {
    return fail("the stream ended (" + f.status + ") before band " + std::to_string(want));
  }
  if (worker_ && !worker_->error().empty()) return fail(worker_->error());
  // With a view-dependent mode the first stream (whole model, requested before the camera was
  // known) does not count: only the one requested for the view.
  const bool view_ready = mode_ == ViewMode::kWhole || (view_generation_ != 0 && shown_ && shown_->generation == view_generation_);
  if (!shown_ || shown_->band != want || shown_->exact != opt_.at_final || !camera_framed_ || !view_ready) {
    if (std::chrono::duration<double>(Clock::now() - start_).count() > opt_.timeout) {
      return fail("timed out after " + std::to_string(opt_.timeout) + " s waiting for band " + std::to_string(want) +
                      " (" + f.status + ", bands 0.." + std::to_string(source_->contiguous_band()) + " held)",
                  kExitTimeout);
    }
    return -1;
  }
  target_->bind();
  // ImGui lays out an auto-sized window over its first frames before drawing it, so the panel
  // is drawn a few times and the last one is kept.
  for (int pass = 0; pass < (imgui_ ? 4 : 1); ++pass) {
    draw_scene(shot_width_, shot_height_, static_cast<float>(shot_width_) / static_cast<float>(shot_height_));
    if (imgui_) {
      ImGui_ImplOpenGL3_NewFrame();
      ImGui_ImplGlfw_NewFrame();
      ImGui::NewFrame();
      draw_panel();
      ImGui::Render();
      ImGui_ImplOpenGL3_RenderDrawData(ImGui::GetDrawData());
    }
  }
  glFinish();
  const std::vector<std::uint8_t> rgba = target_->read_rgba();
  OffscreenTarget::unbind();
  if (Result<bool> w = write_png(opt_.screenshot, rgba, shot_width_, shot_height_); !w) return fail(w.error().message);
  std::string selection;
  if (network_) {
    const std::string hash = network_->snapshot().selection_hash;
    if (!hash.empty()) selection = ", selection " + hash;
  }
  if (shown_->exact) {
    std::printf("wrote %s: final mesh after band %d, %zu triangles (exact)%s\n", opt_.screenshot.c_str(), shown_->band,
                shown_->triangles(), selection.c_str());
    return 0;
  }
  std::printf("wrote %s: band %d, %zu triangles, %zu coefficients, reconstruction %.3f s%s\n", opt_.screenshot.c_str(),
              shown_->band, shown_->triangles(), shown_->coefficients, shown_->seconds, selection.c_str());
  if (shown_->triangles() == 0) {
    std::fprintf(stderr, "chihat-view: note: band %d has no isosurface (the band-limited indicator stays below 1/2 "
                         "everywhere); the picture shows the background only\n", shown_->band);
  }
  return 0;
}

int App::run() {
  if (int rc = open_source(); rc != 0) return rc;
  if (opt_.screenshot.empty() && opt_.at_band >= 0) return fail("--at-band needs --screenshot", kExitUsage);
  if (!(opt_.tour >= 0)) return fail("--tour: seconds must be >= 0", kExitUsage);
  if (opt_.tour > 0 && !opt_.screenshot.empty()) return fail("--tour and --screenshot exclude each other", kExitUsage);
  if (int rc = open_window(); rc != 0) {
    shutdown();
    return rc;
  }
  if (mesh_source_) mesh_source_->start();
  glfwGetCursorPos(window_, &last_x_, &last_y_);
  auto previous = Clock::now();
  tour_start_ = previous;
  int status = -1;
  while (status < 0) {
    if (opt_.screenshot.empty() && glfwWindowShouldClose(window_)) {
      status = 0;
      break;
    }
    // Redraw at the display rate while something moves; otherwise wake for input or every
    // 50 ms to pick up new bands and levels. A tour draws continuously: its frame times are
    // what it measures.
    if (opt_.tour > 0) {
      glfwPollEvents();
    } else {
      glfwWaitEventsTimeout(0.05);
    }
    const auto now = Clock::now();
    if (opt_.tour > 0) {
      tour_frame(std::chrono::duration<double>(now - previous).count());
      if (std::chrono::duration<double>(now - tour_start_).count() >= opt_.tour) {
        status = tour_report();
        break;
      }
    }
    const float dt = std::min(std::chrono::duration<float>(now - previous).count(), 0.1f);
    previous = now;
    frame_camera();
    update_lod();
    if (!opt_.screenshot.empty()) {
      if (camera_framed_) update_view_dependent();
      status = screenshot_step();
      continue;
    }
    if (imgui_) {
      ImGui_ImplOpenGL3_NewFrame();
      ImGui_ImplGlfw_NewFrame();
      ImGui::NewFrame();
    }
    handle_input(dt);
    if (opt_.tour > 0 && camera_framed_) tour_move(dt);
    update_view_dependent();
    int w = 1, h = 1;
    glfwGetFramebufferSize(window_, &w, &h);
    draw_scene(w, h, static_cast<float>(w) / static_cast<float>(std::max(h, 1)));
    if (imgui_) {
      draw_panel();
      ImGui::Render();
      ImGui_ImplOpenGL3_RenderDrawData(ImGui::GetDrawData());
    }
    glfwSwapBuffers(window_);
  }
  shutdown();
  return status;
}

}  // namespace chihat::viewer
