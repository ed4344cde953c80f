# chihat::base — values and helpers every layer uses: Vec3, Result/Error, text parsing, hashing,
# little-endian byte I/O, atomic file writes. Depends on nothing of chihat.
add_library(chihat_base
  src/result.cpp
  src/sha1.cpp
  src/atomic_file.cpp
)
add_library(chihat::base ALIAS chihat_base)
target_include_directories(chihat_base PUBLIC ${CMAKE_CURRENT_SOURCE_DIR}/include)
# Boost.Endian is used by the public byte_io.hpp; Boost.UUID's SHA-1 only inside sha1.cpp.
target_link_libraries(chihat_base PUBLIC Threads::Threads Boost::headers PRIVATE chihat::warnings)
