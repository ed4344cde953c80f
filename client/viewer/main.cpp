// chihat-view: GLFW + OpenGL 3.3 core + Dear ImGui viewer of progressive levels of detail
// (docs/viewer.md). The GUI thread only polls, uploads and draws; bands arrive on the client's
// network thread (or a loader thread offline) and levels are reconstructed on the LodWorker's.

#define GL_GLEXT_PROTOTYPES 1
#include <GL/glcorearb.h>
#include <GLFW/glfw3.h>
#include <imgui.h>
#include <backends/imgui_impl_glfw.h>
#include <backends/imgui_impl_opengl3.h>

#include <CLI/CLI.hpp>

#include <algorithm>
#include <chrono>
#include <cmath>
#include <cstdio>
#include <filesystem>
#include <memory>
#include <optional>
#include <string>
#include <thread>

#include "camera.hpp"
#include "chihat/client/stream_client.hpp"
#include "chihat/bands/bands.hpp"
#include "chihat/mesh/mesh_io.hpp"
#include "lod.hpp"
#include "render.hpp"
#include "sources.hpp"

namespace chihat::viewer {
namespace {

using Clock = std::chrono::steady_clock;

constexpr int kExitError = 1;
constexpr int kExitUsage = 2;
constexpr int kExitTimeout = 3;

struct Options {
  std::string url, model;
  std::string mesh_file, bands_file, original_file;
  std::string bands;  // A:B
  std::string encoding = "float32";
  std::string selection;
  std::string window = "lanczos";
  std::string screenshot;
  int at_band = -1;
  std::string size = "960x720";
  double timeout = 60;
  bool panel = false;
  bool overlay = false;
  double yaw = std::nan(""), pitch = std::nan("");
  double zoom = 1;
  std::string view_mode = "whole";
  std::string box;  // fractions of the bounding box: x0,y0,z0,x1,y1,z1
};

// GLFW reports errors through a C callback without user data; the last one is kept here (GUI
// thread only: GLFW calls it from the thread that made the failing call) for the one-line exit.
std::string glfw_error_text;
void on_glfw_error(int code, const char* description) {
  glfw_error_text = std::string(description ? description : "unknown") + " (GLFW error " + std::to_string(code) + ")";
}

// Wheel steps since the last frame, consumed by handle_input (same thread, same reason).
float scroll_accumulated = 0;
void on_scroll(GLFWwindow*, double, double dy) { scroll_accumulated += static_cast<float>(dy); }

int fail(const std::string& message, int code = kExitError) {
  std::fprintf(stderr, "chihat-view: %s\n", message.c_str());
  return code;
}

std::string human_bytes(std::size_t bytes) {
  char buf[64];
  if (bytes < 10 * 1024) std::snprintf(buf, sizeof buf, "%zu B", bytes);
  else if (bytes < 10 * 1024 * 1024) std::snprintf(buf, sizeof buf, "%.1f KiB", static_cast<double>(bytes) / 1024.0);
  else std::snprintf(buf, sizeof buf, "%.1f MiB", static_cast<double>(bytes) / (1024.0 * 1024.0));
  return buf;
}

// The view-dependent mode: which selection the stream should carry.
enum class ViewMode : int { kWhole = 0, kFrustum = 1, kBox = 2 };

struct BoxState {
  float min[3] = {0.0f, 0.0f, 0.0f};  // fractions of the bounding box, 0..1 per axis
  float max[3] = {0.5f, 1.0f, 1.0f};
  bool operator==(const BoxState&) const = default;
};

class App {
 public:
  explicit App(Options options) : opt_(std::move(options)) {}
  int run();

 private:
  int open_source();
  int open_window();
  void frame_camera();
  void handle_input(float dt);
  void update_lod();
  void update_view_dependent();
  void draw_scene(int width, int height, float aspect);
  void draw_panel();
  int screenshot_step();
  void shutdown();
  int last_requested_band() const;
  Selection view_selection(float aspect) const;

  Options opt_;
  ReconstructOptions recon_;
  // Exactly one of these feeds `source_`.
  std::unique_ptr<MeshSource> mesh_source_;
  std::unique_ptr<BandStore> file_store_;
  std::unique_ptr<NetworkSource> network_;
  const BandSource* source_ = nullptr;
  std::unique_ptr<LodWorker> worker_;

