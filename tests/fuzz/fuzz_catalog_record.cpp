// libFuzzer harness for the catalog record decoder (server/core/catalog_record.hpp): the files of
// --data-dir and the catalog blobs of Redis, read at start and from other replicas. Properties: a
// record is refused with kParse or kLimit and a message, or decodes to a record whose encoding is
// exactly the input (one encoding per record, so nothing is silently dropped or altered), with
// every triangle index in range and every coordinate finite. Each input is decoded as it is and
// once more with its header's length and SHA-1 made to fit its body, so that mutations reach the
// body's parser instead of stopping at the checksum.
#include <cmath>
#include <cstddef>
#include <cstdint>
#include <cstring>
#include <span>
#include <string>
#include <string_view>

#include "chihat/base/byte_io.hpp"
#include "chihat/base/sha1.hpp"
#include "core/catalog_record.hpp"
#include "fuzz_support.hpp"

using namespace chihat;

namespace {

void check(std::string_view bytes) {
  MeshLimits limits;
  limits.max_vertices = 1 << 16;
  limits.max_triangles = 1 << 16;
  limits.max_file_bytes = 4 << 20;
  auto record = server::decode_catalog_record(bytes, limits);
  if (!record) {
    fuzz::require(record.error().code == ErrorCode::kParse || record.error().code == ErrorCode::kLimit,
                  "unexpected error code: " + record.error().message);
    fuzz::require(!record.error().message.empty(), "empty error message");
    return;
  }
  if (record->deleted) {
    fuzz::require(server::encode_catalog_tombstone(record->id) == bytes, "a tombstone re-encodes differently");
    return;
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
}

}  // namespace

extern "C" int LLVMFuzzerTestOneInput(const std::uint8_t* data, std::size_t size) {
  const std::string_view bytes(reinterpret_cast<const char*>(data), size);
  check(bytes);
  if (size >= server::kCatalogRecordHeaderBytes) {
    std::string fitted(bytes);
    const std::string_view body = bytes.substr(server::kCatalogRecordHeaderBytes);
    store_le(fitted.data() + 16, static_cast<std::uint64_t>(body.size()));
    const Sha1Digest digest = sha1(std::as_bytes(std::span(body.data(), body.size())));
    std::memcpy(fitted.data() + 24, digest.data(), digest.size());
    check(fitted);
  }
  return 0;
}
