# Benchmark programs: each prints a table with its baseline measured in the same run.
add_executable(exact_bench exact_bench.cpp)
target_link_libraries(exact_bench PRIVATE chihat::common chihat::warnings)
target_compile_definitions(exact_bench PRIVATE CHIHAT_SOURCE_DIR="${PROJECT_SOURCE_DIR}")

add_executable(band_bytes band_bytes.cpp)
target_link_libraries(band_bytes PRIVATE chihat::common chihat::warnings)
target_compile_definitions(band_bytes PRIVATE CHIHAT_SOURCE_DIR="${PROJECT_SOURCE_DIR}")

add_executable(cache_bench cache_bench.cpp)
target_link_libraries(cache_bench PRIVATE chihat::common chihat::warnings)
target_compile_definitions(cache_bench PRIVATE CHIHAT_SOURCE_DIR="${PROJECT_SOURCE_DIR}")

add_executable(recon_bench recon_bench.cpp)
target_link_libraries(recon_bench PRIVATE chihat::common chihat::warnings)
target_compile_definitions(recon_bench PRIVATE CHIHAT_SOURCE_DIR="${PROJECT_SOURCE_DIR}")

# The figures of docs/reconstruction.md (docs/make_figures.sh); needs zlib for PNG.
find_package(ZLIB)
if(ZLIB_FOUND)
  add_executable(lod_figures lod_figures.cpp)
  target_link_libraries(lod_figures PRIVATE chihat::common ZLIB::ZLIB chihat::warnings)
  target_compile_definitions(lod_figures PRIVATE CHIHAT_SOURCE_DIR="${PROJECT_SOURCE_DIR}")
endif()

# Concurrent WebSocket streams against chihat-server on loopback (docs/server.md).

if(TARGET chihat-server)

  add_executable(load_gen load_gen.cpp)

  target_link_libraries(load_gen PRIVATE chihat::proto Boost::headers Threads::Threads chihat::warnings)

  target_compile_definitions(load_gen PRIVATE CHIHAT_SOURCE_DIR="${PROJECT_SOURCE_DIR}"

                                              CHIHAT_SERVER_PATH="$<TARGET_FILE:chihat-server>")

  add_dependencies(load_gen chihat-server)

endif()

# The full-spectrum engine against the paper's per-tetrahedron formula, voxels + FFT and the

# exact engine (docs/PERFORMANCE.md). Uses FFTW directly for the voxel baseline.

add_executable(spectrum_bench spectrum_bench.cpp)

target_link_libraries(spectrum_bench PRIVATE chihat::common PkgConfig::FFTW3 chihat::warnings)

target_compile_definitions(spectrum_bench PRIVATE CHIHAT_SOURCE_DIR="${PROJECT_SOURCE_DIR}")

# End to end on loopback: connect to first level of detail and to band 32 (docs/client.md).
if(TARGET chihat-server AND TARGET chihat_client_core)
  add_executable(stream_bench stream_bench.cpp)
  target_link_libraries(stream_bench PRIVATE chihat::client_core chihat::warnings)
  target_compile_definitions(stream_bench PRIVATE CHIHAT_SOURCE_DIR="${PROJECT_SOURCE_DIR}"
                                                  CHIHAT_SERVER_PATH="$<TARGET_FILE:chihat-server>")
  add_dependencies(stream_bench chihat-server)
endif()