  Vec3 origin_{};
  std::optional<BoundingBox> bbox_;
  std::string title_;
  std::optional<TriangleMesh> original_;
  std::optional<client::ModelSummary> summary_;  // network: the model info, once known

  GLFWwindow* window_ = nullptr;
  bool imgui_ = false;
  std::unique_ptr<Renderer> renderer_;
  std::unique_ptr<GpuMesh> lod_gpu_, original_gpu_;
  std::shared_ptr<const LodMesh> shown_;
  OrbitCamera camera_;
  bool camera_framed_ = false;
  double last_x_ = 0, last_y_ = 0;

  // Panel state.
  bool follow_ = true;
  int slider_band_ = 0;
  bool flat_ = false;
  bool show_original_ = false;
  bool original_wire_ = true;
  float colour_[3] = {0.80f, 0.62f, 0.42f};
  ViewMode mode_ = ViewMode::kWhole;
  ViewMode requested_mode_ = ViewMode::kWhole;
  BoxState box_, requested_box_, last_box_;
  Clock::time_point box_still_since_ = Clock::now();
  OrbitCamera requested_camera_;
  OrbitCamera last_camera_;
  Clock::time_point camera_still_since_ = Clock::now();
  float settle_seconds_ = 0.6f;
  std::string request_status_;
  std::uint64_t view_generation_ = 0;  // the stream requested for the current mode (0: the first)

