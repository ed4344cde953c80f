#pragma once
// Private to common/mesh: the per-format readers and writers that mesh_io.cpp dispatches to, and
// the content tests its format sniffing uses. Each format lives in its own file of io/:
// obj.cpp, off.cpp, ply.cpp (+ ply_header.cpp), stl.cpp. Readers take untrusted bytes and report
// errors through the Context (messages "name: ..."); all are O(input size).

#include <span>
#include <string>
#include <string_view>

#include "chihat/base/result.hpp"
#include "chihat/mesh/mesh.hpp"
#include "reader_support.hpp"

namespace chihat::mesh_io_detail {

Result<TriangleMesh> parse_obj(std::string_view bytes, const Context& ctx);
Result<TriangleMesh> parse_off(std::string_view bytes, const Context& ctx);
Result<TriangleMesh> parse_ply(std::string_view bytes, const Context& ctx);
// Binary or ASCII, told apart by the size rule and the "solid" keyword.
Result<TriangleMesh> parse_stl(std::string_view bytes, const Context& ctx);

// OFF, COFF, NOFF, STOFF, ... (also the 4D and n-dimensional variants, which parse_off refuses).
bool is_off_keyword(std::string_view token);
// 84 + 50 * (the u32 triangle count at byte 80) == the size.
bool is_binary_stl_size(std::string_view bytes);
// Starts with "solid" (any case) as a whole word after optional whitespace.
bool starts_with_solid(std::string_view bytes);

// Binary little-endian PLY, double or float coordinates, uchar/uint face lists.
std::string ply_bytes(const TriangleMesh& mesh, bool as_float, std::span<const Vec3> normals = {});
// "v x y z" with 17 significant digits, "f a b c" 1-based.
std::string obj_bytes(const TriangleMesh& mesh, std::span<const Vec3> normals = {});

}  // namespace chihat::mesh_io_detail
