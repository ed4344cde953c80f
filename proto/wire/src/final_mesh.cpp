#include "chihat/wire/final_mesh.hpp"

#include <cmath>
#include <span>

#include "chihat/mesh/draco_codec.hpp"

namespace chihat::wire {

Result<std::optional<int>> final_mesh_request(const v1::StreamRequest& request) {
  if (!request.final_mesh()) return std::optional<int>();
  if (request.final_mesh_position_bits() > static_cast<std::uint32_t>(kMaxFinalMeshPositionBits)) {
    return make_error(ErrorCode::kInvalidArgument,
                      "final_mesh_position_bits " + std::to_string(request.final_mesh_position_bits()) +
                          ": 0 (lossless) or 1.." + std::to_string(kMaxFinalMeshPositionBits));
  }
  return std::optional<int>(static_cast<int>(request.final_mesh_position_bits()));
}

void set_final_mesh_request(std::optional<int> position_bits, v1::StreamRequest& request) {
  request.set_final_mesh(position_bits.has_value());
  request.set_final_mesh_position_bits(position_bits ? static_cast<std::uint32_t>(*position_bits) : 0);
}

void fill_final_mesh(const EncodedFinalMesh& mesh, std::string_view model_id, std::string_view selection_hash,
                     std::uint32_t stream_id, v1::FinalMesh& out) {
  out.set_stream_id(stream_id);
  out.set_model_id(std::string(model_id));
  out.set_selection_hash(std::string(selection_hash));
  out.set_position_bits(static_cast<std::uint32_t>(mesh.position_bits));
  out.set_draco(mesh.draco);
  out.set_vertex_count(mesh.vertices);
  out.set_triangle_count(mesh.triangles);
}

Result<TriangleMesh> final_mesh_from_proto(const v1::FinalMesh& message, int expected_bits, const MeshLimits& limits) {
  if (message.position_bits() != static_cast<std::uint32_t>(expected_bits)) {
    return make_error(ErrorCode::kParse, "final mesh: position_bits " + std::to_string(message.position_bits()) +
                                             ", requested " + std::to_string(expected_bits));
  }
  if (message.triangle_count() > limits.max_triangles || message.vertex_count() > limits.max_vertices) {
    return make_error(ErrorCode::kLimit, "final mesh: " + std::to_string(message.triangle_count()) + " triangles, " +
                                             std::to_string(message.vertex_count()) + " vertices, over the limits " +
                                             std::to_string(limits.max_triangles) + " and " +
                                             std::to_string(limits.max_vertices));
  }
  const std::string& bytes = message.draco();
  auto mesh = decode_draco(std::span(reinterpret_cast<const std::uint8_t*>(bytes.data()), bytes.size()), "final mesh",
                           limits);
  if (!mesh) return mesh.error();
  if (mesh->triangles.size() != message.triangle_count()) {
    return make_error(ErrorCode::kParse, "final mesh: triangle_count " + std::to_string(message.triangle_count()) +
                                             ", decoded " + std::to_string(mesh->triangles.size()));
  }
  if (mesh->vertices.size() != message.vertex_count()) {
    return make_error(ErrorCode::kParse, "final mesh: vertex_count " + std::to_string(message.vertex_count()) +
                                             ", decoded " + std::to_string(mesh->vertices.size()));
  }
  for (std::size_t v = 0; v < mesh->vertices.size(); ++v) {
    const Vec3& p = mesh->vertices[v];
    if (!std::isfinite(p.x) || !std::isfinite(p.y) || !std::isfinite(p.z)) {
      return make_error(ErrorCode::kParse, "final mesh: vertex " + std::to_string(v) + " is not finite");
    }
  }
  return mesh;
}

}  // namespace chihat::wire
