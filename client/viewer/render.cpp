#include "render.hpp"

#define GL_GLEXT_PROTOTYPES 1
#include <GL/glcorearb.h>

#include <stb_image_write.h>

#include <cstring>

#include <glm/gtc/type_ptr.hpp>

#include "chihat/base/atomic_file.hpp"

namespace chihat::viewer {
namespace {

constexpr const char* kVertexShader = R"(#version 330 core
layout(location = 0) in vec3 position;
layout(location = 1) in vec3 normal;
uniform mat4 u_view;
uniform mat4 u_proj;
out vec3 v_normal;
out vec3 v_view_pos;
void main() {
  vec4 p = u_view * vec4(position, 1.0);
  v_view_pos = p.xyz;
  // The view matrix is a rotation plus translation, so it maps normals as it maps directions.
  v_normal = mat3(u_view) * normal;
  gl_Position = u_proj * p;
}
)";

constexpr const char* kFragmentShader = R"(#version 330 core
in vec3 v_normal;
in vec3 v_view_pos;
uniform vec3 u_colour;
uniform float u_alpha;
uniform int u_flat;
out vec4 frag;
void main() {
  vec3 n = u_flat != 0 ? normalize(cross(dFdx(v_view_pos), dFdy(v_view_pos))) : normalize(v_normal);
  vec3 to_eye = normalize(-v_view_pos);
  // Inner faces (seen through a cut or from inside) are lit from their own side, darker.
  float side = 1.0;
  if (dot(n, to_eye) < 0.0) { n = -n; side = 0.55; }
  vec3 key = normalize(vec3(0.35, 0.6, 1.0));
  vec3 fill = normalize(vec3(-0.6, -0.2, 0.4));
  float diffuse = max(dot(n, key), 0.0) * 0.75 + max(dot(n, fill), 0.0) * 0.25;
  float spec = pow(max(dot(n, normalize(key + to_eye)), 0.0), 48.0) * 0.25;
  vec3 c = u_colour * (0.18 + diffuse) * side + vec3(spec);
  frag = vec4(c, u_alpha);
}
)";

Result<unsigned> compile(GLenum type, const char* source) {
  const GLuint shader = glCreateShader(type);
  glShaderSource(shader, 1, &source, nullptr);
  glCompileShader(shader);
  GLint ok = 0;
  glGetShaderiv(shader, GL_COMPILE_STATUS, &ok);
  if (!ok) {
    char log[2048] = {};
    glGetShaderInfoLog(shader, sizeof log - 1, nullptr, log);
    glDeleteShader(shader);
    return make_error(ErrorCode::kInternal, std::string(type == GL_VERTEX_SHADER ? "vertex" : "fragment") +
                                                " shader does not compile: " + log);
  }
  return shader;
}

}  // namespace

GpuMesh::~GpuMesh() {
  if (vao_) glDeleteVertexArrays(1, &vao_);
  if (vbo_[0]) glDeleteBuffers(2, vbo_);
  if (ebo_) glDeleteBuffers(1, &ebo_);
}

void GpuMesh::upload(const LodMesh& mesh) {
  if (!vao_) {
    glGenVertexArrays(1, &vao_);
    glGenBuffers(2, vbo_);
    glGenBuffers(1, &ebo_);
  }
  glBindVertexArray(vao_);
  glBindBuffer(GL_ARRAY_BUFFER, vbo_[0]);
  glBufferData(GL_ARRAY_BUFFER, static_cast<GLsizeiptr>(mesh.positions.size() * sizeof(float)),
               mesh.positions.data(), GL_STATIC_DRAW);
  glEnableVertexAttribArray(0);
  glVertexAttribPointer(0, 3, GL_FLOAT, GL_FALSE, 0, nullptr);
  glBindBuffer(GL_ARRAY_BUFFER, vbo_[1]);
  glBufferData(GL_ARRAY_BUFFER, static_cast<GLsizeiptr>(mesh.normals.size() * sizeof(float)), mesh.normals.data(),
               GL_STATIC_DRAW);
  glEnableVertexAttribArray(1);
  glVertexAttribPointer(1, 3, GL_FLOAT, GL_FALSE, 0, nullptr);
  glBindBuffer(GL_ELEMENT_ARRAY_BUFFER, ebo_);
  glBufferData(GL_ELEMENT_ARRAY_BUFFER, static_cast<GLsizeiptr>(mesh.indices.size() * sizeof(std::uint32_t)),
               mesh.indices.data(), GL_STATIC_DRAW);
  glBindVertexArray(0);
  count_ = static_cast<int>(mesh.indices.size());
}

