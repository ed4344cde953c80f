#pragma once
// The solid check: does a closed, oriented, edge-manifold mesh (make_solid, mesh_check.hpp) bound
// each point of its solid exactly once? The exact transform integrates the winding number of the
// surface, so a mesh whose winding number reaches 2 (the same shell listed twice, a component
// inside or through another, a surface folded through itself) gives the transform of another
// function than the solid's indicator — without any local defect make_solid could see.
//
// Two tests, both hand-written (no CGAL: Debian 12's libcgal-dev depends on libboost-dev 1.74,
// which conflicts with the libboost1.81-dev this project needs; docs/mesh-input.md):
//  1. self-intersection: no two triangles cross — an edge of one piercing the other (endpoints
//     strictly on either side of its plane, through its interior or an edge) — found with a
//     uniform grid over the triangles' boxes;
//  2. nesting, by generalised winding numbers: with no crossings each shell (edge-connected
//     component) lies inside or outside each other one, and a point on shell S sees the winding
//     number w of the others, an integer. An outward shell needs w = 0, an inward one (a cavity)
//     w = 1; a point that sees a non-integer w lies on another shell (a duplicate, or shells that
//     touch over a face).
// Predicates are in doubles with a relative tolerance: configurations that only touch (within
// ~1e-10 of the triangles' size) are not counted as crossings; that errs on accepting.
// Complexity: O(T) expected for the grid (O(T²) worst case for pathological clustering), plus
// O(T) per pair of shells whose boxes overlap. Thread safety: a free function without state.

#include <cstddef>
#include <string>
#include <string_view>
#include <vector>

#include "chihat/base/result.hpp"
#include "chihat/mesh/mesh.hpp"

namespace chihat {

struct SolidCheck {
  std::size_t shells = 0;
  std::size_t crossing_pairs = 0;     // triangle pairs found crossing (counting stops at 1000)
  std::vector<std::string> problems;  // one line each; empty: the mesh bounds a solid once
  bool ok() const { return problems.empty(); }
};

// `mesh` must be closed and consistently oriented (make_solid's output).
SolidCheck check_solid(const TriangleMesh& mesh);

// check_solid as an error: kInvalidMesh "<name>: <first problem> (and N more)" when not ok.
Result<bool> require_solid(const TriangleMesh& mesh, std::string_view name);

}  // namespace chihat
