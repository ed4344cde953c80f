// chihat-view: GLFW + OpenGL 3.3 core + Dear ImGui viewer of progressive levels of detail
// (docs/viewer.md). This file turns the command line into Options; the App (app.hpp) does the
// rest.

#include <CLI/CLI.hpp>

#include <exception>
#include <string>
#include <utility>

#include "app.hpp"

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
  app.add_option("--encoding", o.encoding, "quantized16 (default: float32's levels at half the bytes), float32 or float64");
  app.add_option("--selection", o.selection, "initial selection (all, box:..., frustum:..., see docs/server.md)");
  app.add_option("--original", o.original_file, "original mesh for the overlay (--mesh: the mesh itself)");
  app.add_flag("--overlay", o.overlay, "start with the original mesh overlay shown");
  app.add_option("--window", o.window, "reconstruction window: lanczos (default), gaussian, none");
  app.add_option("--screenshot", o.screenshot, "render offscreen, write this PNG and exit");
  std::string at_band;
  app.add_option("--at-band", at_band, "screenshot at this band, or 'final': the final mesh (default: the last band requested)");
  app.add_flag("!--no-final-mesh", o.final_mesh,
               "do not ask for the exact mesh after the last band (default: asked for and shown as the last level)");
  app.add_option("--final-mesh-bits", o.final_mesh_bits, "position bits of the final mesh: 0 lossless (default), 1..30")
      ->check(CLI::Range(0, 30));
  app.add_option("--size", o.size, "window / screenshot size WxH (default 960x720)");
  app.add_option("--timeout", o.timeout, "screenshot: give up after S seconds (default 60)");
  app.add_flag("--panel", o.panel, "screenshot: draw the panel too");
  app.add_option("--yaw", o.yaw, "initial camera yaw, degrees");
  app.add_option("--pitch", o.pitch, "initial camera pitch, degrees");
  app.add_option("--zoom", o.zoom, "initial camera distance factor (< 1: closer; default 1 frames the model)");
  app.add_option("--view-mode", o.view_mode, "view-dependent stream: whole (default), frustum (the view) or box");
  app.add_option("--box", o.box, "the box of --view-mode box as fractions of the bounding box: x0,y0,z0,x1,y1,z1");
  app.add_flag("--no-simplify", o.no_simplify, "show each level's isosurface as extracted (no simplification)");
  app.add_option("--max-triangles", o.max_triangles, "simplify each level further, to at most N triangles (0: no cap)");
  app.add_option("--tolerance", o.tolerance,
                 "error of the server's full-spectrum bands, relative to V/L^3 (0: the server's own, 1e-12; up to "
                 "1e-4: faster cold bands; float32 shows ~6e-8)")
      ->check(CLI::Range(0.0, 1e-4));
  app.add_option("--tour", o.tour,
                 "orbit by itself for S seconds (turn 0.6 s, hold 2.4 s), drawing continuously, then print the "
                 "frame times and each stream's time to its first level and exit (with --view-mode frustum: "
                 "a new stream per view)");
  try {
    app.parse(argc, argv);
  } catch (const CLI::ParseError& e) {
    return app.exit(e);
  }
  if (at_band == "final") {
    o.at_final = true;
    if (!o.final_mesh) return chihat::viewer::fail("--at-band final needs the final mesh (not --no-final-mesh)", 2);
  } else if (!at_band.empty()) {
    std::size_t used = 0;
    try {
      o.at_band = std::stoi(at_band, &used);
    } catch (const std::exception&) {
      used = 0;
    }
    if (used != at_band.size() || o.at_band < 0) {
      return chihat::viewer::fail("--at-band: '" + at_band + "' is neither a band (0, 1, ...) nor 'final'", 2);
    }
  }
  if (!(o.timeout > 0) || o.timeout > 86400) return chihat::viewer::fail("--timeout must be in (0, 86400] s", 2);
  return chihat::viewer::App(std::move(o)).run();
}
