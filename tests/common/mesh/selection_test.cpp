// Selections (selection.hpp) and content hashes (content_hash.hpp): validation, canonical form,
// hashes, and the linearity of the transform over a partition of the triangles.
#include "chihat/mesh/selection.hpp"

#include <gtest/gtest.h>

#include <algorithm>
#include <cmath>
#include <limits>
#include <numeric>

#include "chihat/bands/bands.hpp"
#include "chihat/store/coefficient_cache.hpp"
#include "chihat/mesh/content_hash.hpp"
#include "chihat/exact/exact_transform.hpp"
#include "chihat/mesh/mesh_check.hpp"
#include "chihat/exact/model_frame.hpp"
#include "support/mesh_compare.hpp"
#include "support/test_support.hpp"

namespace chihat {
namespace {

constexpr int kPartitionBands = 6;  // bands 0..6: ~700 coefficients, quick in Debug

using test::load_knight;

std::vector<Wavenumber> wavenumbers_up_to(int max_band) {
  std::vector<Wavenumber> ks;
  for (int b = 0; b <= max_band; ++b) {
    const auto band = band_wavenumbers(b);
    ks.insert(ks.end(), band.begin(), band.end());
  }
  return ks;
}

std::vector<std::complex<double>> coefficients_of(const TriangleMesh& mesh, std::span<const std::uint32_t> triangles,
                                                  const ModelFrame& frame, std::span<const Wavenumber> ks) {
  return fourier_coefficients(ExactTransform(mesh, triangles, frame.centre()), frame, ks);
}

std::vector<std::uint32_t> complement(const std::vector<std::uint32_t>& picked, std::size_t count) {
  std::vector<bool> in(count, false);
  for (std::uint32_t t : picked) in[t] = true;
  std::vector<std::uint32_t> out;
  for (std::size_t i = 0; i < count; ++i) {
    if (!in[i]) out.push_back(static_cast<std::uint32_t>(i));
  }
  return out;
}

// The whole model's coefficients of bands 0..kPartitionBands, as the reference of a partition.
struct Whole {
  std::vector<Wavenumber> ks;
  std::vector<std::complex<double>> c;
  double scale = 0;  // V / L³: the volume fraction, the unit of the tolerance
};

Whole whole_of(const TriangleMesh& mesh, const ModelFrame& frame) {
  Whole w;
  w.ks = wavenumbers_up_to(kPartitionBands);
  std::vector<std::uint32_t> all(mesh.triangles.size());
  std::iota(all.begin(), all.end(), 0u);
  w.c = coefficients_of(mesh, all, frame, w.ks);
  const double l = frame.period();
  w.scale = ExactTransform(mesh).volume() / (l * l * l);
  return w;
}

// max_k |Σ_parts c_k - c_k(whole)| / (V / L³): the partition error in units of the volume fraction.
double partition_error(const TriangleMesh& mesh, const ModelFrame& frame, const Whole& whole,
                       const std::vector<std::vector<std::uint32_t>>& parts) {
  std::vector<std::complex<double>> sum(whole.ks.size());
  std::size_t covered = 0;
  for (const auto& part : parts) {
    covered += part.size();
    const auto c = coefficients_of(mesh, part, frame, whole.ks);
    for (std::size_t i = 0; i < whole.ks.size(); ++i) sum[i] += c[i];
  }
  EXPECT_EQ(covered, mesh.triangles.size());
  double worst = 0;
  for (std::size_t i = 0; i < whole.ks.size(); ++i) worst = std::max(worst, std::abs(sum[i] - whole.c[i]) / whole.scale);
  return worst;
}

TEST(ContentHash, Sha1KnownAnswers) {
  EXPECT_EQ(sha1_hex(""), "da39a3ee5e6b4b0d3255bfef95601890afd80709");
  EXPECT_EQ(sha1_hex("abc"), "a9993e364706816aba3e25717850c26c9cd0d89d");
  EXPECT_EQ(sha1_hex("abcdbcdecdefdefgefghfghighijhijkijkljklmklmnlmnomnopnopq"),
            "84983e441c3bd26ebaae4aa1f95129e5e54670f1");
  EXPECT_EQ(sha1_hex(std::string(1'000'000, 'a')), "34aa973cd4c4daa4f61eeb2bdbad27316534016f");
  // Incremental updates in odd pieces give the one-shot digest.
  Sha1 h;
  const std::string text(1000, 'a');
  for (std::size_t i = 0; i < 1000; ++i) h.update(std::string_view(text));
  EXPECT_EQ(to_hex(h.finish()), "34aa973cd4c4daa4f61eeb2bdbad27316534016f");
}

TEST(ContentHash, MeshBytesAreTheDocumentedLayout) {
  // Expected values from Python: hashlib.sha1(b"chihat-mesh-1\n" + struct.pack("<QQ", V, T) +
  // "<ddd" per vertex + "<III" per triangle).
  const TriangleMesh tet = test::make_tetrahedron({0, 0, 0}, {1, 0, 0}, {0, 1, 0}, {0, 0, 1});
  EXPECT_EQ(content_hash(tet), "85c086a31967419a5c239e96262a3907197102c5");
  EXPECT_EQ(content_hash(TriangleMesh{}), "67fc0efbcd44eb318332ecc88eeeac5bffc0a7f7");
}

TEST(ContentHash, ChangesWithAnyBitAndOrder) {
  const TriangleMesh box = test::make_box({0, 0, 0}, {1, 2, 3});
  const std::string h = content_hash(box);
  EXPECT_EQ(h.size(), 40u);
  EXPECT_EQ(content_hash(TriangleMesh(box)), h);
  TriangleMesh moved = box;
  moved.vertices[5].y = std::nextafter(moved.vertices[5].y, 10.0);
  EXPECT_NE(content_hash(moved), h);
  TriangleMesh reordered = box;
  std::swap(reordered.triangles[0], reordered.triangles[1]);
  EXPECT_NE(content_hash(reordered), h);
  TriangleMesh signed_zero = test::make_box({0, 0, 0}, {1, 2, 3});
  signed_zero.vertices[0].x = -0.0;  // a different bit pattern is different content
  EXPECT_NE(content_hash(signed_zero), h);
}

TEST(Selection, CanonicalFormIsOrderIndependent) {
  const Selection a = Selection::indices({5, 3, 4, 10, 4}, {{0, 2}});
  const Selection b = Selection::indices({10}, {{3, 6}, {1, 2}, {0, 1}});
  EXPECT_EQ(canonical_text(a), "indices:0..2,3..6,10..11");
  EXPECT_EQ(canonical_text(a), canonical_text(b));
  EXPECT_EQ(selection_hash(a), selection_hash(b));
  EXPECT_EQ(selection_hash(a).size(), 40u);
  EXPECT_EQ(selection_hash(a), sha1_hex("indices:0..2,3..6,10..11"));
  EXPECT_NE(selection_hash(a), selection_hash(Selection::indices({5, 3, 4, 10})));
  // Adjacent runs are joined.
  EXPECT_EQ(canonical_text(Selection::indices({2, 3}, {{0, 2}, {4, 7}})), "indices:0..7");
  EXPECT_EQ(canonical_text(Selection::indices({})), "indices:");
}

TEST(Selection, CanonicalFormOfRegionsIsStable) {
  EXPECT_EQ(canonical_text(Selection::all()), "all");
  EXPECT_EQ(selection_hash(Selection::all()), "all");
  EXPECT_EQ(canonical_text(Selection::box({0, -0.0, 0}, {1, 1, 1})), "box:0,0,0,1,1,1");
  EXPECT_EQ(selection_hash(Selection::box({0, 0, 0}, {1, 1, 1})), "82a87740b8a54586e328d991ec54608a40b94809");
  EXPECT_EQ(canonical_text(Selection::sphere({0.1, 2, 3}, 0.5)), "sphere:0.10000000000000001,2,3,0.5");
  FrustumSelection f;
  f.eye = {1, 2, 3};
  f.direction = {0, 0, -1};
  f.up = {0, 1, 0};
  f.fov_y_degrees = 45;
  f.aspect = 1.5;
  f.near = 0.25;
  f.far = 10;
  f.front_facing_only = true;
  EXPECT_EQ(canonical_text(Selection::frustum(f)), "frustum:1,2,3,0,0,-1,0,1,0,45,1.5,0.25,10,front=1");
  // The hash is a pure function of the text: the same across calls and copies.
  const Selection s = Selection::frustum(f);
  const Selection copy = s;
  EXPECT_EQ(selection_hash(s), selection_hash(copy));
}

TEST(Selection, RejectsBadParameters) {
  const TriangleMesh box = test::make_box({0, 0, 0}, {1, 1, 1});  // 12 triangles
  const double nan = std::numeric_limits<double>::quiet_NaN();
  auto code = [&](const Selection& s, const SelectionOptions& o = {}) {
    auto r = select_triangles(box, s, o);
    return r ? std::string("ok") : std::string(to_string(r.error().code));
  };
  const std::string invalid = to_string(ErrorCode::kInvalidArgument);
  EXPECT_EQ(code(Selection::indices({12})), invalid);
  EXPECT_EQ(code(Selection::indices({}, {{10, 13}})), invalid);
  EXPECT_EQ(code(Selection::indices({}, {{3, 3}})), invalid);
  EXPECT_EQ(code(Selection::indices({}, {{5, 2}})), invalid);
  EXPECT_EQ(code(Selection::box({0, nan, 0}, {1, 1, 1})), invalid);
  EXPECT_EQ(code(Selection::box({0, 0, 2}, {1, 1, 1})), invalid);
  EXPECT_EQ(code(Selection::sphere({0, 0, 0}, -1)), invalid);
  EXPECT_EQ(code(Selection::sphere({0, 0, 0}, nan)), invalid);
  FrustumSelection f;
  f.far = 10;
  for (double fov : {0.0, 180.0, -5.0, 200.0, nan}) {
    f.fov_y_degrees = fov;
    EXPECT_EQ(code(Selection::frustum(f)), invalid) << fov;
  }
  f.fov_y_degrees = 60;
  f.up = {0, 0, 2};  // parallel to the direction
  EXPECT_EQ(code(Selection::frustum(f)), invalid);
  f.up = {0, 1, 0};
  f.near = 5;
  f.far = 5;
  EXPECT_EQ(code(Selection::frustum(f)), invalid);
  f.far = 6;
  f.aspect = 0;
  EXPECT_EQ(code(Selection::frustum(f)), invalid);
  // The item limit: kLimit, configurable.
  EXPECT_EQ(code(Selection::indices({0, 1, 2, 3}), SelectionOptions{3}), to_string(ErrorCode::kLimit));
  EXPECT_EQ(code(Selection::indices({0, 1, 2}), SelectionOptions{3}), "ok");
  EXPECT_GE(kMaxSelectionIndices, std::size_t{100'000});
  std::vector<std::uint32_t> many(kMaxSelectionIndices + 1, 0);
  EXPECT_EQ(code(Selection::indices(many)), to_string(ErrorCode::kLimit));
  // A mesh whose triangles point past its vertices is refused by region selections.
  TriangleMesh broken = box;
  broken.triangles[3][1] = 99;
  auto r = select_triangles(broken, Selection::sphere({0, 0, 0}, 10));
  ASSERT_FALSE(r);
  EXPECT_EQ(r.error().code, ErrorCode::kInvalidMesh);
}

TEST(Selection, RegionsSelectByCentroid) {
  // Unit cube: two triangles per face; the centroids of the x = 1 face have x = 1.
  const TriangleMesh cube = test::make_box({0, 0, 0}, {1, 1, 1});
  auto right = select_triangles(cube, Selection::box({0.9, -1, -1}, {2, 2, 2}));
  ASSERT_TRUE(right);
  EXPECT_EQ(right->size(), 2u);
  EXPECT_TRUE(std::is_sorted(right->begin(), right->end()));
  for (std::uint32_t t : *right) {
    for (std::uint32_t v : cube.triangles[t]) EXPECT_EQ(cube.vertices[v].x, 1.0);
  }
  auto everything = select_triangles(cube, Selection::sphere({0.5, 0.5, 0.5}, 1));
  ASSERT_TRUE(everything);
  EXPECT_EQ(everything->size(), 12u);
  auto nothing = select_triangles(cube, Selection::sphere({5, 5, 5}, 1));
  ASSERT_TRUE(nothing);
  EXPECT_TRUE(nothing->empty());
  auto listed = select_triangles(cube, Selection::indices({7, 1, 1}, {{3, 5}}));
  ASSERT_TRUE(listed);
  EXPECT_EQ(*listed, (std::vector<std::uint32_t>{1, 3, 4, 7}));

  // Looking at the cube from +z: the frustum holds all of it; only the z = 1 face faces the eye.
  FrustumSelection f;
  f.eye = {0.5, 0.5, 5};
  f.direction = {0, 0, -1};
  f.fov_y_degrees = 60;
  f.far = 10;
  auto seen = select_triangles(cube, Selection::frustum(f));
  ASSERT_TRUE(seen);
  EXPECT_EQ(seen->size(), 12u);
  f.front_facing_only = true;
  auto front = select_triangles(cube, Selection::frustum(f));
  ASSERT_TRUE(front);
  ASSERT_EQ(front->size(), 2u);
  for (std::uint32_t t : *front) {
    for (std::uint32_t v : cube.triangles[t]) EXPECT_EQ(cube.vertices[v].z, 1.0);
  }
  // Too far: beyond `far`.
  f.front_facing_only = false;
  f.far = 3;
  auto none = select_triangles(cube, Selection::frustum(f));
  ASSERT_TRUE(none);
  EXPECT_TRUE(none->empty());
}

TEST(Selection, BoxAndComplementSumToTheWholeModel) {
  const TriangleMesh knight = load_knight();
  ASSERT_FALSE(knight.triangles.empty());
  const BoundingBox bbox = bounding_box(knight);
  auto frame = ModelFrame::around(bbox);
  ASSERT_TRUE(frame);
  // A box around part of the model (a non-round split, so no centroid sits on its faces).
  BoxSelection half{bbox.min - Vec3{1, 1, 1}, bbox.max + Vec3{1, 1, 1}};
  half.max.x = bbox.min.x + 0.4137 * (bbox.max.x - bbox.min.x);
  auto in_box = select_triangles(knight, Selection::box(half.min, half.max));
  ASSERT_TRUE(in_box);
  ASSERT_GT(in_box->size(), 50u);
  ASSERT_LT(in_box->size(), knight.triangles.size() - 50);
  const auto rest = complement(*in_box, knight.triangles.size());
  auto rest_selected = select_triangles(knight, Selection::indices(rest));
  ASSERT_TRUE(rest_selected);
  const double error = partition_error(knight, *frame, whole_of(knight, *frame), {*in_box, *rest_selected});
  std::printf("[ selection ] box + complement: max |sum - whole| / (V/L^3) = %.2e\n", error);
  EXPECT_LE(error, 1e-13);
}

TEST(Selection, FrustumHalvesSumToTheWholeModel) {
  const TriangleMesh knight = load_knight();
  ASSERT_FALSE(knight.triangles.empty());
  const BoundingBox bbox = bounding_box(knight);
  auto frame = ModelFrame::around(bbox);
  ASSERT_TRUE(frame);
  const Vec3 c = bbox.centre();
  const double r = norm(bbox.extent());
  // Two frusta from one eye, splitting the view at the vertical plane through the eye and the
  // model's centre: the left one looks 20° to one side, the right one 20° to the other, each
  // 40° wide, so together they cover ±40° horizontally without overlap.
  const double kPi = 3.14159265358979323846;
  const double half_angle = 20 * kPi / 180;
  FrustumSelection left;
  left.eye = c + Vec3{0, 0, 3 * r};
  left.up = {0, 1, 0};
  left.fov_y_degrees = 120;
  left.aspect = std::tan(half_angle) / std::tan(60 * kPi / 180);
  left.near = 0.1 * r;
  left.far = 10 * r;
  FrustumSelection right = left;
  left.direction = {-std::sin(half_angle), 0, -std::cos(half_angle)};
  right.direction = {std::sin(half_angle), 0, -std::cos(half_angle)};
  auto a = select_triangles(knight, Selection::frustum(left));
  auto b = select_triangles(knight, Selection::frustum(right));
  ASSERT_TRUE(a && b);
  std::vector<std::uint32_t> both;
  std::set_intersection(a->begin(), a->end(), b->begin(), b->end(), std::back_inserter(both));
  // A centroid exactly on the shared plane would be in both halves; drop it from one.
  std::vector<std::uint32_t> b_only;
  std::set_difference(b->begin(), b->end(), both.begin(), both.end(), std::back_inserter(b_only));
  ASSERT_GT(a->size(), 50u);
  ASSERT_GT(b_only.size(), 50u);
  ASSERT_EQ(a->size() + b_only.size(), knight.triangles.size()) << "the two frusta must cover the model";
  const Whole whole = whole_of(knight, *frame);
  const double error = partition_error(knight, *frame, whole, {*a, b_only});
  std::printf("[ selection ] frustum halves: max |sum - whole| / (V/L^3) = %.2e (%zu + %zu triangles)\n", error,
              a->size(), b_only.size());
  EXPECT_LE(error, 1e-13);

  // Front-facing and back-facing triangles of one frustum holding the whole model.
  FrustumSelection wide = left;
  wide.direction = {0, 0, -1};
  wide.aspect = 1;
  wide.front_facing_only = true;
  auto front = select_triangles(knight, Selection::frustum(wide));
  ASSERT_TRUE(front);
  ASSERT_GT(front->size(), 50u);
  const double error2 = partition_error(knight, *frame, whole, {*front, complement(*front, knight.triangles.size())});
  EXPECT_LE(error2, 1e-13);
}

TEST(Selection, SphereShellsPartitionTheModel) {
  const TriangleMesh knight = load_knight();
  ASSERT_FALSE(knight.triangles.empty());
  const BoundingBox bbox = bounding_box(knight);
  auto frame = ModelFrame::around(bbox);
  ASSERT_TRUE(frame);
  auto inner = select_triangles(knight, Selection::sphere(bbox.centre(), 0.3137 * norm(bbox.extent())));
  ASSERT_TRUE(inner);
  ASSERT_GT(inner->size(), 50u);
  EXPECT_LE(partition_error(knight, *frame, whole_of(knight, *frame), {*inner, complement(*inner, knight.triangles.size())}),
            1e-13);
}

TEST(Selection, AllTrianglesEqualTheWholeModel) {
  const TriangleMesh knight = load_knight();
  ASSERT_FALSE(knight.triangles.empty());
  auto frame = ModelFrame::around(bounding_box(knight));
  ASSERT_TRUE(frame);
  const auto count = static_cast<std::uint32_t>(knight.triangles.size());
  auto listed = select_triangles(knight, Selection::range(0, count));
  ASSERT_TRUE(listed);
  ASSERT_EQ(listed->size(), knight.triangles.size());
  const auto ks = wavenumbers_up_to(kPartitionBands);
  const ExactTransform whole(knight);  // its own apex: the exact centre, which is the frame's
  const auto expected = fourier_coefficients(whole, *frame, ks);
  const auto got = coefficients_of(knight, *listed, *frame, ks);
  const double l = frame->period();
  const double scale = whole.volume() / (l * l * l);
  for (std::size_t i = 0; i < ks.size(); ++i) EXPECT_LE(std::abs(got[i] - expected[i]), 1e-13 * scale);
  // A model source that selects every triangle is keyed as the whole model.
  auto mesh = std::make_shared<const TriangleMesh>(knight);
  auto source = make_model_source(mesh, *frame, Selection::range(0, count));
  ASSERT_TRUE(source);
  EXPECT_EQ(source->selection_hash, "all");
  EXPECT_EQ(source->triangles, nullptr);
  auto partial = make_model_source(mesh, *frame, Selection::range(0, count - 1));
  ASSERT_TRUE(partial);
  EXPECT_EQ(partial->selection_hash, selection_hash(Selection::range(0, count - 1)));
  ASSERT_NE(partial->triangles, nullptr);
  EXPECT_EQ(partial->triangles->size(), knight.triangles.size() - 1);
  EXPECT_EQ(source->content_hash, content_hash(knight));
}

// The final mesh of a selection: its triangles alone, only the vertices they use, in order.
TEST(Selection, SelectedTrianglesKeepOnlyTheirVerticesAndOrientation) {
  const TriangleMesh knight = test::reference_mesh("knight-1k.ply");
  const std::vector<std::uint32_t> picked = {2, 3, 40, 41, 42, 700};
  const TriangleMesh part = selected_triangles(knight, picked);
  ASSERT_EQ(part.triangles.size(), picked.size());
  EXPECT_EQ(chihat::test::canonical_faces(part), chihat::test::canonical_faces(knight, picked));
  // The first triangle's corners come first, in its order; every vertex is used.
  for (std::size_t c = 0; c < 3; ++c) EXPECT_EQ(part.triangles[0][c], c);
  std::vector<bool> used(part.vertices.size());
  for (const Triangle& t : part.triangles) {
    for (const std::uint32_t v : t) used[v] = true;
  }
  EXPECT_TRUE(std::all_of(used.begin(), used.end(), [](bool u) { return u; }));
  EXPECT_LE(part.vertices.size(), 3 * picked.size());
  EXPECT_TRUE(selected_triangles(knight, {}).triangles.empty());
}

TEST(SelectionText, ParsesEveryKindAndRejectsGarbage) {
  auto all = parse_selection_text("", 10);
  ASSERT_TRUE(all.ok());
  EXPECT_TRUE(all->is_all());
  auto runs = parse_selection_text("indices:0..10,12,20..22", 10);
  ASSERT_TRUE(runs.ok());
  EXPECT_EQ(canonical_text(*runs), "indices:0..10,12..13,20..22");
  auto box = parse_selection_text("box:0,0,0,1,1,0.5", 10);
  ASSERT_TRUE(box.ok());
  EXPECT_EQ(box->kind(), Selection::Kind::kBox);
  auto sphere = parse_selection_text("sphere:0.5,0.5,0.5,0.25", 10);
  ASSERT_TRUE(sphere.ok());
  EXPECT_EQ(sphere->kind(), Selection::Kind::kSphere);
  auto frustum = parse_selection_text("frustum:0,0,5,0,0,-1,0,1,0,60,1,0.1,10,front=1", 10);
  ASSERT_TRUE(frustum.ok());
  EXPECT_TRUE(frustum->frustum_selection().front_facing_only);
  for (const char* bad : {"box:1,2", "sphere:0,0,0,nan", "indices:5..2", "indices:x", "cone:1", "box", "box:1,2,3,4,5,inf"}) {
    EXPECT_FALSE(parse_selection_text(bad, 10).ok()) << bad;
  }
  // The canonical text of every kind parses back to the same selection.
  for (const auto* s : {&*runs, &*box, &*sphere, &*frustum}) {
    auto again = parse_selection_text(canonical_text(*s), 10);
    ASSERT_TRUE(again.ok()) << canonical_text(*s);
    EXPECT_EQ(selection_hash(*again), selection_hash(*s));
  }
  auto too_many = parse_selection_text("indices:1,2,3,4", 3);
  ASSERT_FALSE(too_many.ok());
  EXPECT_EQ(too_many.error().code, ErrorCode::kLimit);
}

}  // namespace
}  // namespace chihat
