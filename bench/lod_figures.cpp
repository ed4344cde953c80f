// lod_figures: the levels-of-detail and texture-transfer figures of docs/reconstruction.md
// (the paper's Figures 5 and 6), rendered in software (orthographic z-buffer, Gouraud shading,
// 2x supersampling) and written as PNG with stb_image_write (as the viewer writes screenshots).
//
//   lod_figures [--out DIR] [--only lod|transfer]      (default: <source>/docs/figures, both)
//
// Writes lod-spot.png (the original and its levels of detail with their coefficient count,
// bytes and Hausdorff error) and transfer.png (source, target, result).
#include <stb_image_write.h>

#include <algorithm>
#include <array>
#include <cmath>
#include <cstdint>
#include <cstdio>
#include <filesystem>
#include <fstream>
#include <numbers>
#include <string>
#include <vector>

#include "bench_cli.hpp"
#include "chihat/bands/band_codec.hpp"
#include "chihat/bands/bands.hpp"
#include "chihat/mesh/mesh_check.hpp"
#include "chihat/mesh/mesh_distance.hpp"
#include "chihat/recon/reconstruct.hpp"
#include "chihat/recon/transfer.hpp"

namespace {

using namespace chihat;

// The classic 5x7 column font (bit 0 = top row), ASCII 32..126.
constexpr std::uint8_t kFont[95][5] = {
    {0x00, 0x00, 0x00, 0x00, 0x00}, {0x00, 0x00, 0x5F, 0x00, 0x00}, {0x00, 0x07, 0x00, 0x07, 0x00},
    {0x14, 0x7F, 0x14, 0x7F, 0x14}, {0x24, 0x2A, 0x7F, 0x2A, 0x12}, {0x23, 0x13, 0x08, 0x64, 0x62},
    {0x36, 0x49, 0x56, 0x20, 0x50}, {0x00, 0x08, 0x07, 0x03, 0x00}, {0x00, 0x1C, 0x22, 0x41, 0x00},
    {0x00, 0x41, 0x22, 0x1C, 0x00}, {0x2A, 0x1C, 0x7F, 0x1C, 0x2A}, {0x08, 0x08, 0x3E, 0x08, 0x08},
    {0x00, 0x80, 0x70, 0x30, 0x00}, {0x08, 0x08, 0x08, 0x08, 0x08}, {0x00, 0x00, 0x60, 0x60, 0x00},
    {0x20, 0x10, 0x08, 0x04, 0x02}, {0x3E, 0x51, 0x49, 0x45, 0x3E}, {0x00, 0x42, 0x7F, 0x40, 0x00},
    {0x72, 0x49, 0x49, 0x49, 0x46}, {0x21, 0x41, 0x49, 0x4D, 0x33}, {0x18, 0x14, 0x12, 0x7F, 0x10},
    {0x27, 0x45, 0x45, 0x45, 0x39}, {0x3C, 0x4A, 0x49, 0x49, 0x31}, {0x41, 0x21, 0x11, 0x09, 0x07},
    {0x36, 0x49, 0x49, 0x49, 0x36}, {0x46, 0x49, 0x49, 0x29, 0x1E}, {0x00, 0x00, 0x14, 0x00, 0x00},
    {0x00, 0x40, 0x34, 0x00, 0x00}, {0x00, 0x08, 0x14, 0x22, 0x41}, {0x14, 0x14, 0x14, 0x14, 0x14},
    {0x00, 0x41, 0x22, 0x14, 0x08}, {0x02, 0x01, 0x59, 0x09, 0x06}, {0x3E, 0x41, 0x5D, 0x59, 0x4E},
    {0x7C, 0x12, 0x11, 0x12, 0x7C}, {0x7F, 0x49, 0x49, 0x49, 0x36}, {0x3E, 0x41, 0x41, 0x41, 0x22},
    {0x7F, 0x41, 0x41, 0x41, 0x3E}, {0x7F, 0x49, 0x49, 0x49, 0x41}, {0x7F, 0x09, 0x09, 0x09, 0x01},
    {0x3E, 0x41, 0x41, 0x51, 0x73}, {0x7F, 0x08, 0x08, 0x08, 0x7F}, {0x00, 0x41, 0x7F, 0x41, 0x00},
    {0x20, 0x40, 0x41, 0x3F, 0x01}, {0x7F, 0x08, 0x14, 0x22, 0x41}, {0x7F, 0x40, 0x40, 0x40, 0x40},
    {0x7F, 0x02, 0x1C, 0x02, 0x7F}, {0x7F, 0x04, 0x08, 0x10, 0x7F}, {0x3E, 0x41, 0x41, 0x41, 0x3E},
    {0x7F, 0x09, 0x09, 0x09, 0x06}, {0x3E, 0x41, 0x51, 0x21, 0x5E}, {0x7F, 0x09, 0x19, 0x29, 0x46},
    {0x26, 0x49, 0x49, 0x49, 0x32}, {0x03, 0x01, 0x7F, 0x01, 0x03}, {0x3F, 0x40, 0x40, 0x40, 0x3F},
    {0x1F, 0x20, 0x40, 0x20, 0x1F}, {0x3F, 0x40, 0x38, 0x40, 0x3F}, {0x63, 0x14, 0x08, 0x14, 0x63},
    {0x03, 0x04, 0x78, 0x04, 0x03}, {0x61, 0x59, 0x49, 0x4D, 0x43}, {0x00, 0x7F, 0x41, 0x41, 0x41},
    {0x02, 0x04, 0x08, 0x10, 0x20}, {0x00, 0x41, 0x41, 0x41, 0x7F}, {0x04, 0x02, 0x01, 0x02, 0x04},
    {0x40, 0x40, 0x40, 0x40, 0x40}, {0x00, 0x03, 0x07, 0x08, 0x00}, {0x20, 0x54, 0x54, 0x78, 0x40},
    {0x7F, 0x28, 0x44, 0x44, 0x38}, {0x38, 0x44, 0x44, 0x44, 0x28}, {0x38, 0x44, 0x44, 0x28, 0x7F},
    {0x38, 0x54, 0x54, 0x54, 0x18}, {0x00, 0x08, 0x7E, 0x09, 0x02}, {0x18, 0xA4, 0xA4, 0x9C, 0x78},
    {0x7F, 0x08, 0x04, 0x04, 0x78}, {0x00, 0x44, 0x7D, 0x40, 0x00}, {0x20, 0x40, 0x40, 0x3D, 0x00},
    {0x7F, 0x10, 0x28, 0x44, 0x00}, {0x00, 0x41, 0x7F, 0x40, 0x00}, {0x7C, 0x04, 0x78, 0x04, 0x78},
    {0x7C, 0x08, 0x04, 0x04, 0x78}, {0x38, 0x44, 0x44, 0x44, 0x38}, {0xFC, 0x18, 0x24, 0x24, 0x18},
    {0x18, 0x24, 0x24, 0x18, 0xFC}, {0x7C, 0x08, 0x04, 0x04, 0x08}, {0x48, 0x54, 0x54, 0x54, 0x24},
    {0x04, 0x04, 0x3F, 0x44, 0x24}, {0x3C, 0x40, 0x40, 0x20, 0x7C}, {0x1C, 0x20, 0x40, 0x20, 0x1C},
    {0x3C, 0x40, 0x30, 0x40, 0x3C}, {0x44, 0x28, 0x10, 0x28, 0x44}, {0x4C, 0x90, 0x90, 0x90, 0x7C},
    {0x44, 0x64, 0x54, 0x4C, 0x44}, {0x00, 0x08, 0x36, 0x41, 0x00}, {0x00, 0x00, 0x77, 0x00, 0x00},
    {0x00, 0x41, 0x36, 0x08, 0x00}, {0x02, 0x01, 0x02, 0x04, 0x02}};

struct Image {
  int w = 0, h = 0;
  std::vector<std::uint8_t> rgb;
  Image(int width, int height, std::uint8_t fill = 255)
      : w(width), h(height), rgb(static_cast<std::size_t>(width) * height * 3, fill) {}
  std::uint8_t* at(int x, int y) { return &rgb[(static_cast<std::size_t>(y) * w + x) * 3]; }
};

void draw_text(Image& img, int x, int y, const std::string& text, int scale = 2) {
  for (const char ch : text) {
    const int c = (ch < 32 || ch > 126) ? 0 : ch - 32;
    for (int col = 0; col < 5; ++col) {
      for (int row = 0; row < 8; ++row) {
        if (!((kFont[c][col] >> row) & 1)) continue;
        for (int dy = 0; dy < scale; ++dy) {
          for (int dx = 0; dx < scale; ++dx) {
            const int px = x + col * scale + dx, py = y + row * scale + dy;
            if (px >= 0 && py >= 0 && px < img.w && py < img.h) {
              std::uint8_t* p = img.at(px, py);
              p[0] = p[1] = p[2] = 30;
            }
          }
        }
      }
    }
    x += 6 * scale;
  }
}

int text_width(const std::string& text, int scale = 2) { return static_cast<int>(text.size()) * 6 * scale; }

// The image as an 8-bit RGB PNG, through stb_image_write like the viewer's screenshots.
bool write_png(const Image& img, const std::filesystem::path& path) {
  return stbi_write_png(path.c_str(), img.w, img.h, 3, img.rgb.data(), img.w * 3) != 0;
}

struct View {
  Vec3 right, up, toward;  // orthonormal camera basis; toward points from the scene to the eye
  Vec3 centre;
  double scale = 1;  // pixels per mesh unit (final resolution)
};

View make_view(const BoundingBox& box, double azimuth_deg, double elevation_deg, int up_axis, int tile) {
  const double az = azimuth_deg * std::numbers::pi / 180, el = elevation_deg * std::numbers::pi / 180;
  // World up is the chosen axis; the view circles around it.
  Vec3 up_world{}, a{}, b{};
  up_world[up_axis] = 1;
  a[(up_axis + 1) % 3] = 1;
  b[(up_axis + 2) % 3] = 1;
  const Vec3 toward = std::cos(el) * (std::cos(az) * b + std::sin(az) * a) + std::sin(el) * up_world;
  Vec3 right = cross(up_world, toward);
  right = (1 / norm(right)) * right;
  const Vec3 up = cross(toward, right);
  View v{right, up, toward, box.centre(), 1};
  double extent = 0;
  for (int c = 0; c < 8; ++c) {
    const Vec3 p{(c & 1) ? box.max.x : box.min.x, (c & 2) ? box.max.y : box.min.y, (c & 4) ? box.max.z : box.min.z};
    const Vec3 d = p - v.centre;
    extent = std::max({extent, std::abs(dot(d, right)), std::abs(dot(d, up))});
  }
  v.scale = 0.46 * tile / extent;
  return v;
}

// Renders `mesh` into a tile of `tile` x `tile` pixels (2x supersampled, box-filtered).
Image render(const TriangleMesh& mesh, const View& view, int tile, std::array<double, 3> colour) {
  const int ss = 2, n = tile * ss;
  std::vector<double> depth(static_cast<std::size_t>(n) * n, -1e300);
  std::vector<std::array<double, 3>> pix(static_cast<std::size_t>(n) * n, {1, 1, 1});
  std::vector<Vec3> normals(mesh.vertices.size());
  for (const auto& t : mesh.triangles) {
    const Vec3 fn = cross(mesh.vertices[t[1]] - mesh.vertices[t[0]], mesh.vertices[t[2]] - mesh.vertices[t[0]]);
    for (const auto i : t) normals[i] = normals[i] + fn;  // area-weighted
  }
  for (auto& nv : normals) {
    const double len = norm(nv);
    if (len > 0) nv = (1 / len) * nv;
  }
  const Vec3 light = [&] {
    const Vec3 l = view.toward + 0.5 * view.up - 0.4 * view.right;
    return (1 / norm(l)) * l;
  }();
  auto shade = [&](Vec3 nrm) {
    const double diffuse = std::max(0.0, dot(nrm, light));
    const Vec3 half = [&] {
      const Vec3 hv = light + view.toward;
      return (1 / norm(hv)) * hv;
    }();
    const double spec = std::pow(std::max(0.0, dot(nrm, half)), 40);
    return std::array<double, 3>{0.18 + 0.72 * diffuse, 0.18 + 0.72 * diffuse, spec * 0.25};
  };
  struct P {
    double x, y, z;
  };
  std::vector<P> proj(mesh.vertices.size());
  std::vector<std::array<double, 3>> lit(mesh.vertices.size());
  for (std::size_t i = 0; i < mesh.vertices.size(); ++i) {
    const Vec3 d = mesh.vertices[i] - view.centre;
    proj[i] = {n / 2.0 + dot(d, view.right) * view.scale * ss, n / 2.0 - dot(d, view.up) * view.scale * ss,
               dot(d, view.toward)};
    lit[i] = shade(normals[i]);
  }
  for (const auto& t : mesh.triangles) {
    const P a = proj[t[0]], b = proj[t[1]], c = proj[t[2]];
    const double area = (b.x - a.x) * (c.y - a.y) - (b.y - a.y) * (c.x - a.x);
    if (area >= 0) continue;  // back-facing (screen y points down)
    const int x0 = std::max(0, static_cast<int>(std::floor(std::min({a.x, b.x, c.x}))));
    const int x1 = std::min(n - 1, static_cast<int>(std::ceil(std::max({a.x, b.x, c.x}))));
    const int y0 = std::max(0, static_cast<int>(std::floor(std::min({a.y, b.y, c.y}))));
    const int y1 = std::min(n - 1, static_cast<int>(std::ceil(std::max({a.y, b.y, c.y}))));
    for (int y = y0; y <= y1; ++y) {
      for (int x = x0; x <= x1; ++x) {
        const double px = x + 0.5, py = y + 0.5;
        const double w0 = ((b.x - px) * (c.y - py) - (b.y - py) * (c.x - px)) / area;
        const double w1 = ((c.x - px) * (a.y - py) - (c.y - py) * (a.x - px)) / area;
        const double w2 = 1 - w0 - w1;
        if (w0 < 0 || w1 < 0 || w2 < 0) continue;
        const double z = w0 * a.z + w1 * b.z + w2 * c.z;
        const std::size_t k = static_cast<std::size_t>(y) * n + x;
        if (z <= depth[k]) continue;
        depth[k] = z;
        const auto& la = lit[t[0]];
        const auto& lb = lit[t[1]];
        const auto& lc = lit[t[2]];
        const double d = w0 * la[0] + w1 * lb[0] + w2 * lc[0];
        const double s = w0 * la[2] + w1 * lb[2] + w2 * lc[2];
        pix[k] = {colour[0] * d + s, colour[1] * d + s, colour[2] * d + s};
      }
    }
  }
  Image img(tile, tile);
  for (int y = 0; y < tile; ++y) {
    for (int x = 0; x < tile; ++x) {
      double acc[3] = {0, 0, 0};
      for (int dy = 0; dy < ss; ++dy) {
        for (int dx = 0; dx < ss; ++dx) {
          const auto& p = pix[static_cast<std::size_t>(y * ss + dy) * n + (x * ss + dx)];
          for (int ch = 0; ch < 3; ++ch) acc[ch] += p[ch];
        }
      }
      for (int ch = 0; ch < 3; ++ch) {
        img.at(x, y)[ch] = static_cast<std::uint8_t>(std::clamp(acc[ch] / (ss * ss), 0.0, 1.0) * 255 + 0.5);
      }
    }
  }
  return img;
}

struct Panel {
  Image image;
  std::vector<std::string> lines;
};

void compose(const std::vector<Panel>& panels, const std::string& title, const std::filesystem::path& path) {
  const int tile = panels.front().image.w, gap = 10, text_h = 20, top = 36;
  std::size_t max_lines = 0;
  for (const auto& p : panels) max_lines = std::max(max_lines, p.lines.size());
  const int w = static_cast<int>(panels.size()) * (tile + gap) + gap;
  const int h = top + tile + static_cast<int>(max_lines) * text_h + 14;
  Image out(w, h);
  draw_text(out, gap, 10, title);
  for (std::size_t i = 0; i < panels.size(); ++i) {
    const int x0 = gap + static_cast<int>(i) * (tile + gap);
    for (int y = 0; y < tile; ++y) {
      std::copy_n(&panels[i].image.rgb[static_cast<std::size_t>(y) * tile * 3], tile * 3, out.at(x0, top + y));
    }
    for (std::size_t l = 0; l < panels[i].lines.size(); ++l) {
      const std::string& s = panels[i].lines[l];
      draw_text(out, x0 + std::max(0, (tile - text_width(s)) / 2), top + tile + 4 + static_cast<int>(l) * text_h, s);
    }
  }
  if (!write_png(out, path)) std::fprintf(stderr, "lod_figures: cannot write %s\n", path.string().c_str());
  std::printf("wrote %s (%d x %d)\n", path.string().c_str(), w, h);
}

std::string with_commas(std::size_t v) {
  const std::string digits = std::to_string(v);
  std::string out;
  for (std::size_t i = 0; i < digits.size(); ++i) {
    if (i > 0 && (digits.size() - i) % 3 == 0) out.push_back(',');
    out.push_back(digits[i]);
  }
  return out;
}

std::string kilobytes(std::size_t bytes) {
  char buf[32];
  std::snprintf(buf, sizeof buf, bytes < 10240 ? "%.1f kB" : "%.0f kB", bytes / 1000.0);
  return buf;
}

// A sphere of radius 1 with a regular pattern of bumps: the detail-rich source of the transfer.
TriangleMesh bumpy_sphere() {
  TriangleMesh m;
  const int nu = 160, nv = 80;
  auto radius = [](double theta, double phi) {
    return 1 + 0.06 * std::sin(12 * phi) * std::sin(12 * theta) * std::sin(theta);
  };
  m.vertices.push_back({0, 0, 1});
  for (int j = 1; j < nv; ++j) {
    const double theta = std::numbers::pi * j / nv;
    for (int i = 0; i < nu; ++i) {
      const double phi = 2 * std::numbers::pi * i / nu;
      const double r = radius(theta, phi);
      m.vertices.push_back({r * std::sin(theta) * std::cos(phi), r * std::sin(theta) * std::sin(phi), r * std::cos(theta)});
    }
  }
  m.vertices.push_back({0, 0, -1});
  auto ring = [&](int j, int i) { return static_cast<std::uint32_t>(1 + (j - 1) * nu + (i % nu)); };
  const auto south = static_cast<std::uint32_t>(m.vertices.size() - 1);
  for (int i = 0; i < nu; ++i) m.triangles.push_back({0, ring(1, i), ring(1, i + 1)});
  for (int j = 1; j + 1 < nv; ++j) {
    for (int i = 0; i < nu; ++i) {
      m.triangles.push_back({ring(j, i), ring(j + 1, i), ring(j + 1, i + 1)});
      m.triangles.push_back({ring(j, i), ring(j + 1, i + 1), ring(j, i + 1)});
    }
  }
  for (int i = 0; i < nu; ++i) m.triangles.push_back({ring(nv - 1, i), south, ring(nv - 1, i + 1)});
  return m;
}

}  // namespace

