// chihat-view's ImGui panel (app.hpp): the stream's figures, the level shown, the display
// settings and the view-dependent stream's controls. Drawn once per frame between
// ImGui::NewFrame and ImGui::Render (the main loop's, or the screenshot's passes).

#include <imgui.h>

#include <algorithm>
#include <cstdio>
#include <string>

#include "app.hpp"

namespace chihat::viewer {

namespace {

std::string human_bytes(std::size_t bytes) {
  char buf[64];
  if (bytes < 10 * 1024) std::snprintf(buf, sizeof buf, "%zu B", bytes);
  else if (bytes < 10 * 1024 * 1024) std::snprintf(buf, sizeof buf, "%.1f KiB", static_cast<double>(bytes) / 1024.0);
  else std::snprintf(buf, sizeof buf, "%.1f MiB", static_cast<double>(bytes) / (1024.0 * 1024.0));
  return buf;
}

}  // namespace

void App::draw_panel() {
  ImGui::SetNextWindowPos(ImVec2(10, 10), ImGuiCond_FirstUseEver);
  ImGui::SetNextWindowSize(ImVec2(370, 0), ImGuiCond_FirstUseEver);
  ImGui::Begin("chihat-view");
  const StreamFigures f = source_->figures();
  ImGui::TextWrapped("%s", title_.c_str());
  ImGui::TextWrapped("%s", f.status.c_str());
  if (!f.error.empty()) ImGui::TextColored(ImVec4(1, 0.4f, 0.4f, 1), "%s", f.error.c_str());
  const int available = source_->contiguous_band();
  if (f.last_band >= 0) {
    const float progress = static_cast<float>(std::max(available + 1, 0)) / static_cast<float>(f.last_band + 1);
    char label[64];
    std::snprintf(label, sizeof label, "band %d / %d", available, f.last_band);
    ImGui::ProgressBar(std::clamp(progress, 0.0f, 1.0f), ImVec2(-1, 0), label);
  }
  ImGui::Text("bands received  %d (range %d..%d)", f.bands_received, f.first_band, f.last_band);
  ImGui::Text("coefficients    %zu", f.coefficients);
  ImGui::Text("payload bytes   %s", f.bytes ? human_bytes(f.bytes).c_str() : "- (local)");
  ImGui::Text("time            %.3f s", f.seconds);
  if (network_) {
    const client::StreamSnapshot s = network_->snapshot();
    if (s.first_band_seconds) ImGui::Text("first band      %.3f s", *s.first_band_seconds);
    if (s.model) ImGui::Text("model           %llu triangles", static_cast<unsigned long long>(s.model->triangles));
  }
  ImGui::Separator();
  if (shown_ && shown_->exact) {
    ImGui::Text("level           final mesh (exact, after band %d)", shown_->band);
    ImGui::Text("triangles       %zu", shown_->triangles());
  } else if (shown_) {
    ImGui::Text("level           band %d, %zu coefficients", shown_->band, shown_->coefficients);
    ImGui::Text("triangles       %zu (isosurface %zu)", shown_->triangles(), shown_->isosurface_triangles);
    ImGui::Text("reconstruction  %.3f s (grid %d^3)", shown_->seconds, shown_->grid);
  } else {
    ImGui::Text("level           waiting for band 0");
  }
  if (worker_ && worker_->busy()) ImGui::TextDisabled("reconstructing...");
  if (worker_ && !worker_->error().empty()) ImGui::TextColored(ImVec4(1, 0.4f, 0.4f, 1), "%s", worker_->error().c_str());
  ImGui::Checkbox("follow the stream", &follow_);
  if (available >= 0) {
    if (ImGui::SliderInt("band", &slider_band_, 0, available)) follow_ = false;
  }
  ImGui::Separator();
  ImGui::Checkbox("flat shading", &flat_);
  if (network_ && network_->base_request().final_mesh_bits) {
    ImGui::Checkbox("final mesh as the last level", &show_final_);
    if (const auto& fm = network_->snapshot().final_mesh) {
      ImGui::SameLine();
      ImGui::TextDisabled("%zu triangles, %s", fm->triangles, human_bytes(fm->draco_bytes).c_str());
    }
  }
  ImGui::ColorEdit3("colour", colour_, ImGuiColorEditFlags_NoInputs);
  if (original_gpu_) {
    ImGui::Checkbox("original mesh overlay", &show_original_);
    ImGui::SameLine();
    ImGui::Checkbox("wire", &original_wire_);
  } else {
    ImGui::TextDisabled("no original mesh (--original FILE)");
  }
  if (ImGui::Button("reset camera")) camera_.reset();
  if (network_) {
    ImGui::Separator();
    ImGui::Text("view-dependent stream");
    int mode = static_cast<int>(mode_);
    ImGui::RadioButton("whole", &mode, 0);
    ImGui::SameLine();
    ImGui::RadioButton("view frustum", &mode, 1);
    ImGui::SameLine();
    ImGui::RadioButton("box", &mode, 2);
    mode_ = static_cast<ViewMode>(mode);
    if (mode_ == ViewMode::kBox) {
      ImGui::SliderFloat3("box min", box_.min, 0.0f, 1.0f, "%.2f");
      ImGui::SliderFloat3("box max", box_.max, 0.0f, 1.0f, "%.2f");
    }
    ImGui::SliderFloat("settle (s)", &settle_seconds_, 0.1f, 3.0f, "%.1f");
    if (!request_status_.empty()) ImGui::TextWrapped("%s", request_status_.c_str());
  }
  ImGui::Separator();
  ImGui::TextDisabled("drag: orbit  shift/right drag: pan  wheel: zoom");
  ImGui::TextDisabled("arrows/WASD orbit  +/- zoom  R reset  Q quit");
  ImGui::End();
}

}  // namespace chihat::viewer
