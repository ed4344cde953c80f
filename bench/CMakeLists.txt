# Benchmark programs: each prints a table with its baseline measured in the same run. Every one
# parses its flags with CLI11 through bench/common/bench_cli.hpp (--help exits 0, a usage error
# 2); the ones that start chihat-server use the tests' ChildProcess (tests/support, no GoogleTest
# in it), built here too when the tests are not.
if(NOT TARGET chihat_test_support)
  add_subdirectory(${PROJECT_SOURCE_DIR}/tests/support ${CMAKE_CURRENT_BINARY_DIR}/test_support)
endif()

# chihat_bench_program(NAME SOURCES... LINK libraries...): one benchmark program.
function(chihat_bench_program name)
  cmake_parse_arguments(PARSE_ARGV 1 BENCH "" "" "SOURCES;LINK")
  add_executable(${name} ${BENCH_SOURCES})
  target_include_directories(${name} PRIVATE ${CMAKE_CURRENT_SOURCE_DIR}/common)
  target_link_libraries(${name} PRIVATE ${BENCH_LINK} CLI11::CLI11 chihat::warnings)
  target_compile_definitions(${name} PRIVATE CHIHAT_SOURCE_DIR="${PROJECT_SOURCE_DIR}")
endfunction()

chihat_bench_program(exact_bench SOURCES exact_bench.cpp LINK chihat::common)
chihat_bench_program(band_bytes SOURCES band_bytes.cpp LINK chihat::common)
chihat_bench_program(cache_bench SOURCES cache_bench.cpp LINK chihat::common chihat::test_support)
chihat_bench_program(recon_bench SOURCES recon_bench.cpp LINK chihat::common)
# Bytes against distance to the original per level: chihat's bands (float32, quantized16, with
# their Band-message framing) against Draco and meshoptimizer + Draco (docs/PERFORMANCE.md).
chihat_bench_program(bytes_quality SOURCES bytes_quality.cpp
                     LINK chihat::common chihat::wire meshoptimizer::meshoptimizer)
# The final mesh's Draco bytes and encode/decode times against binary PLY (docs/server.md).
chihat_bench_program(final_mesh_bench SOURCES final_mesh_bench.cpp LINK chihat::common)

# The figures of docs/reconstruction.md (docs/make_figures.sh); PNG through stb_image_write, as
# the viewer writes its screenshots.
pkg_check_modules(BENCH_STB QUIET IMPORTED_TARGET stb)
if(BENCH_STB_FOUND)
  chihat_bench_program(lod_figures SOURCES lod_figures.cpp LINK chihat::common PkgConfig::BENCH_STB)
endif()

# Concurrent WebSocket streams against chihat-server on loopback (docs/server.md).
if(TARGET chihat-server)
  chihat_bench_program(load_gen SOURCES load_gen.cpp load_gen_common.cpp load_gen_soak.cpp
                       LINK chihat::proto chihat::test_support Boost::headers Threads::Threads)
  target_compile_definitions(load_gen PRIVATE CHIHAT_SERVER_PATH="$<TARGET_FILE:chihat-server>")
  add_dependencies(load_gen chihat-server)
endif()

# A shared-store (Redis) band hit against a local disk hit (docs/scaling.md, "Replicas").
if(TARGET chihat_server_store)
  chihat_bench_program(shared_store_bench SOURCES shared_store_bench.cpp
                       LINK chihat::server_store chihat::test_support)
  target_include_directories(shared_store_bench PRIVATE ${PROJECT_SOURCE_DIR}/tests)
endif()

# The full-spectrum engine against the paper's per-tetrahedron formula, voxels + FFT and the
# exact engine (docs/PERFORMANCE.md). Uses FFTW directly for the voxel baseline.
chihat_bench_program(spectrum_bench SOURCES spectrum_bench.cpp LINK chihat::common PkgConfig::FFTW3)

# End to end on loopback: connect to first level of detail and to band 32 (docs/client.md).
if(TARGET chihat-server AND TARGET chihat_client_core)
  chihat_bench_program(stream_bench SOURCES stream_bench.cpp LINK chihat::client_core chihat::spectrum chihat::test_support)
  target_compile_definitions(stream_bench PRIVATE CHIHAT_SERVER_PATH="$<TARGET_FILE:chihat-server>")
  add_dependencies(stream_bench chihat-server)
endif()
