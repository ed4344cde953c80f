// libFuzzer harness for one mesh reader: parse_mesh with the format fixed at compile time
// (CHIHAT_FUZZ_FORMAT), then make_solid, as upload and load_solid do. Properties checked beyond
// "no crash, no sanitizer report": a parsed mesh only holds in-range indices and fits the
// limits; a valid solid has finite vertices and a positive finite volume; and a solid written as
// double PLY reads back bit-identical (the reader/writer pair loses nothing); the solid check
// (solid_check.hpp) gives the same verdict twice, naming the input.
#include <cmath>
#include <cstddef>
#include <cstdint>
#include <string>
#include <string_view>

#include "chihat/mesh/mesh_check.hpp"
#include "chihat/mesh/mesh_io.hpp"
#include "chihat/mesh/solid_check.hpp"
#include "fuzz_support.hpp"

using namespace chihat;

extern "C" int LLVMFuzzerTestOneInput(const std::uint8_t* data, std::size_t size) {
  const std::string_view bytes(reinterpret_cast<const char*>(data), size);
  MeshLimits limits;  // the defaults: a header bomb must be refused, not allocated
  auto mesh = parse_mesh(bytes, MeshFormat::CHIHAT_FUZZ_FORMAT, "fuzz", limits);
  if (!mesh) {
    fuzz::require(!mesh.error().message.empty(), "empty error message");
    return 0;
  }
  fuzz::require(mesh->vertices.size() <= limits.max_vertices && mesh->triangles.size() <= limits.max_triangles,
                "parsed mesh above MeshLimits");
  for (const Triangle& t : mesh->triangles) {
    for (std::uint32_t i : t) fuzz::require(i < mesh->vertices.size(), "triangle index out of range after parse");
  }
  auto solid = make_solid(std::move(*mesh), "fuzz");
  if (!solid) {
    fuzz::require(solid.error().message.rfind("fuzz", 0) == 0, "make_solid error does not name the input: " +
                                                                   solid.error().message);
    return 0;
  }
  for (const Vec3& v : solid->mesh.vertices) {
    fuzz::require(std::isfinite(v.x) && std::isfinite(v.y) && std::isfinite(v.z), "non-finite vertex in a solid");
  }
  fuzz::require(std::isfinite(solid->report.volume) && solid->report.volume > 0, "solid without positive volume");
  // The solid check (as uploads and `chihat info` run it): its verdict names the input and does
  // not depend on how its parallel loop was scheduled.
  const SolidCheck first = check_solid(solid->mesh), second = check_solid(solid->mesh);
  fuzz::require(first.problems == second.problems && first.crossing_pairs == second.crossing_pairs,
                "check_solid differs between two runs");
  fuzz::require(first.shells >= 1, "a solid without a shell");
  auto once = require_solid(solid->mesh, "fuzz");
  fuzz::require(once.ok() == first.ok(), "require_solid disagrees with check_solid");
  if (!once) {
    fuzz::require(once.error().message.rfind("fuzz: not a solid: ", 0) == 0,
                  "solid check error does not name the input: " + once.error().message);
  }
  auto encoded = encode_mesh(solid->mesh, MeshFormat::kPly);
  fuzz::require(encoded.ok(), "encode_mesh failed on a valid solid");
  auto again = parse_mesh(*encoded, MeshFormat::kPly, "fuzz-roundtrip", limits);
  fuzz::require(again.ok(), "PLY written by encode_mesh does not read back: " + (again ? "" : again.error().message));
  fuzz::require(again->triangles == solid->mesh.triangles, "PLY round trip changed the triangles");
  fuzz::require(again->vertices.size() == solid->mesh.vertices.size(), "PLY round trip changed the vertex count");
  for (std::size_t i = 0; i < again->vertices.size(); ++i) {
    const Vec3 a = again->vertices[i], b = solid->mesh.vertices[i];
    fuzz::require(a.x == b.x && a.y == b.y && a.z == b.z, "PLY round trip changed vertex " + std::to_string(i));
  }
  return 0;
}
