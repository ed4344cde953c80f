// The solid check (issue 21, item 4): meshes that make_solid accepts — closed, oriented,
// manifold — but whose winding number is not 0 or 1 everywhere are caught with a reason; real
// solids (one shell, disjoint shells, a cavity) pass.
#include <gtest/gtest.h>

#include <string>
#include <utility>

#include "chihat/mesh/mesh.hpp"
#include "chihat/mesh/mesh_check.hpp"
#include "chihat/mesh/solid_check.hpp"
#include "box_meshes.hpp"

namespace chihat {
namespace {

// An axis-aligned box, outward (or inward: a cavity's orientation).
TriangleMesh box(Vec3 lo, Vec3 hi, bool outward = true) { return outward ? test::box(lo, hi) : reversed(test::box(lo, hi)); }

TriangleMesh join(TriangleMesh a, const TriangleMesh& b) { return test::combined(std::move(a), b); }

// make_solid accepts each of the bad cases: the point of the check is what it sees beyond that.
SolidCheck checked(const TriangleMesh& mesh) {
  auto solid = make_solid(mesh, "case");
  EXPECT_TRUE(solid.ok()) << (solid ? "" : solid.error().message);
  return check_solid(solid ? solid->mesh : mesh);
}

const Vec3 kZero{0, 0, 0}, kOne{1, 1, 1};

TEST(SolidCheck, RealSolidsPass) {
  EXPECT_TRUE(checked(box(kZero, kOne)).ok());
  const SolidCheck apart = checked(join(box(kZero, kOne), box({2, 0, 0}, {3, 1, 1})));
  EXPECT_TRUE(apart.ok()) << apart.problems.front();
  EXPECT_EQ(apart.shells, 2u);
  // A cavity: an inward shell inside an outward one.
  const SolidCheck hollow = checked(join(box(kZero, {3, 3, 3}), box(kOne, {2, 2, 2}, false)));
  EXPECT_TRUE(hollow.ok()) << hollow.problems.front();
  // Three nested: a solid ball inside the cavity of a hollow one.
  const SolidCheck nested =
      checked(join(join(box(kZero, {5, 5, 5}), box(kOne, {4, 4, 4}, false)), box({2, 2, 2}, {3, 3, 3})));
  EXPECT_TRUE(nested.ok()) << nested.problems.front();
}

TEST(SolidCheck, TheSameShellTwiceIsCaught) {
  const SolidCheck twice = checked(join(box(kZero, kOne), box(kZero, kOne)));
  ASSERT_FALSE(twice.ok());
  EXPECT_NE(twice.problems.front().find("lies on another shell's surface: a duplicate shell"), std::string::npos)
      << twice.problems.front();
}

TEST(SolidCheck, InterpenetratingShellsAreCaught) {
  const SolidCheck through = checked(join(box(kZero, kOne), box({0.5, 0.5, 0.5}, {1.5, 1.5, 1.5})));
  ASSERT_FALSE(through.ok());
  EXPECT_NE(through.problems.front().find("cross: the surface passes through itself"), std::string::npos)
      << through.problems.front();
  EXPECT_GT(through.crossing_pairs, 0u);
}

TEST(SolidCheck, AnOutwardShellInsideAnotherIsCaught) {
  const SolidCheck inside = checked(join(box(kZero, {3, 3, 3}), box(kOne, {2, 2, 2})));
  ASSERT_FALSE(inside.ok());
  EXPECT_NE(inside.problems.front().find("lies inside another shell: the points inside it are counted 2 times"),
            std::string::npos)
      << inside.problems.front();
  // An inward shell outside everything: negative volume of its own.
  const SolidCheck stray = checked(join(box(kZero, kOne), box({2, 0, 0}, {2.5, 0.5, 0.5}, false)));
  ASSERT_FALSE(stray.ok());
  EXPECT_NE(stray.problems.front().find("faces inward (a cavity) but is not inside exactly one outer shell"),
            std::string::npos)
      << stray.problems.front();
}

TEST(SolidCheck, ASurfaceFoldedThroughItselfIsCaught) {
  // The corner (1, 1, 1) pushed through the bottom face (z = 0): still closed and oriented, with a
  // positive total volume, but its faces now cross the bottom.
  TriangleMesh folded = box(kZero, kOne);
  folded.vertices[6] = {0.6, 0.7, -0.8};
  const SolidCheck check = check_solid(folded);
  ASSERT_FALSE(check.ok());
  EXPECT_NE(check.problems.front().find("cross"), std::string::npos) << check.problems.front();
  auto error = require_solid(folded, "folded.off");
  ASSERT_FALSE(error.ok());
  EXPECT_EQ(error.error().code, ErrorCode::kInvalidMesh);
  EXPECT_EQ(error.error().message.rfind("folded.off: not a solid: triangles ", 0), 0u) << error.error().message;
}

}  // namespace
}  // namespace chihat
