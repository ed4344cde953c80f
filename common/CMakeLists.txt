# chihat::common — math, mesh and transform core. No sockets, no logging sinks, no globals.
add_library(chihat_common
  src/result.cpp
  src/mesh.cpp
  src/mesh_io.cpp
  src/atomic_file.cpp
  src/mesh_check.cpp
  src/divided_difference.cpp
  src/exact_transform.cpp
  src/model_frame.cpp
  src/exact_frame_engine.cpp
  src/bands.cpp
  src/band_codec.cpp
  src/triangle_quadrature.cpp
  src/nufft.cpp
  src/spectrum_engine.cpp
  src/content_hash.cpp
  src/selection.cpp
  src/selection_text.cpp
  src/coefficient_cache.cpp
  src/mesh_edit.cpp
  src/reconstruction.cpp
  src/isosurface.cpp
  src/mesh_distance.cpp
  src/band_file.cpp
  src/transfer.cpp
)
add_library(chihat::common ALIAS chihat_common)
# The exact engine's kernels are written as a*b + c expressions that must become FMAs (half the
# instructions); -std=c++20 alone turns contraction off.
set_source_files_properties(src/exact_frame_engine.cpp PROPERTIES COMPILE_OPTIONS -ffp-contract=fast)
target_include_directories(chihat_common PUBLIC ${CMAKE_CURRENT_SOURCE_DIR}/include)
target_link_libraries(chihat_common PUBLIC TBB::tbb Threads::Threads PRIVATE Boost::headers chihat::warnings)

# FFTW is an implementation detail (inverse FFT of the reconstruction, NUFFT of the spectrum
# engine); linked PRIVATE, which CMake still propagates to consumers of the static library.
target_link_libraries(chihat_common PRIVATE ${FFTW3_THREADS_LIBRARY} PkgConfig::FFTW3)

add_subdirectory(tools)
