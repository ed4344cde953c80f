// Cross-check of chihat's PLY reader against OpenMesh's on float32 files, where OpenMesh's
// float32 points are exact: both must give the same vertices and triangles.
// OpenMesh 9's property containers trip GCC 12's -Wmaybe-uninitialized at -O2 with sanitizers
// (inside OpenMesh's own templates, instantiated here); not ours to fix.
#pragma GCC diagnostic ignored "-Wmaybe-uninitialized"

#include <gtest/gtest.h>

#include <OpenMesh/Core/IO/MeshIO.hh>
#include <OpenMesh/Core/Mesh/TriMesh_ArrayKernelT.hh>

#include "chihat/mesh/mesh_io.hpp"
#include "support/test_support.hpp"

namespace chihat {
namespace {

using OpenMeshTri = OpenMesh::TriMesh_ArrayKernelT<>;

TEST(MeshOpenMeshCrossCheck, SameVerticesAndTrianglesAsOpenMesh) {
  for (const char* name : {"knight-1k.ply", "plate-holes-1k.ply", "spot-6k.ply"}) {
    const auto path = test::data_dir() / "reference" / name;
    auto ours = read_mesh(path);
    ASSERT_TRUE(ours) << ours.error().message;
    OpenMeshTri theirs;
    OpenMesh::IO::Options options;
    ASSERT_TRUE(OpenMesh::IO::read_mesh(theirs, path.string(), options)) << name;
    ASSERT_EQ(theirs.n_vertices(), ours->vertices.size()) << name;
    ASSERT_EQ(theirs.n_faces(), ours->triangles.size()) << name;
    for (auto vh : theirs.vertices()) {
      const auto p = theirs.point(vh);
      const Vec3 q = ours->vertices[static_cast<std::size_t>(vh.idx())];
      ASSERT_EQ(static_cast<double>(p[0]), q.x) << name << " vertex " << vh.idx();
      ASSERT_EQ(static_cast<double>(p[1]), q.y);
      ASSERT_EQ(static_cast<double>(p[2]), q.z);
    }
    for (auto fh : theirs.faces()) {
      const Triangle& t = ours->triangles[static_cast<std::size_t>(fh.idx())];
      int j = 0;
      for (auto vh : theirs.fv_range(fh)) {
        ASSERT_EQ(static_cast<std::uint32_t>(vh.idx()), t[static_cast<std::size_t>(j)]) << name << " face " << fh.idx();
        ++j;
      }
    }
  }
}

}  // namespace
}  // namespace chihat