void GpuMesh::draw() const {
  if (count_ == 0) return;
  glBindVertexArray(vao_);
  glDrawElements(GL_TRIANGLES, count_, GL_UNSIGNED_INT, nullptr);
  glBindVertexArray(0);
}

Result<bool> Renderer::init(Renderer& r) {
  Result<unsigned> vs = compile(GL_VERTEX_SHADER, kVertexShader);
  if (!vs) return vs.error();
  Result<unsigned> fs = compile(GL_FRAGMENT_SHADER, kFragmentShader);
  if (!fs) {
    glDeleteShader(*vs);
    return fs.error();
  }
  r.program_ = glCreateProgram();
  glAttachShader(r.program_, *vs);
  glAttachShader(r.program_, *fs);
  glLinkProgram(r.program_);
  glDeleteShader(*vs);
  glDeleteShader(*fs);
  GLint ok = 0;
  glGetProgramiv(r.program_, GL_LINK_STATUS, &ok);
  if (!ok) {
    char log[2048] = {};
    glGetProgramInfoLog(r.program_, sizeof log - 1, nullptr, log);
    return make_error(ErrorCode::kInternal, std::string("shader program does not link: ") + log);
  }
  r.u_view_ = glGetUniformLocation(r.program_, "u_view");
  r.u_proj_ = glGetUniformLocation(r.program_, "u_proj");
  r.u_colour_ = glGetUniformLocation(r.program_, "u_colour");
  r.u_alpha_ = glGetUniformLocation(r.program_, "u_alpha");
  r.u_flat_ = glGetUniformLocation(r.program_, "u_flat");
  return true;
}

Renderer::~Renderer() {
  if (program_) glDeleteProgram(program_);
}

void Renderer::begin_frame(int width, int height, glm::vec3 background) const {
  glViewport(0, 0, width, height);
  glClearColor(background.r, background.g, background.b, 1.0f);
  glClear(GL_COLOR_BUFFER_BIT | GL_DEPTH_BUFFER_BIT);
  glEnable(GL_DEPTH_TEST);
  glDepthFunc(GL_LEQUAL);
  glDisable(GL_CULL_FACE);  // inner faces are shaded differently, not culled (cuts, selections)
}

void Renderer::draw(const GpuMesh& mesh, const glm::mat4& view, const glm::mat4& projection,
                    const DrawStyle& style) const {
  glUseProgram(program_);
  glUniformMatrix4fv(u_view_, 1, GL_FALSE, glm::value_ptr(view));
  glUniformMatrix4fv(u_proj_, 1, GL_FALSE, glm::value_ptr(projection));
  glUniform3f(u_colour_, style.colour.r, style.colour.g, style.colour.b);
  glUniform1f(u_alpha_, style.alpha);
  glUniform1i(u_flat_, style.flat ? 1 : 0);
  const bool blend = style.alpha < 1.0f;
  if (blend) {
    glEnable(GL_BLEND);
    glBlendFunc(GL_SRC_ALPHA, GL_ONE_MINUS_SRC_ALPHA);
    glDepthMask(GL_FALSE);
  }
  if (style.wireframe) {
    glPolygonMode(GL_FRONT_AND_BACK, GL_LINE);
    // Pull the lines towards the eye so that they win against the surface they outline.
    glEnable(GL_POLYGON_OFFSET_LINE);
    glPolygonOffset(-1.0f, -1.0f);
  }
  mesh.draw();
  if (style.wireframe) {
    glPolygonMode(GL_FRONT_AND_BACK, GL_FILL);
    glDisable(GL_POLYGON_OFFSET_LINE);
  }
  if (blend) {
    glDepthMask(GL_TRUE);
    glDisable(GL_BLEND);
  }
  glUseProgram(0);
}

