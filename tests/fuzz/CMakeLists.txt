# libFuzzer targets (CHIHAT_BUILD_FUZZ, clang only; the top-level CMakeLists instruments every
# library with -fsanitize=fuzzer-no-link,address,undefined). scripts/fuzz builds and runs them;
# chihat_fuzz_seeds writes their seed corpora. See docs/RELIABILITY.md, "Fuzzing".
set(CHIHAT_FUZZ_TARGETS)

function(chihat_fuzz_target name source)
  add_executable(${name} ${source})
  target_link_libraries(${name} PRIVATE ${ARGN} chihat::warnings)
  target_compile_definitions(${name} PRIVATE CHIHAT_FUZZ_DATA_DIR="${PROJECT_SOURCE_DIR}/tests/data")
  target_link_options(${name} PRIVATE -fsanitize=fuzzer)
  set(CHIHAT_FUZZ_TARGETS ${CHIHAT_FUZZ_TARGETS} ${name} PARENT_SCOPE)
endfunction()

# One target per format; the ascii/binary pairs share the reader's entry point and differ in
# their seed corpora (the reader picks the variant from the header, as for a real file).
foreach(variant obj:kObj off:kOff ply_ascii:kPly ply_binary:kPly stl_ascii:kStl stl_binary:kStl)
  string(REPLACE ":" ";" parts ${variant})
  list(GET parts 0 suffix)
  list(GET parts 1 format)
  chihat_fuzz_target(fuzz_mesh_${suffix} fuzz_mesh.cpp chihat::server_core)
  target_compile_definitions(fuzz_mesh_${suffix} PRIVATE CHIHAT_FUZZ_FORMAT=${format})
endforeach()
chihat_fuzz_target(fuzz_client_message fuzz_client_message.cpp chihat::server_core)
chihat_fuzz_target(fuzz_http fuzz_http.cpp chihat::server_core nlohmann_json::nlohmann_json)
chihat_fuzz_target(fuzz_band_decode fuzz_band_decode.cpp chihat::server_core)
chihat_fuzz_target(fuzz_server_message fuzz_server_message.cpp chihat::server_core)
chihat_fuzz_target(fuzz_catalog_record fuzz_catalog_record.cpp chihat::server_core)
chihat_fuzz_target(fuzz_draco fuzz_draco.cpp chihat::server_core)
target_include_directories(fuzz_draco PRIVATE ${PROJECT_SOURCE_DIR}/tests)

add_executable(chihat_fuzz_seeds make_seeds.cpp)
target_link_libraries(chihat_fuzz_seeds PRIVATE chihat::server_core chihat::warnings)
target_include_directories(chihat_fuzz_seeds PRIVATE ${PROJECT_SOURCE_DIR}/tests)
target_compile_definitions(chihat_fuzz_seeds PRIVATE CHIHAT_FUZZ_DATA_DIR="${PROJECT_SOURCE_DIR}/tests/data")

add_custom_target(chihat_fuzz DEPENDS ${CHIHAT_FUZZ_TARGETS} chihat_fuzz_seeds)
