// meshoptimizer's simplifier, checked (simplify.hpp).
#include "chihat/recon/simplify.hpp"

#include <meshoptimizer.h>

#include <algorithm>
#include <chrono>
#include <cmath>
#include <cstdint>
#include <limits>
#include <string>
#include <vector>

#include "chihat/mesh/mesh_check.hpp"

namespace chihat {

namespace {

// The indices kept, as a mesh over the vertices they use (in their original order).
TriangleMesh compact(const TriangleMesh& mesh, const std::vector<unsigned>& indices) {
  constexpr std::uint32_t kUnused = std::numeric_limits<std::uint32_t>::max();
  std::vector<std::uint32_t> remap(mesh.vertices.size(), kUnused);
  for (const unsigned i : indices) remap[i] = 0;
  TriangleMesh out;
  for (std::size_t v = 0; v < remap.size(); ++v) {
    if (remap[v] == kUnused) continue;
    remap[v] = static_cast<std::uint32_t>(out.vertices.size());
    out.vertices.push_back(mesh.vertices[v]);
  }
  out.triangles.reserve(indices.size() / 3);
  for (std::size_t t = 0; t + 2 < indices.size(); t += 3) {
    out.triangles.push_back({remap[indices[t]], remap[indices[t + 1]], remap[indices[t + 2]]});
  }
  return out;
}

constexpr int kAttempts = 4;

struct Topology {
  std::size_t components = 0;
  long genus = 0;
};

// Components and genus of a closed, edge-manifold surface (an isosurface is one by construction):
// union-find over the triangles' vertices, χ = V − E + F with E = 3F/2. The same figures as
// make_solid's report, in O(T α) instead of its O(T log T) edge sort (which cost as much as
// the isosurface itself at band 32).
Topology closed_surface_topology(const TriangleMesh& mesh) {
  std::vector<std::uint32_t> parent(mesh.vertices.size());
  for (std::size_t v = 0; v < parent.size(); ++v) parent[v] = static_cast<std::uint32_t>(v);
  auto find = [&](std::uint32_t v) {
    while (parent[v] != v) v = parent[v] = parent[parent[v]];
    return v;
  };
  std::vector<bool> used(mesh.vertices.size());
  for (const Triangle& t : mesh.triangles) {
    for (const std::uint32_t v : t) used[v] = true;
    parent[find(t[1])] = find(t[0]);
    parent[find(t[2])] = find(t[0]);
  }
  long vertices = 0, roots = 0;
  for (std::size_t v = 0; v < parent.size(); ++v) {
    if (!used[v]) continue;
    ++vertices;
    roots += find(static_cast<std::uint32_t>(v)) == v;
  }
  const long faces = static_cast<long>(mesh.triangles.size());
  const long chi = vertices - faces / 2;  // V − 3F/2 + F
  return {static_cast<std::size_t>(roots), roots - chi / 2};
}

// The vertices of every edge that is not used exactly once in each direction (a closed,
// oriented, edge-manifold surface has none). O(T log T).
std::vector<std::uint32_t> edge_defects(const std::vector<unsigned>& indices) {
  std::vector<std::uint64_t> directed;
  directed.reserve(indices.size());
  for (std::size_t t = 0; t + 2 < indices.size(); t += 3) {
    for (int i = 0; i < 3; ++i) {
      const std::uint64_t a = indices[t + static_cast<std::size_t>(i)], b = indices[t + static_cast<std::size_t>((i + 1) % 3)];
      directed.push_back(a << 32 | b);
    }
  }
  std::sort(directed.begin(), directed.end());
  std::vector<std::uint32_t> out;
  for (std::size_t e = 0; e < directed.size(); ++e) {
    const std::uint64_t reverse = directed[e] << 32 | directed[e] >> 32;
    const bool repeated = (e > 0 && directed[e - 1] == directed[e]) ||
                          (e + 1 < directed.size() && directed[e + 1] == directed[e]);
    if (repeated || !std::binary_search(directed.begin(), directed.end(), reverse)) {
      out.push_back(static_cast<std::uint32_t>(directed[e] >> 32));
      out.push_back(static_cast<std::uint32_t>(directed[e] & 0xFFFFFFFFu));
    }
  }
  std::sort(out.begin(), out.end());
  out.erase(std::unique(out.begin(), out.end()), out.end());
  return out;
}

}  // namespace

Result<TriangleMesh> simplify_level(const TriangleMesh& mesh, double spacing, const SimplifyOptions& options,
                                    SimplifyStats* stats) {
  const auto start = std::chrono::steady_clock::now();
  if (!(spacing > 0) || !std::isfinite(spacing)) {
    return make_error(ErrorCode::kInvalidArgument, "simplify: the grid spacing must be positive and finite");
  }
  if (!(options.error > 0) || !std::isfinite(options.error)) {
    return make_error(ErrorCode::kInvalidArgument, "simplify: the error target must be positive and finite");
  }
  SimplifyStats local;
  SimplifyStats& s = stats ? *stats : local;
  s = SimplifyStats{};
  s.triangles_in = s.triangles_out = mesh.triangles.size();
  auto finish = [&](TriangleMesh result) {
    s.triangles_out = result.triangles.size();
    s.seconds = std::chrono::duration<double>(std::chrono::steady_clock::now() - start).count();
    return result;
  };
  if (mesh.triangles.empty()) return finish(mesh);
  const Topology before = closed_surface_topology(mesh);

  // meshoptimizer works in float: positions relative to the box centre keep their precision
  // for a model far from the origin.
  const Vec3 centre = bounding_box(mesh).centre();
  std::vector<float> positions(3 * mesh.vertices.size());
  for (std::size_t v = 0; v < mesh.vertices.size(); ++v) {
    const Vec3 p = mesh.vertices[v] - centre;
    positions[3 * v] = static_cast<float>(p.x);
    positions[3 * v + 1] = static_cast<float>(p.y);
    positions[3 * v + 2] = static_cast<float>(p.z);
  }
  std::vector<unsigned> indices(3 * mesh.triangles.size());
  for (std::size_t t = 0; t < mesh.triangles.size(); ++t) {
    for (int c = 0; c < 3; ++c) indices[3 * t + static_cast<std::size_t>(c)] = mesh.triangles[t][static_cast<std::size_t>(c)];
  }
  const double scale = meshopt_simplifyScale(positions.data(), mesh.vertices.size(), 3 * sizeof(float));
  if (!(scale > 0)) return finish(mesh);  // all vertices at one point: nothing to collapse

  std::vector<unsigned> out(indices.size());
  auto run = [&](const std::vector<unsigned>& in, std::size_t target_triangles, double relative_error,
                 unsigned flags) {
    float reached = 0;
    const std::size_t count = meshopt_simplify(out.data(), in.data(), in.size(), positions.data(),
                                               mesh.vertices.size(), 3 * sizeof(float), 3 * target_triangles,
                                               static_cast<float>(relative_error), flags, &reached);
    s.error = std::max(s.error, static_cast<double>(reached) * scale);
    return std::vector<unsigned>(out.begin(), out.begin() + static_cast<std::ptrdiff_t>(count));
  };
  // A result must be the same kind of solid as the input: make_solid accepts it (closed,
  // oriented, edge-manifold, positive volume) with nothing dropped, same components and genus.
  auto check = [&](const TriangleMesh& candidate) -> std::string {
    auto after = make_solid(candidate, "simplified level of detail");
    if (!after) return after.error().message;
    if (after->report.dropped_triangles > 0) return "degenerate triangles";
    if (after->report.components != before.components || after->report.genus != before.genus) {
      return "topology changed (" + std::to_string(after->report.components) + " components, genus " +
             std::to_string(after->report.genus) + "; before " + std::to_string(before.components) + ", genus " +
             std::to_string(before.genus) + ")";
    }
    return {};
  };
  // meshoptimizer does not check the link condition: where two sheets of the surface come within
  // a collapse of each other it can make an edge of four triangles. Such places are frozen —
  // the isosurface's triangles within `radius` of them kept as they are, the rest simplified with
  // its border (the frozen region's rim) locked, so the two still fit edge to edge — and the
  // radius doubles while defects remain. A topology change without a defective edge halves the
  // error instead.
  std::vector<bool> frozen(mesh.vertices.size(), false);
  double fraction = 1, radius = 2 * spacing;
  for (int attempt = 0; attempt < kAttempts; ++attempt) {
    ++s.attempts;
    s.error = 0;
    std::vector<unsigned> free, kept_as_is;
    for (std::size_t t = 0; t < mesh.triangles.size(); ++t) {
      const Triangle& tri = mesh.triangles[t];
      auto& into = frozen[tri[0]] || frozen[tri[1]] || frozen[tri[2]] ? kept_as_is : free;
      into.insert(into.end(), tri.begin(), tri.end());
    }
    const unsigned flags = kept_as_is.empty() ? 0u : static_cast<unsigned>(meshopt_SimplifyLockBorder);
    std::vector<unsigned> kept = run(free, 0, fraction * options.error * spacing / scale, flags);
    if (options.max_triangles > 0 && (kept.size() + kept_as_is.size()) / 3 > options.max_triangles) {
      const std::size_t frozen_triangles = kept_as_is.size() / 3;
      kept = run(kept, options.max_triangles > frozen_triangles ? options.max_triangles - frozen_triangles : 1,
                 std::numeric_limits<float>::max(), flags);
    }
    kept.insert(kept.end(), kept_as_is.begin(), kept_as_is.end());
    const std::vector<std::uint32_t> defects = edge_defects(kept);
    std::string problem;
    if (defects.empty()) {
      TriangleMesh candidate = compact(mesh, kept);
      problem = check(candidate);
      if (problem.empty()) return finish(std::move(candidate));
      fraction *= 0.5;
    } else {
      problem = std::to_string(defects.size()) + " vertices on edges not used once each way; frozen within " +
                std::to_string(radius / spacing) + " h of them";
      for (std::size_t v = 0; v < mesh.vertices.size(); ++v) {
        for (const std::uint32_t d : defects) {
          if (norm(mesh.vertices[v] - mesh.vertices[d]) < radius) {
            frozen[v] = true;
            break;
          }
        }
      }
      radius *= 2;
    }
    if (!s.note.empty()) s.note += "; ";
    s.note += "attempt " + std::to_string(attempt + 1) + ": " + problem;
  }
  s.unsimplified = true;
  s.error = 0;
  return finish(mesh);
}

}  // namespace chihat
