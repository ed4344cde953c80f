#include "chihat/mesh/mesh_distance.hpp"

#include <tbb/blocked_range.h>
#include <tbb/parallel_reduce.h>
#include <tbb/task_arena.h>

#include <algorithm>
#include <cmath>
#include <limits>
#include <numeric>
#include <utility>

#include "chihat/mesh/mesh_check.hpp"

namespace chihat {

namespace {

constexpr std::uint32_t kLeafSize = 4;

double box_distance2(Vec3 p, Vec3 lo, Vec3 hi) {
  double d2 = 0;
  for (int i = 0; i < 3; ++i) {
    const double d = p[i] < lo[i] ? lo[i] - p[i] : (p[i] > hi[i] ? p[i] - hi[i] : 0.0);
    d2 += d * d;
  }
  return d2;
}

// splitmix64: a tiny generator whose output is fixed by its definition (std distributions are
// not specified bit for bit), so sample sets are the same on every platform.
struct SplitMix {
  std::uint64_t state;
  std::uint64_t next() {
    std::uint64_t z = (state += 0x9E3779B97F4A7C15ull);
    z = (z ^ (z >> 30)) * 0xBF58476D1CE4E5B9ull;
    z = (z ^ (z >> 27)) * 0x94D049BB133111EBull;
    return z ^ (z >> 31);
  }
  double uniform() { return static_cast<double>(next() >> 11) * 0x1.0p-53; }  // [0, 1)
};

template <class F>
auto in_arena(int threads, F&& f) {
  if (threads > 0) {
    tbb::task_arena arena(threads);
    return arena.execute(std::forward<F>(f));
  }
  return f();
}

struct OneSided {
  double max = 0, sum = 0;
};

OneSided one_sided(std::span<const Vec3> points, const TriangleBvh& target) {
  return tbb::parallel_reduce(
      tbb::blocked_range<std::size_t>(0, points.size(), 256), OneSided{},
      [&](const tbb::blocked_range<std::size_t>& r, OneSided acc) {
        for (std::size_t i = r.begin(); i != r.end(); ++i) {
          const double d = target.closest(points[i]).distance;
          acc.max = std::max(acc.max, d);
          acc.sum += d;
        }
        return acc;
      },
      [](OneSided x, OneSided y) { return OneSided{std::max(x.max, y.max), x.sum + y.sum}; });
}

}  // namespace

Vec3 closest_point_on_triangle(Vec3 p, Vec3 a, Vec3 b, Vec3 c) {
  const Vec3 ab = b - a, ac = c - a, ap = p - a;
  const double d1 = dot(ab, ap), d2 = dot(ac, ap);
  if (d1 <= 0 && d2 <= 0) return a;
  const Vec3 bp = p - b;
  const double d3 = dot(ab, bp), d4 = dot(ac, bp);
  if (d3 >= 0 && d4 <= d3) return b;
  const double vc = d1 * d4 - d3 * d2;
  if (vc <= 0 && d1 >= 0 && d3 <= 0) {
    const double denom = d1 - d3;
    return denom > 0 ? a + (d1 / denom) * ab : a;
  }
  const Vec3 cp = p - c;
  const double d5 = dot(ab, cp), d6 = dot(ac, cp);
  if (d6 >= 0 && d5 <= d6) return c;
  const double vb = d5 * d2 - d1 * d6;
  if (vb <= 0 && d2 >= 0 && d6 <= 0) {
    const double denom = d2 - d6;
    return denom > 0 ? a + (d2 / denom) * ac : a;
  }
  const double va = d3 * d6 - d5 * d4;
  if (va <= 0 && (d4 - d3) >= 0 && (d5 - d6) >= 0) {
    const double denom = (d4 - d3) + (d5 - d6);
    return denom > 0 ? b + ((d4 - d3) / denom) * (c - b) : b;
  }
  const double sum = va + vb + vc;
  if (!(sum > 0)) {
    // Degenerate (collinear) triangle that slipped through the region tests: the best of its
    // three edges.
    Vec3 best = a;
    double best_d2 = std::numeric_limits<double>::infinity();
    const Vec3 ends[3][2] = {{a, b}, {b, c}, {c, a}};
    for (const auto& e : ends) {
      const Vec3 d = e[1] - e[0];
      const double len2 = dot(d, d);
      const double t = len2 > 0 ? std::clamp(dot(p - e[0], d) / len2, 0.0, 1.0) : 0.0;
      const Vec3 q = e[0] + t * d;
      const double q2 = dot(p - q, p - q);
      if (q2 < best_d2) best_d2 = q2, best = q;
    }
    return best;
  }
  const double v = vb / sum, w = vc / sum;
  return a + v * ab + w * ac;
}

TriangleBvh::TriangleBvh(const TriangleMesh& mesh) {
  const std::size_t t = mesh.triangles.size();
  corners_.resize(t);
  original_.resize(t);
  std::vector<Vec3> centroids(t);
  for (std::size_t i = 0; i < t; ++i) {
    const auto& tri = mesh.triangles[i];
    corners_[i] = {mesh.vertices[tri[0]], mesh.vertices[tri[1]], mesh.vertices[tri[2]]};
    centroids[i] = (1.0 / 3.0) * (corners_[i][0] + corners_[i][1] + corners_[i][2]);
    original_[i] = static_cast<std::uint32_t>(i);
  }
  if (t > 0) {
    nodes_.reserve(2 * t / kLeafSize + 2);
    build(0, static_cast<std::uint32_t>(t), centroids, 0);
  }
}

std::uint32_t TriangleBvh::build(std::uint32_t first, std::uint32_t count, std::vector<Vec3>& centroids, int depth) {
  const std::uint32_t index = static_cast<std::uint32_t>(nodes_.size());
  nodes_.push_back({});
  Vec3 lo{std::numeric_limits<double>::infinity(), std::numeric_limits<double>::infinity(),
          std::numeric_limits<double>::infinity()};
  Vec3 hi = -lo, clo = lo, chi = hi;
  for (std::uint32_t i = first; i < first + count; ++i) {
    for (const Vec3& v : corners_[i]) {
      for (int a = 0; a < 3; ++a) lo[a] = std::min(lo[a], v[a]), hi[a] = std::max(hi[a], v[a]);
    }
    for (int a = 0; a < 3; ++a) clo[a] = std::min(clo[a], centroids[i][a]), chi[a] = std::max(chi[a], centroids[i][a]);
  }
  nodes_[index].lo = lo;
  nodes_[index].hi = hi;
  // Depth cap: a pathological set (many identical centroids) still terminates.
  if (count <= kLeafSize || depth > 60) {
    nodes_[index].first = first;
    nodes_[index].count = count;
    return index;
  }
  const Vec3 ext = chi - clo;
  const int axis = ext.x >= ext.y && ext.x >= ext.z ? 0 : (ext.y >= ext.z ? 1 : 2);
  const std::uint32_t mid = first + count / 2;
  // Median split by index: a permutation applied to the three arrays together.
  std::vector<std::uint32_t> order(count);
  std::iota(order.begin(), order.end(), first);
  std::nth_element(order.begin(), order.begin() + (mid - first), order.end(),
                   [&](std::uint32_t x, std::uint32_t y) { return centroids[x][axis] < centroids[y][axis]; });
  std::vector<std::array<Vec3, 3>> corners(count);
  std::vector<std::uint32_t> original(count);
  std::vector<Vec3> cents(count);
  for (std::uint32_t i = 0; i < count; ++i) {
    corners[i] = corners_[order[i]];
    original[i] = original_[order[i]];
    cents[i] = centroids[order[i]];
  }
  std::copy(corners.begin(), corners.end(), corners_.begin() + first);
  std::copy(original.begin(), original.end(), original_.begin() + first);
  std::copy(cents.begin(), cents.end(), centroids.begin() + first);
  const std::uint32_t left = build(first, mid - first, centroids, depth + 1);
  const std::uint32_t right = build(mid, first + count - mid, centroids, depth + 1);
  nodes_[index].left = left;
  nodes_[index].right = right;
  return index;
}

TriangleBvh::Hit TriangleBvh::closest(Vec3 p) const {
  Hit best{std::numeric_limits<double>::infinity(), {}, 0};
  if (nodes_.empty()) return best;
  double best_d2 = std::numeric_limits<double>::infinity();
  std::uint32_t stack[128];
  int top = 0;
  stack[top++] = 0;
  while (top > 0) {
    const Node& node = nodes_[stack[--top]];
    if (box_distance2(p, node.lo, node.hi) >= best_d2) continue;
    if (node.count > 0) {
      for (std::uint32_t i = node.first; i < node.first + node.count; ++i) {
        const Vec3 q = closest_point_on_triangle(p, corners_[i][0], corners_[i][1], corners_[i][2]);
        const double d2 = dot(p - q, p - q);
        if (d2 < best_d2) {
          best_d2 = d2;
          best.point = q;
          best.triangle = original_[i];
        }
      }
      continue;
    }
    // Nearer child last, so it is popped first and tightens the bound early.
    const double dl = box_distance2(p, nodes_[node.left].lo, nodes_[node.left].hi);
    const double dr = box_distance2(p, nodes_[node.right].lo, nodes_[node.right].hi);
    if (dl < dr) {
      stack[top++] = node.right;
      stack[top++] = node.left;
    } else {
      stack[top++] = node.left;
      stack[top++] = node.right;
    }
  }
  best.distance = std::sqrt(best_d2);
  return best;
}

double surface_area(const TriangleMesh& mesh) {
  double area = 0;
  for (const auto& t : mesh.triangles) {
    const Vec3 a = mesh.vertices[t[0]], b = mesh.vertices[t[1]], c = mesh.vertices[t[2]];
    area += 0.5 * norm(cross(b - a, c - a));
  }
  return area;
}

std::vector<Vec3> surface_samples(const TriangleMesh& mesh, std::size_t count, std::uint64_t seed) {
  std::vector<Vec3> out;
  std::vector<bool> used(mesh.vertices.size(), false);
  for (const auto& t : mesh.triangles) {
    for (const auto i : t) used[i] = true;
  }
  for (std::size_t i = 0; i < mesh.vertices.size(); ++i) {
    if (used[i]) out.push_back(mesh.vertices[i]);
  }
  std::vector<double> cdf(mesh.triangles.size());
  double total = 0;
  for (std::size_t i = 0; i < mesh.triangles.size(); ++i) {
    const auto& t = mesh.triangles[i];
    const Vec3 a = mesh.vertices[t[0]], b = mesh.vertices[t[1]], c = mesh.vertices[t[2]];
    total += 0.5 * norm(cross(b - a, c - a));
    cdf[i] = total;
  }
  if (!(total > 0) || count == 0) return out;
  out.reserve(out.size() + count);
  SplitMix rng{seed};
  for (std::size_t s = 0; s < count; ++s) {
    const double pick = rng.uniform() * total;
    const std::size_t i = std::min<std::size_t>(
        static_cast<std::size_t>(std::upper_bound(cdf.begin(), cdf.end(), pick) - cdf.begin()), cdf.size() - 1);
    const auto& t = mesh.triangles[i];
    // Uniform on the triangle: √u folds the unit square onto it without bias.
    const double r1 = std::sqrt(rng.uniform()), r2 = rng.uniform();
    const Vec3 a = mesh.vertices[t[0]], b = mesh.vertices[t[1]], c = mesh.vertices[t[2]];
    out.push_back((1 - r1) * a + (r1 * (1 - r2)) * b + (r1 * r2) * c);
  }
  return out;
}

Result<SurfaceDistance> surface_distance(const TriangleMesh& a, const TriangleMesh& b, const DistanceOptions& options) {
  if (a.triangles.empty() || b.triangles.empty()) {
    return make_error(ErrorCode::kInvalidArgument, "distance: a surface without triangles");
  }
  return in_arena(options.threads, [&]() -> Result<SurfaceDistance> {
    const TriangleBvh bvh_a(a), bvh_b(b);
    const std::vector<Vec3> sa = surface_samples(a, options.samples, options.seed);
    const std::vector<Vec3> sb = surface_samples(b, options.samples, options.seed + 1);
    const OneSided ab = one_sided(sa, bvh_b), ba = one_sided(sb, bvh_a);
    SurfaceDistance d;
    d.samples_a = sa.size();
    d.samples_b = sb.size();
    d.max_a_to_b = ab.max;
    d.mean_a_to_b = sa.empty() ? 0 : ab.sum / static_cast<double>(sa.size());
    d.max_b_to_a = ba.max;
    d.mean_b_to_a = sb.empty() ? 0 : ba.sum / static_cast<double>(sb.size());
    d.hausdorff = std::max(d.max_a_to_b, d.max_b_to_a);
    d.chamfer = 0.5 * (d.mean_a_to_b + d.mean_b_to_a);
    return d;
  });
}

Result<MeshComparison> compare_meshes(const TriangleMesh& approx, const TriangleMesh& reference,
                                      const DistanceOptions& options) {
  auto d = surface_distance(approx, reference, options);
  if (!d) return d.error();
  MeshComparison c;
  c.distance = *d;
  const BoundingBox box = bounding_box(reference);
  c.diagonal = norm(box.extent());
  c.volume_approx = signed_volume(approx);
  c.volume_reference = signed_volume(reference);
  if (!(c.diagonal > 0) || c.volume_reference == 0) {
    return make_error(ErrorCode::kInvalidArgument, "distance: the reference mesh has no extent or no volume");
  }
  c.hausdorff_relative = c.distance.hausdorff / c.diagonal;
  c.chamfer_relative = c.distance.chamfer / c.diagonal;
  c.volume_error = (c.volume_approx - c.volume_reference) / c.volume_reference;
  c.area_approx = surface_area(approx);
  c.area_reference = surface_area(reference);
  c.area_error = c.area_reference > 0 ? (c.area_approx - c.area_reference) / c.area_reference : 0;
  return c;
}

}  // namespace chihat
