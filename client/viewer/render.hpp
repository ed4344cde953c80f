#pragma once
// OpenGL 3.3 core rendering of chihat-view: shaded meshes (per-vertex normals, two-sided
// headlight + fill light, optional flat shading from screen-space derivatives), a wireframe or
// translucent overlay, an offscreen target for screenshots and PNG output.
//
// Every GL call needs the window's context current on the calling thread (the GUI thread);
// nothing here is thread-safe. Objects own their GL names and free them in the destructor.
// Positions are float32 mesh units relative to the viewer origin (lod.hpp).

#include <cstdint>
#include <filesystem>
#include <string>
#include <vector>

#include <glm/glm.hpp>

#include "chihat/base/result.hpp"
#include "lod.hpp"

namespace chihat::viewer {

// One mesh on the GPU (VAO + position/normal VBOs + index buffer). Upload is O(V + T).
class GpuMesh {
 public:
  GpuMesh() = default;
  ~GpuMesh();
  GpuMesh(const GpuMesh&) = delete;
  GpuMesh& operator=(const GpuMesh&) = delete;
  void upload(const LodMesh& mesh);
  void draw() const;
  bool empty() const { return count_ == 0; }
  std::size_t triangles() const { return static_cast<std::size_t>(count_) / 3; }

 private:
  unsigned vao_ = 0, vbo_[2] = {0, 0}, ebo_ = 0;
  int count_ = 0;
};

struct DrawStyle {
  glm::vec3 colour{0.80f, 0.62f, 0.42f};
  float alpha = 1.0f;       // < 1: blended, depth writes off
  bool wireframe = false;   // glPolygonMode lines
  bool flat = false;        // facet normals from derivatives instead of the vertex normals
};

// The shader program (compiled once) and the per-frame state.
class Renderer {
 public:
  // kInternal with the GLSL log when the shaders do not compile or link.
  static Result<bool> init(Renderer& renderer);
  ~Renderer();
  Renderer() = default;
  Renderer(const Renderer&) = delete;
  Renderer& operator=(const Renderer&) = delete;

  void begin_frame(int width, int height, glm::vec3 background) const;
  void draw(const GpuMesh& mesh, const glm::mat4& view, const glm::mat4& projection, const DrawStyle& style) const;

 private:
  unsigned program_ = 0;
  int u_view_ = -1, u_proj_ = -1, u_colour_ = -1, u_alpha_ = -1, u_flat_ = -1;
};

// A framebuffer of its own size (RGBA8 colour + 24-bit depth), for screenshots that do not
// depend on the window system's framebuffer (hidden windows have no reliable one).
class OffscreenTarget {
 public:
  static Result<bool> init(OffscreenTarget& target, int width, int height);
  ~OffscreenTarget();
  OffscreenTarget() = default;
  OffscreenTarget(const OffscreenTarget&) = delete;
  OffscreenTarget& operator=(const OffscreenTarget&) = delete;
  void bind() const;
  static void unbind();
  // RGBA rows top to bottom (GL reads bottom-up; flipped here). O(width·height).
  std::vector<std::uint8_t> read_rgba() const;
  int width() const { return width_; }
  int height() const { return height_; }

 private:
  unsigned fbo_ = 0, colour_ = 0, depth_ = 0;
  int width_ = 0, height_ = 0;
};

// PNG bytes of RGBA rows (stb_image_write), written atomically (atomic_file.hpp): a reader
// never sees a partial image. kIo naming the path on failure.
Result<bool> write_png(const std::filesystem::path& path, const std::vector<std::uint8_t>& rgba, int width,
                       int height);

}  // namespace chihat::viewer
