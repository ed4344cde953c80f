#include "core/catalog_record.hpp"

#include <cmath>
#include <cstring>
#include <span>

#include "chihat/base/byte_io.hpp"
#include "chihat/base/sha1.hpp"
#include "chihat/wire/model_id.hpp"
#include "core/catalog.hpp"

namespace chihat::server {

namespace {

constexpr std::string_view kMagic = "CHIHATCM";
constexpr std::uint32_t kKindModel = 1;
constexpr std::uint32_t kKindTombstone = 2;

void put_text(std::string& out, std::string_view text) {
  put_le(out, static_cast<std::uint16_t>(text.size()));
  out.append(text);
}

std::string with_header(std::uint32_t kind, const std::string& body) {
  std::string out;
  out.reserve(kCatalogRecordHeaderBytes + body.size());
  out.append(kMagic);
  put_le(out, kCatalogRecordVersion);
  put_le(out, kind);
  put_le(out, static_cast<std::uint64_t>(body.size()));
  const Sha1Digest digest = sha1(std::as_bytes(std::span(body.data(), body.size())));
  out.append(reinterpret_cast<const char*>(digest.data()), digest.size());
  out.append(body);
  return out;
}

// Bounds-checked reads over the body; every failure names the field.
struct Reader {
  std::string_view in;
  std::size_t at = 0;
  std::string problem;

  bool need(std::size_t n, const char* what) {
    if (in.size() - at >= n) return true;
    if (problem.empty()) problem = std::string("body ends inside ") + what;
    return false;
  }
  template <class T>
  bool read(T& out, const char* what) {
    if (!need(sizeof(T), what)) return false;
    out = load_le<T>(in.data() + at);
    at += sizeof(T);
    return true;
  }
  bool text(std::string& out, const char* what) {
    std::uint16_t n = 0;
    if (!read(n, what) || !need(n, what)) return false;
    out.assign(in.data() + at, n);
    at += n;
    return true;
  }
};

}  // namespace

std::string encode_catalog_record(const Model& model) {
  return encode_catalog_record(model.id, model.name, model.source.frame, *model.mesh);
}

std::string encode_catalog_record(std::string_view id, std::string_view name, const ModelFrame& frame,
                                  const TriangleMesh& mesh) {
  std::string body;
  body.reserve(64 + id.size() + name.size() + mesh.vertices.size() * 24 + mesh.triangles.size() * 12);
  put_text(body, id);
  put_text(body, name.substr(0, kCatalogRecordMaxName));
  put_le(body, frame.centre().x);
  put_le(body, frame.centre().y);
  put_le(body, frame.centre().z);
  put_le(body, frame.period());
  put_le(body, static_cast<std::uint64_t>(mesh.vertices.size()));
  put_le(body, static_cast<std::uint64_t>(mesh.triangles.size()));
  for (const Vec3& v : mesh.vertices) {
    put_le(body, v.x);
    put_le(body, v.y);
    put_le(body, v.z);
  }
  for (const Triangle& t : mesh.triangles) {
    for (std::uint32_t i : t) put_le(body, i);
  }
  return with_header(kKindModel, body);
}

std::string encode_catalog_tombstone(std::string_view id) {
  std::string body;
  put_text(body, id);
  return with_header(kKindTombstone, body);
}

Result<CatalogRecord> decode_catalog_record(std::string_view bytes, const MeshLimits& limits) {
  auto bad = [](std::string message) { return make_error(ErrorCode::kParse, "catalog record: " + std::move(message)); };
  if (bytes.size() > limits.max_file_bytes) {
    return make_error(ErrorCode::kLimit, "catalog record: " + std::to_string(bytes.size()) + " bytes, at most " +
                                             std::to_string(limits.max_file_bytes) + " allowed");
  }
  if (bytes.size() < kCatalogRecordHeaderBytes) {
    return bad(std::to_string(bytes.size()) + " bytes, shorter than the " + std::to_string(kCatalogRecordHeaderBytes) +
               "-byte header (torn)");
  }
  if (bytes.substr(0, kMagic.size()) != kMagic) return bad("bad magic (not a catalog record)");
  const std::uint32_t version = load_le<std::uint32_t>(bytes.data() + 8);
  if (version != kCatalogRecordVersion) {
    return bad("format version " + std::to_string(version) + ", this server reads " +
               std::to_string(kCatalogRecordVersion));
  }
  const std::uint32_t kind = load_le<std::uint32_t>(bytes.data() + 12);
  if (kind != kKindModel && kind != kKindTombstone) return bad("unknown kind " + std::to_string(kind));
  const std::uint64_t length = load_le<std::uint64_t>(bytes.data() + 16);
  if (length != bytes.size() - kCatalogRecordHeaderBytes) {
    return bad("header says " + std::to_string(length) + " body bytes, the record holds " +
               std::to_string(bytes.size() - kCatalogRecordHeaderBytes) + " (torn or extended)");
  }
  const std::string_view body = bytes.substr(kCatalogRecordHeaderBytes);
  const Sha1Digest digest = sha1(std::as_bytes(std::span(body.data(), body.size())));
  if (std::memcmp(digest.data(), bytes.data() + 24, digest.size()) != 0) return bad("checksum mismatch (damaged)");

  Reader r{body, 0, {}};
  CatalogRecord record;
  if (!r.text(record.id, "the id")) return bad(r.problem);
  if (!wire::is_valid_model_id(record.id)) return bad("invalid model id");
  record.deleted = kind == kKindTombstone;
  if (!record.deleted) {
    if (!r.text(record.name, "the name")) return bad(r.problem);
    if (record.name.size() > kCatalogRecordMaxName) return bad("name longer than 256 bytes");
    double c[4];
    for (double& v : c) {
      if (!r.read(v, "the frame")) return bad(r.problem);
    }
    auto frame = ModelFrame::from({c[0], c[1], c[2]}, c[3]);
    if (!frame || !std::isfinite(c[3])) return bad("invalid frame (centre not finite or period not positive)");
    record.frame = *frame;
    std::uint64_t vertices = 0, triangles = 0;
    if (!r.read(vertices, "the vertex count") || !r.read(triangles, "the triangle count")) return bad(r.problem);
    if (vertices > limits.max_vertices || triangles > limits.max_triangles) {
      return make_error(ErrorCode::kLimit, "catalog record: " + std::to_string(vertices) + " vertices, " +
                                               std::to_string(triangles) + " triangles exceed the limits");
    }
    // Exact size first (no allocation from a count the body cannot hold).
    if (body.size() - r.at != vertices * 24 + triangles * 12) {
      return bad("vertex and triangle counts disagree with the body length");
    }
    record.mesh.vertices.resize(static_cast<std::size_t>(vertices));
    for (Vec3& v : record.mesh.vertices) {
      r.read(v.x, "a vertex");
      r.read(v.y, "a vertex");
      r.read(v.z, "a vertex");
      if (!std::isfinite(v.x) || !std::isfinite(v.y) || !std::isfinite(v.z)) return bad("non-finite vertex");
    }
    record.mesh.triangles.resize(static_cast<std::size_t>(triangles));
    for (Triangle& t : record.mesh.triangles) {
      for (std::uint32_t& i : t) {
        r.read(i, "a triangle");
        if (i >= vertices) return bad("triangle index " + std::to_string(i) + " out of range");
      }
    }
  }
  if (r.at != body.size()) return bad("trailing bytes after the body");
  return record;
}

}  // namespace chihat::server