int main(int argc, char** argv) {
  std::filesystem::path out_dir = std::filesystem::path(CHIHAT_SOURCE_DIR) / "docs" / "figures";
  std::string only;
  CLI::App app{"lod_figures: the figures of docs/reconstruction.md as PNG"};
  app.add_option("--out", out_dir, "Directory for the PNG files")->capture_default_str();
  app.add_option("--only", only, "One figure: lod or transfer (default: both)");
  if (const auto status = chihat::bench::parse_command_line(app, argc, argv)) return *status;
  std::filesystem::create_directories(out_dir);
  const int tile = 240;
  const std::array<double, 3> clay{0.93, 0.80, 0.62}, blue{0.62, 0.75, 0.93}, green{0.66, 0.88, 0.66};

  // Figure 5: levels of detail.
  if (only.empty() || only == "lod") {
    auto spot = load_solid(std::filesystem::path(CHIHAT_SOURCE_DIR) / "samples" / "spot-6k.ply");
    if (!spot) {
      std::fprintf(stderr, "lod_figures: %s\n", spot.error().message.c_str());
      return 1;
    }
    const int levels[] = {4, 8, 16, 32, 48};
    auto frame = ModelFrame::around(bounding_box(spot->mesh));
    auto bands = compute_bands(spot->mesh, *frame, 48, {}, [](int b, std::size_t, double s) {
      std::fprintf(stderr, "\rband %d (%.2f s)   ", b, s);
    });
    std::fprintf(stderr, "\n");
    const View view = make_view(bounding_box(spot->mesh), 35, 15, 1, tile);
    std::vector<Panel> panels;
    for (const int b : levels) {
      ReconstructOptions o;
      o.band = b;
      auto r = reconstruct(*bands, o);
      auto c = compare_meshes(r->mesh, spot->mesh);
      const std::size_t count = cumulative_size(b);
      char hd[64];
      std::snprintf(hd, sizeof hd, "Hausdorff %.2f %%", 100 * c->hausdorff_relative);
      panels.push_back({render(r->mesh, view, tile, clay),
                        {"band " + std::to_string(b), with_commas(count) + " coefficients",
                         kilobytes(encoded_size(BandEncoding::kFloat32, count)) + " (float32)", hd}});
    }
    panels.push_back({render(spot->mesh, view, tile, clay),
                      {"original", with_commas(spot->mesh.triangles.size()) + " triangles",
                       kilobytes(spot->mesh.vertices.size() * 12 + spot->mesh.triangles.size() * 12) + " (PLY)", ""}});
    compose(panels, "Levels of detail of spot-6k: bands 0..b, default window (lanczos 0.25)", out_dir / "lod-spot.png");
  }

  // Figure 6: texture transfer of a bumpy sphere's bands 10..32 onto spot.
  if (only.empty() || only == "transfer") {
    auto spot = load_solid(std::filesystem::path(CHIHAT_SOURCE_DIR) / "samples" / "spot-6k.ply");
    auto source = make_solid(bumpy_sphere(), "bumpy sphere");
    if (!spot || !source) {
      std::fprintf(stderr, "lod_figures: cannot load the transfer meshes\n");
      return 1;
    }
    const int b0 = 10, b1 = 32;
    auto target_frame = ModelFrame::around(bounding_box(spot->mesh));
    auto source_frame = ModelFrame::around(bounding_box(source->mesh));
    auto tb = compute_bands(spot->mesh, *target_frame, b1);
    auto sb = compute_bands(source->mesh, *source_frame, b1);
    const View sview = make_view(bounding_box(source->mesh), 35, 20, 2, tile);
    const View tview = make_view(bounding_box(spot->mesh), 35, 15, 1, tile);
    std::vector<Panel> panels;
    panels.push_back({render(source->mesh, sview, tile, blue), {"source", "bumpy sphere"}});
    ReconstructOptions o;
    o.band = b1;
    auto own = reconstruct(*tb, o);
    panels.push_back({render(own->mesh, tview, tile, clay), {"target", "spot-6k", "band " + std::to_string(b1)}});
    for (const double gain : {0.5, 1.0, 2.0}) {
      auto mixed = transfer_bands(*tb, *sb, b0, b1, gain);
      auto r = reconstruct(*mixed, o);
      char g[32], bands_text[48];
      std::snprintf(g, sizeof g, "gain %g", gain);
      std::snprintf(bands_text, sizeof bands_text, "bands %d..%d, fit", b0, b1);
      panels.push_back({render(r->mesh, tview, tile, green), {"result", g, bands_text}});
    }
    compose(panels, "Geometric texture transfer: target + gain x source bands, reconstructed", out_dir / "transfer.png");
  }
  return 0;
}
