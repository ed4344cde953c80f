# chihat::exact — the exact transform: stable divided differences of exp, the tetrahedron fan
# (ExactTransform, any subset of triangles), the model frame, and the vectorised surface-form
# engine for closed meshes (ExactFrameEngine).
chihat_core_library(exact
  SOURCES
  src/divided_difference.cpp
  src/exact_transform.cpp
  src/model_frame.cpp
  src/exact_frame_engine.cpp
  PUBLIC chihat::mesh TBB::tbb
)
# The exact engine's kernels are written as a*b + c expressions that must become FMAs (half the
# instructions). GCC 12 contracts by default in C++ even with -std=c++20 (measured: a*b + c
# compiles to vfmadd with -mfma), but the kernels' accuracy analysis assumes it, so it is stated.
set_source_files_properties(src/exact_frame_engine.cpp PROPERTIES COMPILE_OPTIONS -ffp-contract=fast)