Result<bool> OffscreenTarget::init(OffscreenTarget& t, int width, int height) {
  GLint max_size = 0;
  glGetIntegerv(GL_MAX_RENDERBUFFER_SIZE, &max_size);
  if (width < 1 || height < 1 || width > max_size || height > max_size) {
    return make_error(ErrorCode::kInvalidArgument, "--size " + std::to_string(width) + "x" + std::to_string(height) +
                                                       ": each side must be in 1.." + std::to_string(max_size));
  }
  t.width_ = width;
  t.height_ = height;
  glGenFramebuffers(1, &t.fbo_);
  glGenRenderbuffers(1, &t.colour_);
  glGenRenderbuffers(1, &t.depth_);
  glBindRenderbuffer(GL_RENDERBUFFER, t.colour_);
  glRenderbufferStorage(GL_RENDERBUFFER, GL_RGBA8, width, height);
  glBindRenderbuffer(GL_RENDERBUFFER, t.depth_);
  glRenderbufferStorage(GL_RENDERBUFFER, GL_DEPTH_COMPONENT24, width, height);
  glBindFramebuffer(GL_FRAMEBUFFER, t.fbo_);
  glFramebufferRenderbuffer(GL_FRAMEBUFFER, GL_COLOR_ATTACHMENT0, GL_RENDERBUFFER, t.colour_);
  glFramebufferRenderbuffer(GL_FRAMEBUFFER, GL_DEPTH_ATTACHMENT, GL_RENDERBUFFER, t.depth_);
  const GLenum status = glCheckFramebufferStatus(GL_FRAMEBUFFER);
  glBindFramebuffer(GL_FRAMEBUFFER, 0);
  if (status != GL_FRAMEBUFFER_COMPLETE) {
    return make_error(ErrorCode::kInternal, "offscreen framebuffer incomplete (status " + std::to_string(status) + ")");
  }
  return true;
}

OffscreenTarget::~OffscreenTarget() {
  if (fbo_) glDeleteFramebuffers(1, &fbo_);
  if (colour_) glDeleteRenderbuffers(1, &colour_);
  if (depth_) glDeleteRenderbuffers(1, &depth_);
}

void OffscreenTarget::bind() const { glBindFramebuffer(GL_FRAMEBUFFER, fbo_); }
void OffscreenTarget::unbind() { glBindFramebuffer(GL_FRAMEBUFFER, 0); }

std::vector<std::uint8_t> OffscreenTarget::read_rgba() const {
  const std::size_t row = static_cast<std::size_t>(width_) * 4;
  std::vector<std::uint8_t> pixels(row * static_cast<std::size_t>(height_));
  glBindFramebuffer(GL_READ_FRAMEBUFFER, fbo_);
  glPixelStorei(GL_PACK_ALIGNMENT, 1);
  glReadPixels(0, 0, width_, height_, GL_RGBA, GL_UNSIGNED_BYTE, pixels.data());
  glBindFramebuffer(GL_READ_FRAMEBUFFER, 0);
  std::vector<std::uint8_t> flipped(pixels.size());
  for (int y = 0; y < height_; ++y) {
    std::memcpy(flipped.data() + static_cast<std::size_t>(y) * row,
                pixels.data() + static_cast<std::size_t>(height_ - 1 - y) * row, row);
  }
  return flipped;
}

Result<bool> write_png(const std::filesystem::path& path, const std::vector<std::uint8_t>& rgba, int width,
                       int height) {
  std::string bytes;
  auto append = [](void* context, void* data, int size) {
    static_cast<std::string*>(context)->append(static_cast<const char*>(data), static_cast<std::size_t>(size));
  };
  if (!stbi_write_png_to_func(append, &bytes, width, height, 4, rgba.data(), width * 4)) {
    return make_error(ErrorCode::kInternal, path.string() + ": PNG encoding failed");
  }
  return write_file_atomically(path, bytes);
}

}  // namespace chihat::viewer
