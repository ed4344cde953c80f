#pragma once
// Private to chihat-view: the command line's Options and the App that runs the window, split by
// concept over
//   main.cpp        the command line (CLI11) into Options;
//   app_source.cpp  Options checked and the band source opened (server, mesh or band file);
//   app_window.cpp  the GLFW window, the ImGui context, mouse and keyboard input, shutdown;
//   app_panel.cpp   the ImGui panel;
//   app.cpp         the main loop: levels of detail, the view-dependent stream, drawing and the
//                   screenshot mode;
//   app_tour.cpp    the tour mode (--tour): the camera orbits by itself and the frame times and
//                   each stream's time to its first level are printed.
//
// Ownership: App owns its band source, LodWorker, window and GL objects. Thread safety: App is
// used by the GUI thread only (GLFW and OpenGL require it); the sources and the LodWorker do
// their work on their own threads and are polled.

#include <chrono>
#include <cmath>
#include <cstdint>
#include <memory>
#include <optional>
#include <string>
#include <vector>

#include "camera.hpp"
#include "chihat/client/stream_client.hpp"
#include "chihat/mesh/mesh.hpp"
#include "lod.hpp"
#include "render.hpp"
#include "sources.hpp"

struct GLFWwindow;

namespace chihat::viewer {

// Exit statuses (chihat-view --help, docs/viewer.md); 0 is success.
constexpr int kExitError = 1;
constexpr int kExitUsage = 2;
constexpr int kExitTimeout = 3;

// The command line as parsed by main.cpp, checked later by App (open_source, open_window).
// Units: yaw and pitch in degrees (NaN: not given), timeout in seconds, size "WxH" in pixels.
struct Options {
  std::string url, model;
  std::string mesh_file, bands_file, original_file;
  std::string bands;  // A:B
  std::string encoding = "quantized16";  // same levels as float32 at half the bytes: docs/PERFORMANCE.md
  std::string selection;
  std::string window = "lanczos";
  std::string screenshot;
  int at_band = -1;
  bool at_final = false;   // --at-band final: the screenshot shows the final mesh
  // The stream asks for the exact mesh after its last band (StreamRequest.final_mesh) and shows
  // it as the last level: on unless --no-final-mesh.
  bool final_mesh = true;
  int final_mesh_bits = 0;  // 0: lossless
  std::string size = "960x720";
  double timeout = 60;
  bool panel = false;
  bool overlay = false;
  double yaw = std::nan(""), pitch = std::nan("");
  double zoom = 1;
  std::string view_mode = "whole";
  std::string box;  // fractions of the bounding box: x0,y0,z0,x1,y1,z1
  bool no_simplify = false;
  std::size_t max_triangles = 0;
  double tour = 0;  // seconds; > 0: orbit by itself this long, print the figures, exit
  double tolerance = 0;  // of the server's full-spectrum bands, relative to V/L³; 0: the server's own
};

// Prints "chihat-view: MESSAGE" to stderr and returns `code`, for `return fail(...)`.
int fail(const std::string& message, int code = kExitError);

// The view-dependent mode: which selection the stream should carry.
enum class ViewMode : int { kWhole = 0, kFrustum = 1, kBox = 2 };

struct BoxState {
  float min[3] = {0.0f, 0.0f, 0.0f};  // fractions of the bounding box, 0..1 per axis
  float max[3] = {0.5f, 1.0f, 1.0f};
  bool operator==(const BoxState&) const = default;
};

// The viewer: run() opens the source and the window, loops until the window is closed (or the
// screenshot is written) and returns the exit status. One App per process (GLFW is global).
class App {
 public:
  using Clock = std::chrono::steady_clock;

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
  void tour_move(float dt);
  void tour_frame(double frame_seconds);
  void tour_level_shown();
  int tour_report() const;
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
  std::shared_ptr<const LodMesh> final_lod_;  // the current generation's final mesh, once received
  OrbitCamera camera_;
  bool camera_framed_ = false;
  double last_x_ = 0, last_y_ = 0;

  // Panel state.
  bool follow_ = true;
  int slider_band_ = 0;
  bool flat_ = false;
  bool show_final_ = true;  // the final mesh replaces the last level while following the stream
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

  // Tour state (--tour): every frame's time and, per stream requested, when it was requested and
  // when its first level and its levels were shown (seconds since the start).
  struct TourStream {
    std::uint64_t generation = 0;
    double requested = 0, first_level = -1;
    int levels = 0, last_band = -1;
  };
  std::vector<double> tour_frame_seconds_;
  std::vector<TourStream> tour_streams_;
  double tour_clock_ = 0;  // seconds into the tour's orbit cycle
  Clock::time_point tour_start_ = Clock::now();

  // Screenshot state.
  Clock::time_point start_ = Clock::now();
  int shot_width_ = 0, shot_height_ = 0;
  std::unique_ptr<OffscreenTarget> target_;
};

}  // namespace chihat::viewer
