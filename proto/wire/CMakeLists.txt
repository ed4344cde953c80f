# chihat::wire — every conversion between the chihat.v1 messages and the core types, both
# directions (server and client use the same functions), and the model-id rule.
# Include as "chihat/wire/<name>.hpp"; namespace chihat::wire.
add_library(chihat_wire STATIC
  src/codes.cpp
  src/selection.cpp
  src/model_info.cpp
  src/band.cpp
  src/final_mesh.cpp
)
add_library(chihat::wire ALIAS chihat_wire)
target_include_directories(chihat_wire PUBLIC ${CMAKE_CURRENT_SOURCE_DIR}/include)
target_link_libraries(chihat_wire PUBLIC chihat::proto chihat::common PRIVATE chihat::warnings)

# Boost.URL's compiled part (Debian 12 ships no libboost-url): <boost/url/src.hpp> in exactly
# one translation unit of any program, so server and client link this one library instead of
# each compiling it. Built without chihat::warnings: the code is Boost's.
add_library(chihat_boost_url STATIC src/boost_url.cpp)
add_library(chihat::boost_url ALIAS chihat_boost_url)
target_link_libraries(chihat_boost_url PUBLIC Boost::headers)
