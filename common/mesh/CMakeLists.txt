# chihat::mesh — triangle meshes: reading and writing files, validation as a solid, edits,
# selections of triangles, content hashes, distances between meshes.
chihat_core_library(mesh
  SOURCES
  src/mesh.cpp
  src/mesh_io.cpp
  src/io/reader_support.cpp
  src/io/obj.cpp
  src/io/off.cpp
  src/io/ply_header.cpp
  src/io/ply.cpp
  src/io/stl.cpp
  src/mesh_check.cpp
  src/solid_check.cpp
  src/mesh_distance.cpp
  src/mesh_edit.cpp
  src/selection.cpp
  src/selection_text.cpp
  src/selection_closure.cpp
  src/content_hash.cpp
  src/draco_codec.cpp
  PUBLIC chihat::base TBB::tbb
  PRIVATE draco::draco
)
