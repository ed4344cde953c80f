// libFuzzer harness for the catalog record decoder (server/core/catalog_record.hpp): the files of
// --data-dir and the catalog blobs of Redis, read at start and from other replicas. Properties: a
// record is refused with kParse or kLimit and a message, or decodes to a record whose encoding is
// exactly the input (one encoding per record, so nothing is silently dropped or altered), with
// every triangle index in range and every coordinate finite.
#include <cmath>
#include <cstddef>
#include <cstdint>
#include <string>
#include <string_view>

#include "core/catalog_record.hpp"
#include "fuzz_support.hpp"

using namespace chihat;

extern "C" int LLVMFuzzerTestOneInput(const std::uint8_t* data, std::size_t size) {
  const std::string_view bytes(reinterpret_cast<const char*>(data), size);
  MeshLimits limits;
  limits.max_vertices = 1 << 16;
  limits.max_triangles = 1 << 16;
  limits.max_file_bytes = 4 << 20;
  auto record = server::decode_catalog_record(bytes, limits);
  if (!record) {
    fuzz::require(record.error().code == ErrorCode::kParse || record.error().code == ErrorCode::kLimit,
                  "unexpected error code: " + record.error().message);
    fuzz::require(!record.error().message.empty(), "empty error message");
    return 0;
  }
  if (record->deleted) {
    fuzz::require(server::encode_catalog_tombstone(record->id) == bytes, "a tombstone re-encodes differently");
    return 0;
  }
  fuzz::require(record->frame.has_value(), "a model record without a frame");
  for (const auto& t : record->mesh.triangles) {
    for (std::uint32_t i : t) fuzz::require(i < record->mesh.vertices.size(), "index out of range");
  }
  for (const auto& v : record->mesh.vertices) {
    fuzz::require(std::isfinite(v.x) && std::isfinite(v.y) && std::isfinite(v.z), "non-finite vertex");
  }
  fuzz::require(server::encode_catalog_record(record->id, record->name, *record->frame, record->mesh) == bytes,
                "a model record re-encodes differently");
  return 0;
}
