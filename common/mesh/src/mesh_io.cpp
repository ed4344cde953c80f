// The public entry points of mesh_io.hpp: format from the extension or the content, file
// reading with its size checks, and dispatch to the per-format readers and writers of io/.
#include "chihat/mesh/mesh_io.hpp"

#include <algorithm>
#include <cerrno>
#include <cstdint>
#include <fstream>
#include <string>
#include <system_error>

#include "chihat/base/atomic_file.hpp"
#include "io/formats.hpp"
#include "io/reader_support.hpp"

namespace chihat {

using mesh_io_detail::Context;
using mesh_io_detail::str;

namespace {

MeshFormat sniff(std::string_view bytes) {
  if (bytes.starts_with("ply\n") || bytes.starts_with("ply\r\n")) return MeshFormat::kPly;
  {
    mesh_io_detail::TextCursor cursor(bytes.substr(0, 4096), 1, true);
    std::string_view token;
    if (cursor.next(token) && mesh_io_detail::is_off_keyword(token)) return MeshFormat::kOff;
  }
  if (mesh_io_detail::is_binary_stl_size(bytes) || mesh_io_detail::starts_with_solid(bytes)) return MeshFormat::kStl;
  // OBJ is the fallback for text; binary bytes are nothing we know.
  const std::string_view head = bytes.substr(0, 4096);
  const bool binary = std::any_of(head.begin(), head.end(), [](char c) {
    const auto u = static_cast<unsigned char>(c);
    return u < 0x20 && !mesh_io_detail::is_space(c);
  });
  return binary ? MeshFormat::kUnknown : MeshFormat::kObj;
}

std::string errno_text(int error_number) { return std::generic_category().message(error_number); }

}  // namespace

MeshFormat format_from_extension(const std::filesystem::path& path) {
  std::string extension = path.extension().string();
  for (char& c : extension) {
    if (c >= 'A' && c <= 'Z') c = static_cast<char>(c + 32);
  }
  if (extension == ".obj") return MeshFormat::kObj;
  if (extension == ".off") return MeshFormat::kOff;
  if (extension == ".ply") return MeshFormat::kPly;
  if (extension == ".stl") return MeshFormat::kStl;
  return MeshFormat::kUnknown;
}

const char* to_string(MeshFormat format) noexcept {
  switch (format) {
    case MeshFormat::kUnknown: return "unknown";
    case MeshFormat::kObj: return "obj";
    case MeshFormat::kOff: return "off";
    case MeshFormat::kPly: return "ply";
    case MeshFormat::kStl: return "stl";
  }
  return "unknown";
}

Result<TriangleMesh> parse_mesh(std::string_view bytes, MeshFormat format, std::string_view name,
                                const MeshLimits& limits) {
  const Context ctx{name, limits};
  if (bytes.size() > limits.max_file_bytes) {
    return ctx.limit("input is " + str(std::uint64_t{bytes.size()}) + " bytes, more than the limit of " +
                     str(std::uint64_t{limits.max_file_bytes}));
  }
  if (bytes.empty()) return ctx.parse("empty input");
  const bool sniffed = format == MeshFormat::kUnknown;
  if (sniffed) {
    format = sniff(bytes);
    if (format == MeshFormat::kUnknown) {
      return ctx.parse("unrecognised mesh format: binary data that is not PLY, OFF or binary STL");
    }
  }
  Result<TriangleMesh> result = [&]() -> Result<TriangleMesh> {
    switch (format) {
      case MeshFormat::kObj: return mesh_io_detail::parse_obj(bytes, ctx);
      case MeshFormat::kOff: return mesh_io_detail::parse_off(bytes, ctx);
      case MeshFormat::kPly: return mesh_io_detail::parse_ply(bytes, ctx);
      case MeshFormat::kStl: return mesh_io_detail::parse_stl(bytes, ctx);
      case MeshFormat::kUnknown: break;
    }
    return ctx.parse("unrecognised mesh format");
  }();
  if (!result.ok() && sniffed && result.error().code == ErrorCode::kParse) {
    // Say which reader was guessed, since the message is phrased in that format's terms.
    return make_error(ErrorCode::kParse, result.error().message + " (format detected from content: " +
                                             to_string(format) + ")");
  }
  return result;
}

Result<TriangleMesh> read_mesh(const std::filesystem::path& path, const MeshLimits& limits) {
  const std::string name = path.string();
  std::error_code ec;
  const auto status = std::filesystem::status(path, ec);
  if (ec || !std::filesystem::exists(status)) {
    return make_error(ErrorCode::kIo, name + ": cannot open: " + (ec ? ec.message() : "no such file"));
  }
  if (!std::filesystem::is_regular_file(status)) return make_error(ErrorCode::kIo, name + ": not a regular file");
  const std::uintmax_t size = std::filesystem::file_size(path, ec);
  if (ec) return make_error(ErrorCode::kIo, name + ": cannot read the size: " + ec.message());
  if (size > limits.max_file_bytes) {
    return make_error(ErrorCode::kLimit, name + ": file is " + std::to_string(size) +
                                             " bytes, more than the limit of " + std::to_string(limits.max_file_bytes));
  }
  std::ifstream in(path, std::ios::binary);
  if (!in) return make_error(ErrorCode::kIo, name + ": cannot open: " + errno_text(errno));
  std::string bytes(static_cast<std::size_t>(size), '\0');
  in.read(bytes.data(), static_cast<std::streamsize>(size));
  if (static_cast<std::uintmax_t>(in.gcount()) != size) {
    return make_error(ErrorCode::kIo, name + ": read " + std::to_string(in.gcount()) + " of " +
                                          std::to_string(size) + " bytes");
  }
  // A file that grew since the size was taken would be read partially; refuse rather than guess.
  if (in.peek() != std::char_traits<char>::eof()) {
    return make_error(ErrorCode::kIo, name + ": file changed while it was read");
  }
  return parse_mesh(bytes, format_from_extension(path), name, limits);
}

Result<std::string> encode_mesh(const TriangleMesh& mesh, MeshFormat format, bool as_float) {
  if (format == MeshFormat::kPly) return mesh_io_detail::ply_bytes(mesh, as_float);
  if (format == MeshFormat::kObj) return mesh_io_detail::obj_bytes(mesh);
  return make_error(ErrorCode::kInvalidArgument,
                    std::string("cannot encode a mesh as ") + to_string(format) + " (use ply or obj)");
}

Result<bool> write_mesh(const TriangleMesh& mesh, const std::filesystem::path& path, bool as_float) {
  return write_mesh(mesh, {}, path, as_float);
}

Result<bool> write_mesh(const TriangleMesh& mesh, std::span<const Vec3> normals, const std::filesystem::path& path,
                        bool as_float) {
  if (!normals.empty() && normals.size() != mesh.vertices.size()) {
    return make_error(ErrorCode::kInvalidArgument, path.string() + ": " + std::to_string(normals.size()) +
                                                       " normals for " + std::to_string(mesh.vertices.size()) +
                                                       " vertices");
  }
  const MeshFormat format = format_from_extension(path);
  if (format == MeshFormat::kPly) {
    return write_file_atomically(path, mesh_io_detail::ply_bytes(mesh, as_float, normals));
  }
  if (format == MeshFormat::kObj) return write_file_atomically(path, mesh_io_detail::obj_bytes(mesh, normals));
  return make_error(ErrorCode::kInvalidArgument,
                    path.string() + ": unsupported output format (use .ply or .obj)");
}

}  // namespace chihat
