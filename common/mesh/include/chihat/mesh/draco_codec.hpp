#pragma once
// Draco mesh compression (Google's libdraco, Debian's libdraco-dev 1.5.5) of a TriangleMesh:
// the exact last level of a progressive stream and the comparison of docs/PERFORMANCE.md.
//
// Positions are either lossless (position_bits = 0: float64 attribute, every coordinate bit kept;
// the decoded mesh has the same vertex coordinates and the same oriented triangles, with vertices
// and triangles in Draco's own order) or quantized to `position_bits` bits per coordinate over the
// mesh's bounding box (float32 attribute; error ≤ box extent / 2^bits per coordinate). Connectivity
// is Edgebreaker, which keeps each triangle's orientation. Lossless holds for meshes whose vertices
// have distinct positions: Draco builds the connectivity from positions, and vertices at one point
// change the triangles around them (found by fuzz_draco; count them with shared_positions).
// Units: those of the mesh. Ownership: results are owned by the caller. Thread safety: free
// functions without shared state. Complexity: O(V + T) both ways.

#include <cstddef>
#include <cstdint>
#include <span>
#include <string>

#include "chihat/base/result.hpp"
#include "chihat/mesh/mesh.hpp"
#include "chihat/mesh/mesh_io.hpp"

namespace chihat {

struct DracoOptions {
  int position_bits = 0;  // 0: lossless float64; 1..30: quantized float32
  int speed = 5;          // Draco's encoding/decoding speed 0 (smallest) .. 10 (fastest)
};

// What an encoding decodes to, as the encoder counted it: Edgebreaker splits a vertex where the
// surface is not a disc around it (the boundary corners of an open selection, non-manifold
// points), so the decoded mesh may have more vertices than the input; triangles are all kept.
struct DracoCounts {
  std::size_t vertices = 0;
  std::size_t triangles = 0;
};

// kInvalidArgument for bits or speed out of range, an empty mesh or indices out of range.
// `counts`, when given, receives the decoded mesh's counts.
Result<std::string> encode_draco(const TriangleMesh& mesh, const DracoOptions& options = {},
                                 DracoCounts* counts = nullptr);

// Vertices whose position equals an earlier vertex's (bit for bit): 0 is the precondition of a
// lossless round trip above. O(V log V).
std::size_t shared_positions(const TriangleMesh& mesh);

// Decodes bytes that claim to be a Draco mesh; kParse naming `name` for anything else, for
// counts over `limits` and for indices out of range. The bytes are untrusted.
Result<TriangleMesh> decode_draco(std::span<const std::uint8_t> bytes, std::string_view name,
                                  const MeshLimits& limits = {});

}  // namespace chihat
