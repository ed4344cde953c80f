#pragma once
// The catalog record: one written model (an upload or an edit's result: id, display name, frame,
// mesh) or the tombstone of a deleted id, as bytes. The one format of the catalog's writes, in
// a --data-dir file (catalog_store.hpp) and in Redis (server/store/).
//
// Layout (little-endian):
//   0  "CHIHATCM"                    8 bytes
//   8  u32 format version (1)
//  12  u32 kind: 1 model, 2 tombstone
//  16  u64 body length
//  24  SHA-1 of the body            20 bytes
//  44  body
// Model body: u16 id length, id; u16 name length, name; f64 frame centre x, y, z; f64 frame
// period; u64 V; u64 T; V × 3 f64 vertex coordinates; T × 3 u32 vertex indices.
// Tombstone body: u16 id length, id.
// decode refuses anything else: a short, long or torn file, a wrong magic, version, kind or
// checksum, counts that disagree with the length or exceed the limits, an invalid id, a name
// over 256 bytes, non-finite numbers, indices out of range — naming what is wrong.
// The frame is stored because an edit keeps its model's frame (bands stay keyed alike).
//
// Thread safety: pure functions. Complexity: O(V + T).

#include <cstdint>
#include <optional>
#include <string>
#include <string_view>

#include "chihat/base/result.hpp"
#include "chihat/exact/model_frame.hpp"
#include "chihat/mesh/mesh.hpp"
#include "chihat/mesh/mesh_io.hpp"

namespace chihat::server {

struct Model;

inline constexpr std::uint32_t kCatalogRecordVersion = 1;
inline constexpr std::size_t kCatalogRecordHeaderBytes = 44;
inline constexpr std::size_t kCatalogRecordMaxName = 256;

struct CatalogRecord {
  std::string id;
  bool deleted = false;  // a tombstone: the id is removed (also when --models has it)
  std::string name;      // the rest only when !deleted
  std::optional<ModelFrame> frame;
  TriangleMesh mesh;
};

std::string encode_catalog_record(const Model& model);
std::string encode_catalog_record(std::string_view id, std::string_view name, const ModelFrame& frame,
                                  const TriangleMesh& mesh);
std::string encode_catalog_tombstone(std::string_view id);
// kParse naming the problem; kLimit when the counts exceed `limits` (max_vertices,
// max_triangles, max_file_bytes for the whole record).
Result<CatalogRecord> decode_catalog_record(std::string_view bytes, const MeshLimits& limits);

}  // namespace chihat::server
