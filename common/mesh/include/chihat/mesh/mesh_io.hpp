#pragma once
// Mesh input and output: OBJ, OFF, PLY (ASCII, binary little/big endian) and STL (ASCII,
// binary). Coordinates stay in double precision end to end (ASCII files carrying 17-digit
// doubles round-trip exactly; float32 files widen exactly). Polygons are fan-triangulated;
// coincident STL vertices (bit-identical coordinates) are merged.
//
// Readers are hand-written rather than OpenMesh's: OpenMesh 9's readers round every coordinate to
// float32 (measured: rotated-box.off x = -0.029739239966596331 reads as -0.029739240184426308),
// abort on header bombs (std::bad_alloc) and accept NaN coordinates. See docs/mesh-input.md.
//
// Every reader is safe on untrusted bytes: announced counts are checked against the input size
// and against MeshLimits before anything is allocated, truncation and garbage give a
// kParse error naming the file and the line or element index. Reading is O(file size).
// Where each format lives: common/mesh/src/io/obj.cpp, off.cpp, ply_header.cpp + ply.cpp,
// stl.cpp (shared scanner, limits and error builders in io/reader_support.hpp); src/mesh_io.cpp
// sniffs the format and dispatches.
// Thread safety: free functions without shared state.

#include <cstddef>
#include <filesystem>
#include <span>
#include <string>
#include <string_view>

#include "chihat/mesh/mesh.hpp"
#include "chihat/base/result.hpp"

namespace chihat {

enum class MeshFormat { kUnknown, kObj, kOff, kPly, kStl };

// Format from a file name's extension (case-insensitive): .obj .off .ply .stl.
MeshFormat format_from_extension(const std::filesystem::path& path);
const char* to_string(MeshFormat format) noexcept;

struct MeshLimits {
  std::size_t max_vertices = 50'000'000;
  std::size_t max_triangles = 100'000'000;
  std::size_t max_file_bytes = std::size_t{4} << 30;  // 4 GiB
};

// Parses a mesh held in memory. `name` is used in error messages only (a file name, an upload id).
// kUnknown format sniffs the content (PLY/OFF magic, binary-STL size rule, OBJ otherwise).
Result<TriangleMesh> parse_mesh(std::string_view bytes, MeshFormat format, std::string_view name,
                                const MeshLimits& limits = {});

// Reads a file; the format comes from the extension, or from the content when it is unknown.
Result<TriangleMesh> read_mesh(const std::filesystem::path& path, const MeshLimits& limits = {});

// Writes binary little-endian PLY with double coordinates (or float when `as_float`), or OBJ with
// %.17g coordinates, chosen by the extension (.ply / .obj). Atomic: writes a temporary file in the
// same directory and renames it. O(V + T).
Result<bool> write_mesh(const TriangleMesh& mesh, const std::filesystem::path& path,
                        bool as_float = false);
// The same with one normal per vertex (empty: none; another count is kInvalidArgument): PLY
// vertex properties nx ny nz after x y z (same type), OBJ `vn` lines and faces `f i//i ...`.
Result<bool> write_mesh(const TriangleMesh& mesh, std::span<const Vec3> normals, const std::filesystem::path& path,
                        bool as_float = false);

// The bytes write_mesh would write, for kPly or kObj (kInvalidArgument otherwise). O(V + T).
Result<std::string> encode_mesh(const TriangleMesh& mesh, MeshFormat format, bool as_float = false);

}  // namespace chihat
