// Surface distances on geometry whose distances are known in closed form.
#include <gtest/gtest.h>

#include <cmath>
#include <random>

#include "chihat/mesh/mesh_check.hpp"
#include "chihat/mesh/mesh_distance.hpp"
#include "support/test_support.hpp"

namespace chihat {
namespace {

TriangleMesh unit_sphere(int subdivisions) {
  auto ico = load_solid(test::data_dir() / "reference" / "icosphere2.off");
  EXPECT_TRUE(ico.ok());
  // icosphere2.off is the unit sphere about (0.25, 0.5, -0.75): moved to the origin here.
  const Vec3 centre{0.25, 0.5, -0.75};
  TriangleMesh m = ico->mesh;
  for (int i = 0; i < subdivisions; ++i) m = test::subdivide4(m);
  return test::map_vertices(m, [&](Vec3 v) { return (1 / norm(v - centre)) * (v - centre); });
}

TEST(MeshDistance, ClosestPointOnTriangleRegions) {
  const Vec3 a{0, 0, 0}, b{1, 0, 0}, c{0, 1, 0};
  const Vec3 f = closest_point_on_triangle({0.2, 0.2, 5}, a, b, c);                     // face
  EXPECT_NEAR(f.x, 0.2, 1e-15);
  EXPECT_NEAR(f.y, 0.2, 1e-15);
  EXPECT_EQ(f.z, 0);
  EXPECT_EQ(closest_point_on_triangle({-1, -1, 1}, a, b, c), a);                       // vertex
  EXPECT_EQ(closest_point_on_triangle({2, -0.5, 0}, a, b, c), b);
  EXPECT_EQ(closest_point_on_triangle({0.5, -2, 0}, a, b, c), (Vec3{0.5, 0, 0}));      // edge ab
  const Vec3 q = closest_point_on_triangle({1, 1, 0}, a, b, c);                         // edge bc
  EXPECT_NEAR(q.x, 0.5, 1e-15);
  EXPECT_NEAR(q.y, 0.5, 1e-15);
  // Degenerate: a segment and a point.
  const Vec3 s = closest_point_on_triangle({0.5, 1, 0}, a, b, {2, 0, 0});
  EXPECT_NEAR(s.x, 0.5, 1e-15);
  EXPECT_NEAR(s.y, 0, 1e-15);
  EXPECT_EQ(closest_point_on_triangle({3, 4, 0}, a, a, a), a);
}

TEST(MeshDistance, BvhAgreesWithBruteForce) {
  auto knight = load_solid(test::data_dir() / "reference" / "knight-1k.ply");
  ASSERT_TRUE(knight.ok());
  const TriangleMesh& m = knight->mesh;
  const TriangleBvh bvh(m);
  EXPECT_EQ(bvh.triangle_count(), m.triangles.size());
  const BoundingBox box = bounding_box(m);
  std::mt19937 rng(5);
  std::uniform_real_distribution<double> u(-0.5, 1.5);
  for (int trial = 0; trial < 300; ++trial) {
    const Vec3 p{box.min.x + u(rng) * box.extent().x, box.min.y + u(rng) * box.extent().y,
                 box.min.z + u(rng) * box.extent().z};
    double best = INFINITY;
    for (const auto& t : m.triangles) {
      const Vec3 q = closest_point_on_triangle(p, m.vertices[t[0]], m.vertices[t[1]], m.vertices[t[2]]);
      best = std::min(best, norm(p - q));
    }
    const auto hit = bvh.closest(p);
    EXPECT_EQ(hit.distance, best) << trial;
    EXPECT_NEAR(norm(hit.point - p), best, 1e-12);
  }
  EXPECT_TRUE(std::isinf(TriangleBvh(TriangleMesh{}).closest({0, 0, 0}).distance));
}

TEST(MeshDistance, ConcentricBoxes) {
  const TriangleMesh inner = test::make_box({-1, -1, -1}, {1, 1, 1});
  const TriangleMesh outer = test::make_box({-2, -2, -2}, {2, 2, 2});
  auto d = surface_distance(outer, inner, {.samples = 40000});
  ASSERT_TRUE(d.ok());
  // Every inner point is exactly 1 from the outer box; the outer corners are √3 from the inner.
  EXPECT_NEAR(d->max_b_to_a, 1.0, 1e-15);
  EXPECT_NEAR(d->mean_b_to_a, 1.0, 1e-12);
  EXPECT_NEAR(d->max_a_to_b, std::sqrt(3.0), 1e-15);
  EXPECT_NEAR(d->hausdorff, std::sqrt(3.0), 1e-15);
  // Mean over an outer face (2, y, z), |y|, |z| <= 2: sqrt(1 + (|y|−1)₊² + (|z|−1)₊²), by a fine
  // midpoint rule; the Monte-Carlo estimate is within a few standard errors (σ ≈ 0.2/√40000).
  double sum = 0;
  const int q = 800;
  for (int i = 0; i < q; ++i) {
    for (int j = 0; j < q; ++j) {
      const double y = -2 + 4 * (i + 0.5) / q, z = -2 + 4 * (j + 0.5) / q;
      const double dy = std::max(std::abs(y) - 1, 0.0), dz = std::max(std::abs(z) - 1, 0.0);
      sum += std::sqrt(1 + dy * dy + dz * dz);
    }
  }
  const double mean_outer = sum / (double(q) * q);
  EXPECT_NEAR(d->mean_a_to_b, mean_outer, 0.005);
  EXPECT_NEAR(d->chamfer, 0.5 * (mean_outer + 1.0), 0.003);
  EXPECT_EQ(d->samples_a, 8u + 40000u);
}

TEST(MeshDistance, ConcentricSpheres) {
  const TriangleMesh r1 = unit_sphere(2);
  const TriangleMesh r15 = test::map_vertices(r1, [](Vec3 v) { return 1.5 * v; });
  auto c = compare_meshes(r15, r1);
  ASSERT_TRUE(c.ok());
  // The polyhedra sit within 0.3 % of their spheres (2562 vertices).
  EXPECT_NEAR(c->distance.hausdorff, 0.5, 0.5 * 0.01);
  EXPECT_NEAR(c->distance.chamfer, 0.5, 0.5 * 0.01);
  // No vertex on the axes: the bounding box is a little inside the sphere's.
  EXPECT_NEAR(c->diagonal, 2 * std::sqrt(3.0), 0.03);
  EXPECT_NEAR(c->hausdorff_relative, 0.5 / c->diagonal, 0.5 * 0.01 / c->diagonal);
  EXPECT_NEAR(c->volume_error, 1.5 * 1.5 * 1.5 - 1, 1e-12);
  EXPECT_NEAR(c->area_error, 1.5 * 1.5 - 1, 1e-12);
}

TEST(MeshDistance, IdenticalMeshesAreAtDistanceZero) {
  const TriangleMesh s = unit_sphere(1);
  auto c = compare_meshes(s, s);
  ASSERT_TRUE(c.ok());
  EXPECT_LT(c->distance.hausdorff, 1e-14);
  EXPECT_EQ(c->volume_error, 0);
}

TEST(MeshDistance, SamplesAreOnTheSurfaceAndReproducible) {
  const TriangleMesh s = unit_sphere(1);
  const auto a = surface_samples(s, 1000, 9), b = surface_samples(s, 1000, 9), c = surface_samples(s, 1000, 10);
  ASSERT_EQ(a.size(), s.vertices.size() + 1000);
  EXPECT_EQ(a.size(), b.size());
  for (std::size_t i = 0; i < a.size(); ++i) ASSERT_EQ(a[i], b[i]);
  EXPECT_NE(a.back(), c.back());
  const TriangleBvh bvh(s);
  for (const Vec3& p : a) EXPECT_LT(bvh.closest(p).distance, 1e-14);
}

TEST(MeshDistance, RefusesEmptyMeshes) {
  const TriangleMesh box = test::make_box({0, 0, 0}, {1, 1, 1});
  EXPECT_EQ(surface_distance(box, TriangleMesh{}).error().code, ErrorCode::kInvalidArgument);
  EXPECT_FALSE(compare_meshes(TriangleMesh{}, box).ok());
}

}  // namespace
}  // namespace chihat
