#pragma once
// The final mesh of a stream (StreamRequest.final_mesh, FinalMesh; proto/README.md, "Final
// mesh") in core terms, both directions: what a request asks for, a Draco encoding as a FinalMesh
// message (the server's side) and a FinalMesh checked and decoded (the client's side).
// Units: positions in mesh units. Thread safety: pure functions.

#include <cstddef>
#include <cstdint>
#include <optional>
#include <string>
#include <string_view>

#include "chihat/base/result.hpp"
#include "chihat/mesh/mesh.hpp"
#include "chihat/mesh/mesh_io.hpp"
#include "chihat/v1/chihat.pb.h"

namespace chihat::wire {

// Position bits of a final mesh: 0 lossless (float64), else 1..kMaxFinalMeshPositionBits.
inline constexpr int kMaxFinalMeshPositionBits = 30;

// What a StreamRequest asks for: nullopt when no final mesh, else its position bits.
// kInvalidArgument for bits above kMaxFinalMeshPositionBits (named). O(1).
Result<std::optional<int>> final_mesh_request(const v1::StreamRequest& request);
// Sets the request's fields (nullopt: clears them). Bits are not checked here. O(1).
void set_final_mesh_request(std::optional<int> position_bits, v1::StreamRequest& request);

// A Draco encoding (encode_draco of the triangles sent) as a FinalMesh. O(bytes) copy.
struct EncodedFinalMesh {
  std::string draco;
  std::size_t vertices = 0;   // of the mesh as decoded (DracoCounts: may exceed the input's)
  std::size_t triangles = 0;
  int position_bits = 0;
};
void fill_final_mesh(const EncodedFinalMesh& mesh, std::string_view model_id, std::string_view selection_hash,
                     std::uint32_t stream_id, v1::FinalMesh& out);

// Decodes an untrusted FinalMesh: the bytes through decode_draco under `limits`, then its
// vertex and triangle counts must be the decoded mesh's and its position bits `expected_bits`.
// kParse or kLimit naming the field ("final mesh: triangle_count 12, decoded 10"). O(bytes).
Result<TriangleMesh> final_mesh_from_proto(const v1::FinalMesh& message, int expected_bits, const MeshLimits& limits);

}  // namespace chihat::wire
