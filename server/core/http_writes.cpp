// The writing endpoints of /v1/models/{id}: PUT uploads a mesh, PATCH edits one (cached bands
// updated incrementally), DELETE removes it. The router has checked the bearer token.

#include <algorithm>
#include <cctype>
#include <cmath>
#include <memory>
#include <optional>
#include <vector>

#include "chihat/mesh/mesh_check.hpp"
#include "chihat/mesh/mesh_io.hpp"
#include "chihat/mesh/solid_check.hpp"
#include "chihat/store/model_edit.hpp"
#include "core/http_endpoints.hpp"
#include "core/http_response.hpp"

namespace chihat::server::api {

namespace {

// mesh_format= of an upload (absent: from the file's content).
Result<MeshFormat> upload_mesh_format(const Target& target) {
  const std::string* name = query_value(target, "mesh_format");
  if (!name) return MeshFormat::kUnknown;
  for (MeshFormat f : {MeshFormat::kObj, MeshFormat::kOff, MeshFormat::kPly, MeshFormat::kStl}) {
    std::string lower = to_string(f);
    std::transform(lower.begin(), lower.end(), lower.begin(), [](unsigned char c) { return std::tolower(c); });
    if (*name == lower) return f;
  }
  return make_error(ErrorCode::kInvalidArgument, "mesh_format must be obj, off, ply or stl");
}

MeshLimits upload_limits(const ServerLimits& limits) {
  MeshLimits m;
  m.max_triangles = limits.max_triangles_per_model;
  // A closed mesh has about half as many vertices as triangles; three per triangle bounds any
  // file that could still be valid.
  m.max_vertices = 3 * limits.max_triangles_per_model;
  m.max_file_bytes = limits.max_upload_bytes;
  return m;
}

// The JSON form of a MeshEdit (docs/server.md). Unknown keys are errors, so a misspelt field
// cannot silently turn an edit into a no-op.
Result<MeshEdit> parse_edit(std::string_view body) {
  const json doc = json::parse(body, nullptr, /*allow_exceptions=*/false);
  auto bad = [](std::string message) { return make_error(ErrorCode::kInvalidArgument, "edit: " + std::move(message)); };
  if (doc.is_discarded()) return make_error(ErrorCode::kParse, "edit: body is not valid JSON");
  if (!doc.is_object()) return bad("body must be a JSON object");
  auto index = [](const json& v, std::uint32_t& out) {
    if (!v.is_number_unsigned() || v.get<std::uint64_t>() > UINT32_MAX) return false;
    out = static_cast<std::uint32_t>(v.get<std::uint64_t>());
    return true;
  };
  auto point = [](const json& v, Vec3& out) {
    if (!v.is_array() || v.size() != 3) return false;
    for (const auto& c : v) {
      if (!c.is_number() || !std::isfinite(c.get<double>())) return false;
    }
    out = {v[0].get<double>(), v[1].get<double>(), v[2].get<double>()};
    return true;
  };
  MeshEdit edit;
  for (const auto& [key, value] : doc.items()) {
    if (!value.is_array()) return bad(key + " must be an array");
    if (key == "removed_triangles") {
      for (const auto& v : value) {
        std::uint32_t i = 0;
        if (!index(v, i)) return bad("removed_triangles holds a value that is not a triangle index");
        edit.removed_triangles.push_back(i);
      }
    } else if (key == "added_vertices") {
      for (const auto& v : value) {
        Vec3 p;
        if (!point(v, p)) return bad("added_vertices entries must be [x, y, z] finite numbers");
        edit.added_vertices.push_back(p);
      }
    } else if (key == "added_triangles") {
      for (const auto& v : value) {
        Triangle t{};
        if (!v.is_array() || v.size() != 3 || !index(v[0], t[0]) || !index(v[1], t[1]) || !index(v[2], t[2])) {
          return bad("added_triangles entries must be [a, b, c] vertex indices");
        }
        edit.added_triangles.push_back(t);
      }
    } else if (key == "moved_vertices") {
      for (const auto& v : value) {
        VertexMove move;
        if (!v.is_object() || !v.contains("vertex") || !v.contains("position") || v.size() != 2 ||
            !index(v["vertex"], move.vertex) || !point(v["position"], move.position)) {
          return bad("moved_vertices entries must be {\"vertex\": i, \"position\": [x, y, z]}");
        }
        edit.moved_vertices.push_back(move);
      }
    } else {
      return bad("unknown field '" + key.substr(0, 32) + "'");
    }
  }
  return edit;
}

// The upload limits applied to the result of an edit: a PATCH may not make a model that no PUT
// could have uploaded — at most max_triangles_per_model triangles, the upload's vertex bound, and
// a size within max_upload_bytes in the most compact form an upload could take (binary PLY:
// float32 vertices, 12 bytes each; triangles as a count byte and three uint32, 13 bytes each).
// Checked on the counts an edit announces before it is applied (so no oversized mesh is built)
// and on the mesh it produced. O(1).
std::optional<Response> refuse_over_upload_limits(Service& service, const Request& request, std::size_t vertices,
                                                  std::size_t triangles) {
  const ServerLimits& limits = service.limits();
  const MeshLimits upload = upload_limits(limits);
  std::string problem;
  if (triangles > upload.max_triangles) {
    problem = "the edit leaves " + std::to_string(triangles) + " triangles, at most " +
              std::to_string(upload.max_triangles) + " allowed";
  } else if (vertices > upload.max_vertices) {
    problem = "the edit leaves " + std::to_string(vertices) + " vertices, at most " +
              std::to_string(upload.max_vertices) + " allowed";
  } else if (const std::size_t bytes = 12 * vertices + 13 * triangles; bytes > upload.max_file_bytes) {
    problem = "the edit leaves a mesh of " + std::to_string(bytes) + " bytes as binary PLY, above the upload limit of " +
              std::to_string(upload.max_file_bytes);
  } else {
    return std::nullopt;
  }
  return error_response(service, request, http::status::payload_too_large, error_code::kLimit, problem);
}

// The solid check (chihat/mesh/solid_check.hpp) of an upload's or an edit's result: 422 naming
// the problem (a duplicate shell, shells inside or through each other, a surface through
// itself), unless the client opted in with allow_overlaps=true — then accepted, with the problem
// among the response's warnings. O(T) expected.
std::optional<Response> refuse_non_solid(Service& service, const Request& request, const Target& target,
                                         const TriangleMesh& mesh, std::string_view id,
                                         std::vector<std::string>& warnings) {
  bool allow = false;
  if (const std::string* opt_in = query_value(target, "allow_overlaps")) {
    if (*opt_in != "true" && *opt_in != "false") {
      return error_response(service, request, http::status::bad_request, error_code::kInvalidArgument,
                            "allow_overlaps must be true or false");
    }
    allow = *opt_in == "true";
  }
  auto solid = require_solid(mesh, id);
  if (solid) return std::nullopt;
  if (!allow) {
    return error_response(service, request, http::status::unprocessable_entity, error_code::kInvalidMesh,
                          solid.error().message + "; the transform would integrate its winding number, not a solid "
                                                  "(allow_overlaps=true accepts it anyway)");
  }
  warnings.push_back(solid.error().message + " (accepted: allow_overlaps=true)");
  return std::nullopt;
}

// A write the catalog did not take: nothing was acknowledged, nothing changed.
Response write_refused(Service& service, const Request& request, const WriteResult& written) {
  switch (written.outcome) {
    case WriteOutcome::kNotFound:
      return error_response(service, request, http::status::not_found, error_code::kNotFound, written.message);
    case WriteOutcome::kConflict:
      return error_response(service, request, http::status::conflict, error_code::kConflict, written.message);
    case WriteOutcome::kDone:
    case WriteOutcome::kUnavailable:
      break;
  }
  Response r = error_response(service, request, http::status::service_unavailable, error_code::kStoreUnavailable,
                              written.message);
  r.set(http::field::retry_after, "1");
  return r;
}

// What an acknowledged write survives (docs/server.md, "Durability"): "memory" (a restart loses
// it), "disk" (--data-dir) or "redis" (--redis).
constexpr const char* kDurabilityHeader = "Chihat-Durability";

Response acknowledged(Service& service, const Request& request, http::status status, json body) {
  const char* durability = service.catalog().durability();
  if (!body.is_null()) body["durability"] = durability;
  Response r = body.is_null() ? empty_response(service, request, status) : json_response(service, request, status, body);
  r.set(kDurabilityHeader, durability);
  return r;
}

}  // namespace

Response put_model(Service& service, const Request& request, const Target& target, std::string_view id) {
  if (auto refused = refuse_unknown_parameters(service, request, target, {"mesh_format", "name", "allow_overlaps"})) {
    return std::move(*refused);
  }
  if (request.body().empty()) {
    return error_response(service, request, http::status::bad_request, error_code::kParse,
                          "empty body: PUT the mesh file (OBJ, OFF, PLY or STL) as the request body");
  }
  auto format = upload_mesh_format(target);
  if (!format) return from_error(service, request, format.error());
  auto mesh = parse_mesh(request.body(), *format, id, upload_limits(service.limits()));
  if (!mesh) return from_error(service, request, mesh.error());
  auto solid = make_solid(std::move(*mesh), id);
  if (!solid) return from_error(service, request, solid.error());
  if (solid->report.triangles > service.limits().max_triangles_per_model) {
    return error_response(service, request, http::status::payload_too_large, error_code::kLimit,
                          "mesh has " + std::to_string(solid->report.triangles) + " triangles, at most " +
                              std::to_string(service.limits().max_triangles_per_model) + " allowed");
  }
  const std::string* name = query_value(target, "name");
  std::vector<std::string> warnings = solid->report.warnings;
  if (auto refused = refuse_non_solid(service, request, target, solid->mesh, id, warnings)) return std::move(*refused);
  auto model = make_model(std::string(id), name ? name->substr(0, 256) : std::string(id), std::move(*solid),
                          service.cache(), service.limits().max_band);
  if (!model) return from_error(service, request, model.error());
  const ModelPtr replaced = service.catalog().find(id);
  const WriteResult written = service.catalog().write(*model);
  if (written.outcome != WriteOutcome::kDone) return write_refused(service, request, written);
  service.metrics().uploads.fetch_add(1);
  service.forget_engines_of(replaced);
  service.precompute(*model);
  json body = model_json(**model, service.limits().max_band);
  body["warnings"] = warnings;
  Response r = acknowledged(service, request, written.created ? http::status::created : http::status::ok, body);
  r.set(http::field::location, "/v1/models/" + std::string(id));
  return r;
}

Response patch_model(Service& service, const Request& request, const Target& target, const ModelPtr& model) {
  if (auto refused = refuse_unknown_parameters(service, request, target, {"allow_overlaps"})) return std::move(*refused);
  auto edit = parse_edit(request.body());
  if (!edit) return from_error(service, request, edit.error());
  const std::size_t new_triangles =
      model->stats.triangles + edit->added_triangles.size() -
      std::min(edit->removed_triangles.size(), model->stats.triangles);
  if (auto refused = refuse_over_upload_limits(service, request, model->stats.vertices + edit->added_vertices.size(),
                                               new_triangles)) {
    return std::move(*refused);
  }
  // Bands already computed are updated incrementally (O(changed triangles) each) and stored
  // under the new content; the rest are computed on demand as for any model.
  const int available = model->availability->available();
  std::shared_ptr<const TriangleMesh> edited;
  if (available > 0) {
    auto result = apply_edit_cached(service.cache(), model->source, *edit, available - 1);
    if (!result) return from_error(service, request, result.error());
    edited = std::move(result->mesh);
  } else {
    auto result = apply_edit(*model->mesh, *edit);
    if (!result) return from_error(service, request, result.error());
    edited = std::make_shared<const TriangleMesh>(std::move(*result));
  }
  if (auto refused = refuse_over_upload_limits(service, request, edited->vertices.size(), edited->triangles.size())) {
    return std::move(*refused);
  }
  std::vector<std::string> warnings;
  if (auto refused = refuse_non_solid(service, request, target, *edited, model->id, warnings)) return std::move(*refused);
  ModelStats stats;
  stats.triangles = edited->triangles.size();
  stats.vertices = edited->vertices.size();
  stats.volume = signed_volume(*edited);
  stats.bbox = bounding_box(*edited);
  // The frame is kept (so the old bands stay meaningful); a solid pushed out of its period cube
  // would overlap its periodic copies.
  const ModelFrame& frame = model->source.frame;
  const double half = frame.period() / 2;
  const Vec3 c = frame.centre();
  if (stats.bbox.min.x < c.x - half || stats.bbox.min.y < c.y - half || stats.bbox.min.z < c.z - half ||
      stats.bbox.max.x > c.x + half || stats.bbox.max.y > c.y + half || stats.bbox.max.z > c.z + half) {
    return error_response(service, request, http::status::unprocessable_entity, error_code::kInvalidMesh,
                          "the edit moves the solid outside its model frame; upload it again with PUT");
  }
  ModelPtr replacement =
      make_model(model->id, model->name, edited, stats, frame, service.cache(), service.limits().max_band);
  const WriteResult written = service.catalog().write_replacement(model, replacement);
  if (written.outcome != WriteOutcome::kDone) return write_refused(service, request, written);
  service.metrics().edits.fetch_add(1);
  service.forget_engines_of(model);
  service.precompute(replacement);
  json body = model_json(*replacement, service.limits().max_band);
  if (!warnings.empty()) body["warnings"] = warnings;
  return acknowledged(service, request, http::status::ok, std::move(body));
}

Response delete_model(Service& service, const Request& request, std::string_view id) {
  const ModelPtr deleted = service.catalog().find(id);
  const WriteResult written = service.catalog().write_erase(id);
  if (written.outcome != WriteOutcome::kDone) return write_refused(service, request, written);
  service.metrics().deletes.fetch_add(1);
  service.forget_engines_of(deleted);
  service.release_freed_memory();
  return acknowledged(service, request, http::status::no_content, json());
}

}  // namespace chihat::server::api
