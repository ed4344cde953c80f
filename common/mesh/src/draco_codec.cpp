// Draco encoding and decoding of TriangleMesh (draco_codec.hpp).
#include "chihat/mesh/draco_codec.hpp"

#include <draco/compression/decode.h>
#include <draco/compression/encode.h>
#include <draco/mesh/mesh.h>

#include <algorithm>
#include <array>
#include <memory>
#include <vector>

namespace chihat {

Result<std::string> encode_draco(const TriangleMesh& mesh, const DracoOptions& options, DracoCounts* counts) {
  if (options.position_bits < 0 || options.position_bits > 30) {
    return make_error(ErrorCode::kInvalidArgument, "draco: position bits must be 0 (lossless) or 1..30, got " +
                                                       std::to_string(options.position_bits));
  }
  if (options.speed < 0 || options.speed > 10) {
    return make_error(ErrorCode::kInvalidArgument, "draco: speed must be 0..10, got " + std::to_string(options.speed));
  }
  if (mesh.triangles.empty()) return make_error(ErrorCode::kInvalidArgument, "draco: the mesh has no triangles");
  for (std::size_t t = 0; t < mesh.triangles.size(); ++t) {
    for (const std::uint32_t v : mesh.triangles[t]) {
      if (v >= mesh.vertices.size()) {
        return make_error(ErrorCode::kInvalidArgument, "draco: triangle " + std::to_string(t) + " uses vertex " +
                                                           std::to_string(v) + " of " +
                                                           std::to_string(mesh.vertices.size()));
      }
    }
  }
  // Draco quantizes float32 attributes only; a float64 attribute is stored bit for bit, which is
  // what "lossless" needs (a float32 attribute would round every coordinate first).
  const bool lossless = options.position_bits == 0;
  draco::Mesh out;
  out.set_num_points(static_cast<draco::PointIndex::ValueType>(mesh.vertices.size()));
  draco::GeometryAttribute position;
  position.Init(draco::GeometryAttribute::POSITION, nullptr, 3, lossless ? draco::DT_FLOAT64 : draco::DT_FLOAT32,
                false, lossless ? 3 * sizeof(double) : 3 * sizeof(float), 0);
  const int id = out.AddAttribute(position, true, static_cast<std::uint32_t>(mesh.vertices.size()));
  draco::PointAttribute* attribute = out.attribute(id);
  for (std::size_t v = 0; v < mesh.vertices.size(); ++v) {
    const Vec3& p = mesh.vertices[v];
    const draco::AttributeValueIndex index(static_cast<std::uint32_t>(v));
    if (lossless) {
      const std::array<double, 3> xyz{p.x, p.y, p.z};
      attribute->SetAttributeValue(index, xyz.data());
    } else {
      const std::array<float, 3> xyz{static_cast<float>(p.x), static_cast<float>(p.y), static_cast<float>(p.z)};
      attribute->SetAttributeValue(index, xyz.data());
    }
  }
  for (const Triangle& t : mesh.triangles) {
    out.AddFace({draco::PointIndex(t[0]), draco::PointIndex(t[1]), draco::PointIndex(t[2])});
  }
  draco::Encoder encoder;
  encoder.SetSpeedOptions(options.speed, options.speed);
  encoder.SetEncodingMethod(draco::MESH_EDGEBREAKER_ENCODING);
  if (counts) encoder.SetTrackEncodedProperties(true);  // what the decoder will see (DracoCounts)
  if (!lossless) encoder.SetAttributeQuantization(draco::GeometryAttribute::POSITION, options.position_bits);
  draco::EncoderBuffer buffer;
  const draco::Status status = encoder.EncodeMeshToBuffer(out, &buffer);
  if (!status.ok()) return make_error(ErrorCode::kInternal, std::string("draco: encoding failed: ") + status.error_msg());
  if (counts) *counts = {encoder.num_encoded_points(), encoder.num_encoded_faces()};
  return std::string(buffer.data(), buffer.size());
}

std::size_t shared_positions(const TriangleMesh& mesh) {
  std::vector<std::array<double, 3>> points;
  points.reserve(mesh.vertices.size());
  for (const Vec3& p : mesh.vertices) points.push_back({p.x, p.y, p.z});
  std::sort(points.begin(), points.end());
  return static_cast<std::size_t>(points.end() - std::unique(points.begin(), points.end()));
}

Result<TriangleMesh> decode_draco(std::span<const std::uint8_t> bytes, std::string_view name,
                                  const MeshLimits& limits) {
  const std::string where(name);
  if (bytes.size() > limits.max_file_bytes) {
    return make_error(ErrorCode::kLimit, where + ": " + std::to_string(bytes.size()) + " Draco bytes exceed the limit of " +
                                             std::to_string(limits.max_file_bytes));
  }
  draco::DecoderBuffer buffer;
  buffer.Init(reinterpret_cast<const char*>(bytes.data()), bytes.size());
  auto type = draco::Decoder::GetEncodedGeometryType(&buffer);
  if (!type.ok() || type.value() != draco::TRIANGULAR_MESH) {
    return make_error(ErrorCode::kParse, where + ": not a Draco triangle mesh" +
                                             (type.ok() ? std::string() : std::string(" (") + type.status().error_msg() + ")"));
  }
  draco::Decoder decoder;
  auto decoded = decoder.DecodeMeshFromBuffer(&buffer);
  if (!decoded.ok()) {
    return make_error(ErrorCode::kParse, where + ": Draco: " + decoded.status().error_msg());
  }
  const std::unique_ptr<draco::Mesh> in = std::move(decoded).value();
  if (in->num_points() > limits.max_vertices || in->num_faces() > limits.max_triangles) {
    return make_error(ErrorCode::kLimit, where + ": " + std::to_string(in->num_points()) + " vertices and " +
                                             std::to_string(in->num_faces()) + " triangles exceed the limits");
  }
  const draco::PointAttribute* position = in->GetNamedAttribute(draco::GeometryAttribute::POSITION);
  if (position == nullptr || position->num_components() != 3) {
    return make_error(ErrorCode::kParse, where + ": Draco mesh without 3-component positions");
  }
  // encode_draco writes float32 or float64 only; converting other types reads raw bytes as that
  // type (a bool of value 8 is undefined behaviour: fuzz_draco).
  if (position->data_type() != draco::DT_FLOAT32 && position->data_type() != draco::DT_FLOAT64) {
    return make_error(ErrorCode::kParse, where + ": Draco positions of data type " +
                                             std::to_string(static_cast<int>(position->data_type())) +
                                             ", expected float32 or float64");
  }
  TriangleMesh mesh;
  mesh.vertices.resize(in->num_points());
  for (std::uint32_t v = 0; v < in->num_points(); ++v) {
    std::array<double, 3> xyz{};
    if (!position->ConvertValue<double, 3>(position->mapped_index(draco::PointIndex(v)), xyz.data())) {
      return make_error(ErrorCode::kParse, where + ": Draco position " + std::to_string(v) + " unreadable");
    }
    mesh.vertices[v] = {xyz[0], xyz[1], xyz[2]};
  }
  mesh.triangles.resize(in->num_faces());
  for (std::uint32_t f = 0; f < in->num_faces(); ++f) {
    const draco::Mesh::Face& face = in->face(draco::FaceIndex(f));
    for (int c = 0; c < 3; ++c) {
      const std::uint32_t v = face[static_cast<std::size_t>(c)].value();
      if (v >= mesh.vertices.size()) {
        return make_error(ErrorCode::kParse, where + ": Draco triangle " + std::to_string(f) + " uses vertex " +
                                                 std::to_string(v) + " of " + std::to_string(mesh.vertices.size()));
      }
      mesh.triangles[f][static_cast<std::size_t>(c)] = v;
    }
  }
  return mesh;
}

}  // namespace chihat
