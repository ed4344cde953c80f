# chihat::common — math, mesh and transform core. No sockets, no logging sinks, no globals.
add_library(chihat_common
  src/result.cpp
  src/mesh.cpp
  src/mesh_io.cpp
  src/mesh_check.cpp
  src/divided_difference.cpp
  src/exact_transform.cpp
  src/model_frame.cpp
  src/exact_frame_engine.cpp
  src/bands.cpp
  src/band_codec.cpp
  src/content_hash.cpp
  src/selection.cpp
  src/coefficient_cache.cpp
  src/mesh_edit.cpp
)
add_library(chihat::common ALIAS chihat_common)
target_include_directories(chihat_common PUBLIC ${CMAKE_CURRENT_SOURCE_DIR}/include)
target_link_libraries(chihat_common PUBLIC TBB::tbb Threads::Threads PRIVATE Boost::headers chihat::warnings)

add_subdirectory(tools)
