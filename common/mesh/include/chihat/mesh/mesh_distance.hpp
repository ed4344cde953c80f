#pragma once
// Distances between two triangle surfaces, for measuring a level of detail against its original:
// symmetric Hausdorff distance, mean (Chamfer) distance and the volume error.
//
// Each surface is represented by sample points — its vertices plus area-weighted uniform random
// points on its triangles (a fixed seed: results are reproducible) — and each sample's exact
// Euclidean distance to the *other* surface (point-to-triangle, not point-to-point) is found
// with a bounding-volume hierarchy over that surface's triangles. So
//   d(A → B) = max / mean over the samples a of A of dist(a, B),
//   Hausdorff = max(d_max(A → B), d_max(B → A)),
//   Chamfer  = (d_mean(A → B) + d_mean(B → A)) / 2,
// where the maxima are lower bounds of the true one-sided Hausdorff distances (a surface's
// farthest point may fall between samples; with s samples over area S the shortfall is about
// √(S/s) times the surface's slope of the distance, i.e. tiny for the defaults) and the means
// are Monte-Carlo estimates of the area-weighted means (vertices included).
//
// Units: distances in mesh units; the relative figures divide by the reference mesh's
// bounding-box diagonal; the volume and area errors are (X_approx − X_ref)/X_ref (signed).
// Ownership: TriangleBvh copies what it needs. Thread safety: TriangleBvh is immutable after
// construction and may be queried concurrently; compare_meshes runs queries in parallel
// (oneTBB). Complexity: BVH build O(T log T); a query O(log T) typically; compare_meshes
// O((s_A + s_B) log T).

#include <array>
#include <cstddef>
#include <cstdint>
#include <span>
#include <vector>

#include "chihat/mesh/mesh.hpp"
#include "chihat/base/result.hpp"
#include "chihat/base/vec3.hpp"

namespace chihat {

// The point of triangle (a, b, c) closest to p (Ericson, Real-Time Collision Detection 5.1.5).
// Degenerate triangles work (the closest point of the segment or point they collapse to). O(1).
Vec3 closest_point_on_triangle(Vec3 p, Vec3 a, Vec3 b, Vec3 c);

class TriangleBvh {
 public:
  struct Hit {
    double distance = 0;       // Euclidean, mesh units
    Vec3 point{};              // closest point on the surface
    std::uint32_t triangle = 0;
  };

  // Builds over every triangle of `mesh` (indices must be in range). An empty mesh gives a BVH
  // whose queries return an infinite distance.
  explicit TriangleBvh(const TriangleMesh& mesh);

  Hit closest(Vec3 p) const;
  std::size_t triangle_count() const { return corners_.size(); }

 private:
  struct Node {
    Vec3 lo, hi;
    std::uint32_t first = 0, count = 0;  // leaf: triangles [first, first + count); inner: count 0
    std::uint32_t left = 0, right = 0;   // inner: children
  };
  std::uint32_t build(std::uint32_t first, std::uint32_t count, std::vector<Vec3>& centroids, int depth);

  std::vector<Node> nodes_;
  std::vector<std::array<Vec3, 3>> corners_;  // triangles in leaf order
  std::vector<std::uint32_t> original_;       // leaf order -> mesh.triangles index
};

// Σ of the triangle areas, mesh units². O(T).
double surface_area(const TriangleMesh& mesh);

// Points on the surface of `mesh`: every referenced vertex, then `count` area-weighted uniform
// random points from a deterministic generator seeded with `seed`. O(V + T + count log T).
std::vector<Vec3> surface_samples(const TriangleMesh& mesh, std::size_t count, std::uint64_t seed = 1);

struct DistanceOptions {
  std::size_t samples = 20000;  // random samples per surface, on top of its vertices
  std::uint64_t seed = 1;
  int threads = 0;              // 0: the current oneTBB arena; 1: the calling thread only
};

struct SurfaceDistance {
  double max_a_to_b = 0, mean_a_to_b = 0;   // samples of A to surface B, mesh units
  double max_b_to_a = 0, mean_b_to_a = 0;
  double hausdorff = 0;                     // max of the two maxima
  double chamfer = 0;                       // mean of the two means
  std::size_t samples_a = 0, samples_b = 0;
};

// Distances between surfaces A and B. kInvalidArgument when either has no triangles.
Result<SurfaceDistance> surface_distance(const TriangleMesh& a, const TriangleMesh& b,
                                         const DistanceOptions& options = {});

struct MeshComparison {
  SurfaceDistance distance;        // A = the approximation, B = the reference
  double diagonal = 0;             // reference bounding-box diagonal, mesh units
  double hausdorff_relative = 0;   // hausdorff / diagonal
  double chamfer_relative = 0;     // chamfer / diagonal
  double volume_approx = 0, volume_reference = 0;  // signed volumes, mesh units³
  double volume_error = 0;         // (V_approx − V_ref) / V_ref
  double area_approx = 0, area_reference = 0;      // surface areas, mesh units²
  double area_error = 0;           // (A_approx − A_ref) / A_ref: ripples (Gibbs) add area
};

// The quality figures of an approximation (a level of detail) against its reference.
// kInvalidArgument when either mesh is empty or the reference has no volume.
Result<MeshComparison> compare_meshes(const TriangleMesh& approx, const TriangleMesh& reference,
                                      const DistanceOptions& options = {});

}  // namespace chihat
