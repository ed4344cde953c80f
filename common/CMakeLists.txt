# chihat::common — the pure core: math, meshes, transforms, bands, reconstruction, the coefficient
# store. No sockets, no logging sinks, no globals. One folder per concept, each its own static
# library whose dependencies point one way only (docs/ARCHITECTURE.md; scripts/check-includes
# fails on an include that points up the order, and the per-folder include roots make such an
# include fail to compile too):
#
#   base <- mesh <- exact <- spectrum <- bands <- recon
#                                   \        \
#                                    +-------- store
#
# chihat::common links them all, for programs that want the whole core.
# chihat_core_library(<folder> SOURCES ... PUBLIC <deps> [PRIVATE <deps>]): the static library
# chihat_<folder> (alias chihat::<folder>) of common/<folder>, its public headers under
# common/<folder>/include/chihat/<folder>/, built with the project's warnings.
function(chihat_core_library folder)
  cmake_parse_arguments(PARSE_ARGV 1 ARG "" "" "SOURCES;PUBLIC;PRIVATE")
  add_library(chihat_${folder} ${ARG_SOURCES})
  add_library(chihat::${folder} ALIAS chihat_${folder})
  target_include_directories(chihat_${folder} PUBLIC ${CMAKE_CURRENT_SOURCE_DIR}/include)
  target_link_libraries(chihat_${folder} PUBLIC ${ARG_PUBLIC} PRIVATE chihat::warnings ${ARG_PRIVATE})
endfunction()

add_subdirectory(base)
add_subdirectory(mesh)
add_subdirectory(exact)
add_subdirectory(spectrum)
add_subdirectory(bands)
add_subdirectory(recon)
add_subdirectory(store)

add_library(chihat_common INTERFACE)
add_library(chihat::common ALIAS chihat_common)
target_link_libraries(chihat_common INTERFACE chihat::recon chihat::store)

add_subdirectory(tools)
