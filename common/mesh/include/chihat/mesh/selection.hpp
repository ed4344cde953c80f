#pragma once
// Selection: a subset of a mesh's triangles, described by value so it can be named in a cache
// key and sent over the wire. Kinds:
//  - all:     every triangle (the whole model);
//  - indices: explicit triangle indices and half-open ranges [begin, end) of them;
//  - box:     triangles whose centroid lies in the closed axis-aligned box [min, max];
//  - sphere:  triangles whose centroid lies in the closed ball |x - centre| <= radius;
//  - frustum: triangles whose centroid lies in a perspective view frustum (inclusive planes),
//             optionally only those facing the eye.
// Positions, radii and distances are in mesh units (the mesh's own coordinates).
//
// The fan of a selection (exact_transform.hpp) is an open surface's transform; the selections
// of a partition of the triangles, fanned from one apex, sum to the whole solid.
//
// Thread safety: plain value type; free functions share no state.
// Complexity: select_triangles O(T) for regions, O(n log n) for n explicit indices/ranges;
// canonical_text O(n log n); selection_hash O(n log n).

#include <cstddef>
#include <cstdint>
#include <span>
#include <string>
#include <string_view>
#include <utility>
#include <variant>
#include <vector>

#include "chihat/mesh/mesh.hpp"
#include "chihat/base/result.hpp"
#include "chihat/base/vec3.hpp"

namespace chihat {

// Default bound on explicit items (indices plus ranges) in one selection, checked before any
// work proportional to them.
inline constexpr std::size_t kMaxSelectionIndices = 1'000'000;

struct SelectionOptions {
  std::size_t max_indices = kMaxSelectionIndices;
};

struct IndexRange {
  std::uint32_t begin = 0;  // first index
  std::uint32_t end = 0;    // one past the last; begin < end required
};

struct IndexSelection {
  std::vector<std::uint32_t> indices;  // any order, repeats allowed
  std::vector<IndexRange> ranges;      // any order, overlaps allowed
};

struct BoxSelection {
  Vec3 min{}, max{};  // min <= max componentwise
};

struct SphereSelection {
  Vec3 centre{};
  double radius = 0;  // >= 0
};

struct FrustumSelection {
  Vec3 eye{};
  Vec3 direction{0, 0, -1};   // view direction, non-zero (need not be unit)
  Vec3 up{0, 1, 0};           // not parallel to direction
  double fov_y_degrees = 60;  // vertical field of view, in (0, 180)
  double aspect = 1;          // width / height, > 0
  double near = 0;            // distances along direction from the eye, 0 <= near < far
  double far = 1;
  bool front_facing_only = false;  // keep only triangles whose outward normal faces the eye
};

class Selection {
 public:
  enum class Kind { kAll, kIndices, kBox, kSphere, kFrustum };

  Selection() = default;  // all
  static Selection all() { return {}; }
  static Selection indices(std::vector<std::uint32_t> indices, std::vector<IndexRange> ranges = {});
  static Selection range(std::uint32_t begin, std::uint32_t end) { return indices({}, {{begin, end}}); }
  static Selection box(Vec3 min, Vec3 max) { return Selection(BoxSelection{min, max}); }
  static Selection sphere(Vec3 centre, double radius) { return Selection(SphereSelection{centre, radius}); }
  static Selection frustum(const FrustumSelection& f) { return Selection(f); }

  Kind kind() const { return static_cast<Kind>(shape_.index()); }
  bool is_all() const { return kind() == Kind::kAll; }
  // The description; valid only for the matching kind.
  const IndexSelection& index_selection() const { return std::get<IndexSelection>(shape_); }
  const BoxSelection& box_selection() const { return std::get<BoxSelection>(shape_); }
  const SphereSelection& sphere_selection() const { return std::get<SphereSelection>(shape_); }
  const FrustumSelection& frustum_selection() const { return std::get<FrustumSelection>(shape_); }

 private:
  struct AllTag {};
  using Shape = std::variant<AllTag, IndexSelection, BoxSelection, SphereSelection, FrustumSelection>;
  template <class S>
  explicit Selection(S s) : shape_(std::move(s)) {}
  Shape shape_{AllTag{}};
};

// Checks the mesh-independent parameters: finite numbers, min <= max, radius >= 0, fov in
// (0, 180), aspect > 0, 0 <= near < far, a usable direction/up pair, non-empty ranges, the
// item limit (kLimit). Errors are kInvalidArgument unless stated.
Result<bool> validate(const Selection& selection, const SelectionOptions& options = {});

// The selected triangle indices, sorted and unique. Validates as above, plus indices and ranges
// within the mesh's triangle count (kInvalidArgument) and the triangles' vertex indices
// (kInvalidMesh). O(T) for regions, O(n log n) for explicit items.
Result<std::vector<std::uint32_t>> select_triangles(const TriangleMesh& mesh, const Selection& selection,
                                                    const SelectionOptions& options = {});

// The selected triangles (indices assumed valid: select_triangles' output) alone, with only the
// vertices they use (renumbered in order of first use; triangles in the given order, orientation
// kept): a selection's own surface, e.g. the final mesh of a selection's stream. O(V + S).
TriangleMesh selected_triangles(const TriangleMesh& mesh, std::span<const std::uint32_t> triangles);

// The selected triangles (indices assumed valid: select_triangles' output) closed into a surface
// without boundary: each boundary edge a→b of the selection (net count of its directed edges,
// so shared edges cancel) gets a cone triangle (apex, b, a), |net| times. The result holds only the
// vertices used (renumbered, order kept) plus `apex` as the last vertex. Its fan from `apex`
// equals the selection's fan (the cones' tetrahedra are flat), and it is closed, so the
// surface-form engines (ExactFrameEngine) compute a selection's coefficients; it may be
// self-intersecting and is non-manifold at the apex, which they do not mind. O(S log S).
TriangleMesh close_selection(const TriangleMesh& mesh, std::span<const std::uint32_t> triangles, Vec3 apex);

// Canonical text, equal for selections that describe the same thing in the same way:
//   "all"
//   "indices:" then comma-separated half-open runs "a..b" — indices and ranges merged, sorted,
//              adjacent/overlapping runs joined (so order, repeats and splitting don't matter)
//   "box:minx,miny,minz,maxx,maxy,maxz"
//   "sphere:cx,cy,cz,r"
//   "frustum:eye,eye,eye,dir,dir,dir,up,up,up,fov,aspect,near,far,front=0|1"
// Numbers are printed with %.17g (exact round trip); -0 is printed as 0. Regions are not
// normalised further (a scaled direction is a different text). O(n log n).
std::string canonical_text(const Selection& selection);

// "all" for Selection::all(); otherwise the SHA-1 (40 hex digits) of canonical_text. Stable
// across runs, hosts and releases with the same canonical form.
std::string selection_hash(const Selection& selection);

// Parses the text form canonical_text writes (also the server's `selection=` query parameter and
// chihat-client's --selection):
//   all | indices:RUN[,RUN...] with RUN = a or a..b (half-open) |
//   box:minx,miny,minz,maxx,maxy,maxz | sphere:cx,cy,cz,r |
//   frustum:ex,ey,ez,dx,dy,dz,ux,uy,uz,fov,aspect,near,far[,front=0|1]
// An empty text is all. Numbers must be finite. More than `max_index_runs` runs is kLimit; any
// other problem kInvalidArgument naming the part that is wrong. The result is not validate()d
// (callers apply their own limits). O(length).
Result<Selection> parse_selection_text(std::string_view text, std::size_t max_index_runs);

}  // namespace chihat
