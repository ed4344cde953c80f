#include "chihat/exact/exact_transform.hpp"

#include <tbb/blocked_range.h>
#include <tbb/enumerable_thread_specific.h>
#include <tbb/parallel_for.h>
#include <tbb/task_arena.h>

#include <algorithm>
#include <bit>
#include <cmath>
#include <limits>
#include <numeric>
#include <stdexcept>
#include <unordered_map>

#include "chihat/exact/divided_difference.hpp"
#include "chihat/exact/phase.hpp"

namespace chihat {
namespace {

double coordinate_ulp(double a, double b) {
  const double m = std::max(std::abs(a), std::abs(b));
  if (m == 0 || !std::isfinite(m)) return 0;
  return std::nextafter(m, std::numeric_limits<double>::infinity()) - m;
}

// Canonical representative of ±w: the first non-zero component positive.
bool is_canonical(Vec3 w) {
  if (w.x != 0) return w.x > 0;
  if (w.y != 0) return w.y > 0;
  return w.z >= 0;
}

struct FrequencyKey {
  std::uint64_t x, y, z;
  bool operator==(const FrequencyKey&) const = default;
};
struct FrequencyKeyHash {
  std::size_t operator()(const FrequencyKey& k) const noexcept {
    std::uint64_t h = k.x * 0x9E3779B97F4A7C15ull;
    h ^= (k.y + 0x7F4A7C159E3779B9ull + (h << 6) + (h >> 2));
    h ^= (k.z + 0x94D049BB133111EBull + (h << 6) + (h >> 2));
    return static_cast<std::size_t>(h);
  }
};
FrequencyKey key_of(Vec3 w) {
  // +0.0 and -0.0 are the same frequency.
  auto bits = [](double v) { return std::bit_cast<std::uint64_t>(v == 0 ? 0.0 : v); };
  return {bits(w.x), bits(w.y), bits(w.z)};
}

std::vector<std::uint32_t> all_triangles(const TriangleMesh& mesh) {
  std::vector<std::uint32_t> all(mesh.triangles.size());
  std::iota(all.begin(), all.end(), 0u);
  return all;
}

}  // namespace

Vec3 exact_centre(const BoundingBox& box) {
  Vec3 c = box.centre();
  for (int i = 0; i < 3; ++i) {
    // Rounding c to a multiple of the coarsest ulp u of the box's coordinates makes every
    // x - c exact: x and c are multiples of ulp(x) <= u, and |x - c| < |x| needs fewer bits.
    const double u = coordinate_ulp(box.min[i], box.max[i]);
    if (u > 0) c[i] = std::nearbyint(c[i] / u) * u;
  }
  return c;
}

struct ExactTransform::Scratch {
  std::vector<PhaseNode> vertex_nodes;
};

ExactTransform::ExactTransform(const TriangleMesh& mesh)
    : ExactTransform(mesh, exact_centre(bounding_box(mesh))) {}

ExactTransform::ExactTransform(const TriangleMesh& mesh, Vec3 apex) : ExactTransform(mesh, all_triangles(mesh), apex) {}

ExactTransform::ExactTransform(const TriangleMesh& mesh, std::span<const std::uint32_t> triangles,
                               Vec3 apex)
    : apex_(apex) {
  constexpr std::uint32_t kUnmapped = std::numeric_limits<std::uint32_t>::max();
  std::vector<std::uint32_t> remap(triangles.empty() ? 0 : mesh.vertices.size(), kUnmapped);
  triangles_.reserve(triangles.size());
  six_volumes_.reserve(triangles.size());
  for (std::uint32_t t : triangles) {
    const Triangle& tri = mesh.triangles.at(t);
    Triangle local{};
    for (int j = 0; j < 3; ++j) {
      std::uint32_t& slot = remap.at(tri[j]);
      if (slot == kUnmapped) {
        slot = static_cast<std::uint32_t>(vertices_.size());
        vertices_.push_back(mesh.vertices[tri[j]] - apex_);
      }
      local[j] = slot;
    }
    triangles_.push_back(local);
    six_volumes_.push_back(det(vertices_[local[0]], vertices_[local[1]], vertices_[local[2]]));
  }
}

double ExactTransform::volume() const {
  // Pairwise-free compensated sum: volumes of a fine mesh are many small numbers.
  double sum = 0, compensation = 0;
  for (double v : six_volumes_) {
    const double y = v / 6.0 - compensation;
    const double t = sum + y;
    compensation = (t - sum) - y;
    sum = t;
  }
  return sum;
}

std::complex<double> ExactTransform::apex_phase(Vec3 w) const { return cycles_phase(dot_long(w, apex_)); }

std::complex<double> ExactTransform::evaluate_relative(Vec3 w, Scratch& scratch) const {
  // Per-vertex node once per frequency: x = 2π w·v split as hi + lo so that the differences the
  // divided differences take keep the digits of long double, and the phase from the reduced t.
  scratch.vertex_nodes.resize(vertices_.size());
  for (std::size_t v = 0; v < vertices_.size(); ++v) {
    const long double t = dot_long(w, vertices_[v]);
    const long double x = kTwoPiLong * t;
    PhaseNode& node = scratch.vertex_nodes[v];
    node.hi = static_cast<double>(x);
    node.lo = static_cast<double>(x - static_cast<long double>(node.hi));
    node.phase = cycles_phase(t);
  }
  double re = 0, im = 0;
  for (std::size_t t = 0; t < triangles_.size(); ++t) {
    const Triangle& tri = triangles_[t];
    PhaseNode nodes[4] = {PhaseNode{}, scratch.vertex_nodes[tri[0]], scratch.vertex_nodes[tri[1]],
                          scratch.vertex_nodes[tri[2]]};
    const std::complex<double> g = exp_divided_difference(nodes, 4);
    re += six_volumes_[t] * g.real();
    im += six_volumes_[t] * g.imag();
  }
  // F = -i Σ 6V g; adding +0.0 turns a -0 (w = 0 gives re = +0) into +0 for printing.
  return {im + 0.0, -re + 0.0};
}

std::complex<double> ExactTransform::operator()(Vec3 w, bool relative_to_apex) const {
  Scratch scratch;
  const std::complex<double> f = evaluate_relative(w, scratch);
  return relative_to_apex ? f : f * apex_phase(w);
}

void ExactTransform::evaluate(std::span<const Vec3> w, std::span<std::complex<double>> out,
                              const EvalOptions& options) const {
  if (out.size() != w.size()) throw std::invalid_argument("ExactTransform::evaluate: size mismatch");
  // Unique canonical frequencies: ±w and repeats are evaluated once.
  std::vector<Vec3> unique;
  std::vector<std::size_t> slot(w.size());
  std::vector<bool> conjugate(w.size());
  std::unordered_map<FrequencyKey, std::size_t, FrequencyKeyHash> index;
  index.reserve(w.size());
  for (std::size_t i = 0; i < w.size(); ++i) {
    const bool canonical = is_canonical(w[i]);
    const Vec3 c = canonical ? w[i] : -w[i];
    auto [it, inserted] = index.try_emplace(key_of(c), unique.size());
    if (inserted) unique.push_back(c);
    slot[i] = it->second;
    conjugate[i] = !canonical;
  }
  std::vector<std::complex<double>> values(unique.size());
  tbb::enumerable_thread_specific<Scratch> scratch;
  auto run = [&] {
    tbb::parallel_for(tbb::blocked_range<std::size_t>(0, unique.size(), 1),
                      [&](const tbb::blocked_range<std::size_t>& r) {
                        Scratch& s = scratch.local();
                        for (std::size_t i = r.begin(); i != r.end(); ++i) {
                          values[i] = evaluate_relative(unique[i], s);
                        }
                      });
  };
  if (options.threads == 1) {
    Scratch s;
    for (std::size_t i = 0; i < unique.size(); ++i) values[i] = evaluate_relative(unique[i], s);
  } else if (options.threads > 1) {
    tbb::task_arena arena(options.threads);
    arena.execute(run);
  } else {
    run();
  }
  for (std::size_t i = 0; i < w.size(); ++i) {
    std::complex<double> f = values[slot[i]];
    if (conjugate[i]) f = std::conj(f);
    out[i] = options.relative_to_apex ? f : f * apex_phase(w[i]);
  }
}

std::vector<std::complex<double>> ExactTransform::evaluate(std::span<const Vec3> w,
                                                           const EvalOptions& options) const {
  std::vector<std::complex<double>> out(w.size());
  evaluate(w, out, options);
  return out;
}

}  // namespace chihat
