// libFuzzer harness for decode_draco (common/mesh/include/chihat/mesh/draco_codec.hpp) on
// untrusted bytes: what a client does with FinalMesh.draco. Seeds: the reference meshes encoded
// lossless and at 14 bits (chihat_fuzz_seeds). Properties: decoding either refuses with a message
// or returns a mesh within the limits whose triangles index its vertices; a decoded mesh with
// finite coordinates, distinct vertex positions and no degenerate triangle re-encodes losslessly and decodes to the same
// oriented triangles, coordinates bit for bit (encode_draco's promise).
#include <algorithm>
#include <cmath>
#include <cstddef>
#include <cstdint>
#include <span>
#include <string>

#include "chihat/mesh/draco_codec.hpp"
#include "fuzz_support.hpp"
#include "support/mesh_compare.hpp"

using namespace chihat;

namespace {

bool round_trip_applies(const TriangleMesh& mesh) {
  if (mesh.triangles.empty()) return false;
  for (const Vec3& p : mesh.vertices) {
    if (!std::isfinite(p.x) || !std::isfinite(p.y) || !std::isfinite(p.z)) return false;
  }
  if (shared_positions(mesh) > 0) return false;  // encode_draco's precondition for lossless
  return std::none_of(mesh.triangles.begin(), mesh.triangles.end(),
                      [](const Triangle& t) { return t[0] == t[1] || t[1] == t[2] || t[0] == t[2]; });
}

}  // namespace

extern "C" int LLVMFuzzerTestOneInput(const std::uint8_t* data, std::size_t size) {
  MeshLimits limits;
  limits.max_vertices = 1 << 16;
  limits.max_triangles = 1 << 16;
  limits.max_file_bytes = 1 << 20;
  auto mesh = decode_draco(std::span(data, size), "fuzz", limits);
  if (!mesh) {
    fuzz::require(!mesh.error().message.empty(), "decode_draco: an error without a message");
    return 0;
  }
  fuzz::require(mesh->vertices.size() <= limits.max_vertices && mesh->triangles.size() <= limits.max_triangles,
                "decode_draco: a mesh over the limits");
  for (const Triangle& t : mesh->triangles) {
    for (const std::uint32_t v : t) fuzz::require(v < mesh->vertices.size(), "decode_draco: index out of range");
  }
  if (!round_trip_applies(*mesh)) return 0;
  auto bytes = encode_draco(*mesh);
  if (!bytes) return 0;  // Draco may refuse a connectivity it cannot encode; that is an error, not a loss
  auto again = decode_draco(std::span(reinterpret_cast<const std::uint8_t*>(bytes->data()), bytes->size()), "again");
  fuzz::require(again.ok(), "decode_draco refuses encode_draco's bytes: " + (again ? "" : again.error().message));
  fuzz::require(test::canonical_faces(*again) == test::canonical_faces(*mesh), "lossless round trip changed the triangles");
  return 0;
}
