// chihat-view's window (app.hpp): GLFW with an OpenGL 3.3 core context, the ImGui context on it
// (or an offscreen target for a screenshot), mouse and keyboard input, and the teardown in the
// order GL needs.

#define GL_GLEXT_PROTOTYPES 1
#include <GL/glcorearb.h>
#include <GLFW/glfw3.h>
#include <imgui.h>
#include <backends/imgui_impl_glfw.h>
#include <backends/imgui_impl_opengl3.h>

#include <algorithm>
#include <cmath>
#include <cstdio>
#include <string>
#include <utility>

#include "app.hpp"

namespace chihat::viewer {

namespace {

// GLFW reports errors through a C callback without user data; the last one is kept here (GUI
// thread only: GLFW calls it from the thread that made the failing call) for the one-line exit.
std::string glfw_error_text;
void on_glfw_error(int code, const char* description) {
  glfw_error_text = std::string(description ? description : "unknown") + " (GLFW error " + std::to_string(code) + ")";
}

// Wheel steps since the last frame, consumed by handle_input (same thread, same reason).
float scroll_accumulated = 0;
void on_scroll(GLFWwindow*, double, double dy) { scroll_accumulated += static_cast<float>(dy); }

Result<std::pair<int, int>> parse_size(const std::string& text) {
  int w = 0, h = 0;
  char x = 0, extra = 0;
  if (std::sscanf(text.c_str(), "%d%c%d%c", &w, &x, &h, &extra) != 3 || (x != 'x' && x != 'X') || w < 16 || h < 16 ||
      w > 8192 || h > 8192) {
    return make_error(ErrorCode::kInvalidArgument, "--size '" + text + "': expected WxH, each 16..8192");
  }
  return std::pair{w, h};
}

}  // namespace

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

}  // namespace chihat::viewer
