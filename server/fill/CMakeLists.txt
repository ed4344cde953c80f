# chihat-fill: a model's bands computed on MPI ranks and written into a server's cache directory
# (docs/scaling.md). Built only when MPI is found (Debian: libopenmpi-dev, openmpi-bin; scripts/setup).
# chihat_fill_plan holds the MPI-free parts (split, engine choice, partial bands); only main.cpp
# includes mpi.h.
find_package(MPI COMPONENTS CXX)
if(NOT MPI_CXX_FOUND)
  message(STATUS "chihat-fill: MPI not found, not built")
  return()
endif()

add_library(chihat_fill_plan STATIC fill_plan.cpp)
add_library(chihat::fill_plan ALIAS chihat_fill_plan)
target_include_directories(chihat_fill_plan PUBLIC ${CMAKE_CURRENT_SOURCE_DIR}/..)
target_link_libraries(chihat_fill_plan PUBLIC chihat::common PRIVATE chihat::warnings)

add_executable(chihat-fill main.cpp)
target_link_libraries(chihat-fill PRIVATE chihat::fill_plan MPI::MPI_CXX CLI11::CLI11 TBB::tbb chihat::warnings)
# --redis: the replicas' shared band store (server/store/), when hiredis is found.
if(TARGET chihat_server_store)
  target_link_libraries(chihat-fill PRIVATE chihat::server_store)
  target_compile_definitions(chihat-fill PRIVATE CHIHAT_HAVE_REDIS=1)
endif()
install(TARGETS chihat-fill RUNTIME DESTINATION bin)