  // Screenshot state.
  Clock::time_point start_ = Clock::now();
  int shot_width_ = 0, shot_height_ = 0;
  std::unique_ptr<OffscreenTarget> target_;
};

Result<std::pair<int, int>> parse_size(const std::string& text) {
  int w = 0, h = 0;
  char x = 0, extra = 0;
  if (std::sscanf(text.c_str(), "%d%c%d%c", &w, &x, &h, &extra) != 3 || (x != 'x' && x != 'X') || w < 16 || h < 16 ||
      w > 8192 || h > 8192) {
    return make_error(ErrorCode::kInvalidArgument, "--size '" + text + "': expected WxH, each 16..8192");
  }
  return std::pair{w, h};
}

int App::last_requested_band() const {
  const StreamFigures f = source_->figures();
  return f.last_band;
}

int App::open_source() {
  Result<Window> window = parse_window(opt_.window);
  if (!window) return fail("--window: " + window.error().message, kExitUsage);
  recon_.window = *window;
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

int App::open_window() {
  glfwSetErrorCallback(on_glfw_error);
  if (!glfwInit()) {
    return fail("cannot open a display: " + glfw_error_text +
                (opt_.screenshot.empty() ? "" : "; run headless under xvfb-run -a -s '-screen 0 1280x1024x24'"));
  }
  Result<std::pair<int, int>> size = parse_size(opt_.size);
  if (!size) return fail(size.error().message, kExitUsage);
  glfwWindowHint(GLFW_CONTEXT_VERSION_MAJOR, 3);
  glfwWindowHint(GLFW_CONTEXT_VERSION_MINOR, 3);
  glfwWindowHint(GLFW_OPENGL_PROFILE, GLFW_OPENGL_CORE_PROFILE);
  glfwWindowHint(GLFW_OPENGL_FORWARD_COMPAT, GLFW_TRUE);
  const bool shot = !opt_.screenshot.empty();
  if (shot) glfwWindowHint(GLFW_VISIBLE, GLFW_FALSE);
  window_ = glfwCreateWindow(size->first, size->second, ("chihat-view — " + title_).c_str(), nullptr, nullptr);
  if (!window_) return fail("cannot create an OpenGL 3.3 core window: " + glfw_error_text);
  glfwMakeContextCurrent(window_);
  glfwSwapInterval(1);
  glfwSetScrollCallback(window_, on_scroll);  // before ImGui, which chains to it

  renderer_ = std::make_unique<Renderer>();
  if (Result<bool> r = Renderer::init(*renderer_); !r) return fail(r.error().message);
  lod_gpu_ = std::make_unique<GpuMesh>();
  if (!shot || opt_.panel) {
    IMGUI_CHECKVERSION();
    ImGui::CreateContext();
    ImGui::GetIO().IniFilename = nullptr;  // no imgui.ini left in the working directory
    ImGui::StyleColorsDark();
    ImGui_ImplGlfw_InitForOpenGL(window_, true);
    ImGui_ImplOpenGL3_Init("#version 330 core");
    imgui_ = true;
  }
  if (shot) {
    shot_width_ = size->first;
    shot_height_ = size->second;
    target_ = std::make_unique<OffscreenTarget>();
    if (Result<bool> r = OffscreenTarget::init(*target_, shot_width_, shot_height_); !r) return fail(r.error().message);
  }
  return 0;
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

void App::handle_input(float dt) {
  double x = 0, y = 0;
  glfwGetCursorPos(window_, &x, &y);
  const float dx = static_cast<float>(x - last_x_), dy = static_cast<float>(y - last_y_);
  last_x_ = x;
  last_y_ = y;
  const bool mouse_free = !imgui_ || !ImGui::GetIO().WantCaptureMouse;
  const bool keys_free = !imgui_ || !ImGui::GetIO().WantCaptureKeyboard;
  int w = 1, h = 1;
  glfwGetWindowSize(window_, &w, &h);
  const float scale = 1.0f / static_cast<float>(std::max(h, 1));
  if (mouse_free) {
    const bool left = glfwGetMouseButton(window_, GLFW_MOUSE_BUTTON_LEFT) == GLFW_PRESS;
    const bool right = glfwGetMouseButton(window_, GLFW_MOUSE_BUTTON_RIGHT) == GLFW_PRESS;
    const bool middle = glfwGetMouseButton(window_, GLFW_MOUSE_BUTTON_MIDDLE) == GLFW_PRESS;
    const bool shift = glfwGetKey(window_, GLFW_KEY_LEFT_SHIFT) == GLFW_PRESS ||
                       glfwGetKey(window_, GLFW_KEY_RIGHT_SHIFT) == GLFW_PRESS;
    if (left && !shift) camera_.orbit(-dx * scale * 3.0f, dy * scale * 3.0f);
    if (right || middle || (left && shift)) camera_.pan(dx * scale, dy * scale);
    if (scroll_accumulated != 0) camera_.zoom(std::pow(0.9f, scroll_accumulated));
  }
  scroll_accumulated = 0;
  if (!keys_free) return;
  auto down = [&](int key) { return glfwGetKey(window_, key) == GLFW_PRESS; };
  const float rate = 1.5f * dt;  // radians per second
  if (down(GLFW_KEY_LEFT) || down(GLFW_KEY_A)) camera_.orbit(rate, 0);
  if (down(GLFW_KEY_RIGHT) || down(GLFW_KEY_D)) camera_.orbit(-rate, 0);
  if (down(GLFW_KEY_UP) || down(GLFW_KEY_W)) camera_.orbit(0, rate);
  if (down(GLFW_KEY_DOWN) || down(GLFW_KEY_S)) camera_.orbit(0, -rate);
  if (down(GLFW_KEY_EQUAL) || down(GLFW_KEY_KP_ADD) || down(GLFW_KEY_PAGE_UP)) camera_.zoom(std::pow(0.3f, dt));
  if (down(GLFW_KEY_MINUS) || down(GLFW_KEY_KP_SUBTRACT) || down(GLFW_KEY_PAGE_DOWN)) camera_.zoom(std::pow(3.0f, dt));
  if (down(GLFW_KEY_R)) camera_.reset();
  if (down(GLFW_KEY_ESCAPE) || down(GLFW_KEY_Q)) glfwSetWindowShouldClose(window_, GLFW_TRUE);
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
  std::shared_ptr<const LodMesh> next = worker_->latest();
  if (!opt_.screenshot.empty() && next) slider_band_ = next->band;
  if (next && next != shown_ && next->generation == source_->generation()) {
    lod_gpu_->upload(*next);
    shown_ = next;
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
  if (shown_) {
    ImGui::Text("level           band %d, %zu coefficients", shown_->band, shown_->coefficients);
    ImGui::Text("triangles       %zu", shown_->triangles());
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

// One step of the screenshot mode; returns -1 to keep going, else the exit status.
int App::screenshot_step() {
  const StreamFigures f = source_->figures();
  const int want = opt_.at_band >= 0 ? opt_.at_band : f.last_band;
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
  if (!shown_ || shown_->band != want || !camera_framed_ || !view_ready) {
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
  if (int rc = open_window(); rc != 0) {
    shutdown();
    return rc;
  }
  if (mesh_source_) mesh_source_->start();
  glfwGetCursorPos(window_, &last_x_, &last_y_);
  auto previous = Clock::now();
  int status = -1;
  while (status < 0) {
    if (opt_.screenshot.empty() && glfwWindowShouldClose(window_)) {
      status = 0;
      break;
    }
    // Redraw at the display rate while something moves; otherwise wake for input or every
    // 50 ms to pick up new bands and levels.
    glfwWaitEventsTimeout(0.05);
    const auto now = Clock::now();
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

// GL objects go while the context is current; the worker and sources join their threads.
void App::shutdown() {
  worker_.reset();
  lod_gpu_.reset();
  original_gpu_.reset();
  target_.reset();
  renderer_.reset();
  if (imgui_) {
    ImGui_ImplOpenGL3_Shutdown();
    ImGui_ImplGlfw_Shutdown();
    ImGui::DestroyContext();
  }
  imgui_ = false;
  if (network_) network_->stop();
  if (window_) glfwDestroyWindow(window_);
  window_ = nullptr;
  glfwTerminate();  // also when glfwInit failed: GLFW allows it
}

}  // namespace
}  // namespace chihat::viewer

int main(int argc, char** argv) {
  using chihat::viewer::Options;
  Options o;
  CLI::App app{
      "chihat-view: progressive levels of detail of a chihat-server stream, a mesh or a band file.\n"
      "  chihat-view URL MODEL            stream MODEL from ws://HOST:PORT (or http://HOST:PORT)\n"
      "  chihat-view --mesh FILE          compute the bands of a mesh here, band after band\n"
      "  chihat-view --bands-file FILE    view a band file (chihat bands)\n"
      "Exit status: 0 ok, 1 error, 2 bad usage, 3 screenshot timeout.",
      "chihat-view"};
  app.add_option("url", o.url, "server URL, e.g. ws://127.0.0.1:8080");
  app.add_option("model", o.model, "model id on the server");
  app.add_option("--mesh", o.mesh_file, "view a mesh file offline (bands computed here)");
  app.add_option("--bands-file", o.bands_file, "view a band file offline");
  app.add_option("--bands", o.bands, "band range A:B (default 0:24 streamed, 0:16 for --mesh)");
  app.add_option("--encoding", o.encoding, "float32 (default), float64 or quantized16");
  app.add_option("--selection", o.selection, "initial selection (all, box:..., frustum:..., see docs/server.md)");
  app.add_option("--original", o.original_file, "original mesh for the overlay (--mesh: the mesh itself)");
  app.add_flag("--overlay", o.overlay, "start with the original mesh overlay shown");
  app.add_option("--window", o.window, "reconstruction window: lanczos (default), gaussian, none");
  app.add_option("--screenshot", o.screenshot, "render offscreen, write this PNG and exit");
  app.add_option("--at-band", o.at_band, "screenshot at this band (default: the last band requested)");
  app.add_option("--size", o.size, "window / screenshot size WxH (default 960x720)");
  app.add_option("--timeout", o.timeout, "screenshot: give up after S seconds (default 60)");
  app.add_flag("--panel", o.panel, "screenshot: draw the panel too");
  app.add_option("--yaw", o.yaw, "initial camera yaw, degrees");
  app.add_option("--pitch", o.pitch, "initial camera pitch, degrees");
  app.add_option("--zoom", o.zoom, "initial camera distance factor (< 1: closer; default 1 frames the model)");
  app.add_option("--view-mode", o.view_mode, "view-dependent stream: whole (default), frustum (the view) or box");
  app.add_option("--box", o.box, "the box of --view-mode box as fractions of the bounding box: x0,y0,z0,x1,y1,z1");
  try {
    app.parse(argc, argv);
  } catch (const CLI::ParseError& e) {
    return app.exit(e);
  }
  if (!(o.timeout > 0) || o.timeout > 86400) return chihat::viewer::fail("--timeout must be in (0, 86400] s", 2);
  return chihat::viewer::App(std::move(o)).run();
}
