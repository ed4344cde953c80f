#pragma once
// Content hash of a mesh: SHA-1 (base/sha1.hpp) of its exact bytes, as 40 lower-case hex digits.
// Used in cache keys and model ids; not for security decisions.
//
// Thread safety: pure function. Complexity: O(V + T).

#include <string>

#include "chihat/base/sha1.hpp"
#include "chihat/mesh/mesh.hpp"

namespace chihat {

// SHA-1 of the mesh's exact content, 40 hex digits. The hashed byte string is, all integers
// and doubles little-endian regardless of the host:
//   "chihat-mesh-1\n", u64 vertex count, u64 triangle count,
//   per vertex x, y, z as IEEE-754 binary64 bit patterns,
//   per triangle its three u32 indices.
// Equal meshes (same vertices bit for bit, same triangles in the same order) hash equally;
// any change of a coordinate bit, an index or the order changes the hash. O(V + T).
std::string content_hash(const TriangleMesh& mesh);

}  // namespace chihat
