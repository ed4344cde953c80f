# One test executable per library layer; ctest runs each GoogleTest case as its own test.
include(GoogleTest)

add_executable(chihat_tests
  divided_difference_test.cpp
  exact_transform_test.cpp
  reference_vectors_test.cpp
  model_frame_test.cpp
  mesh_io_test.cpp
  mesh_check_test.cpp
  tool_test.cpp
  openmesh_crosscheck_test.cpp
  exact_frame_engine_test.cpp
  bands_test.cpp
  proto_test.cpp
  selection_test.cpp
  coefficient_cache_test.cpp
  mesh_edit_test.cpp
  reconstruction_test.cpp
  mesh_distance_test.cpp
  band_file_test.cpp
  transfer_test.cpp
  recon_tool_test.cpp
  spectrum_engine_test.cpp
  fuzz/fuzz_regression_test.cpp
)
target_link_libraries(chihat_tests PRIVATE chihat::common chihat::proto GTest::gtest GTest::gtest_main OpenMeshCore chihat::warnings)
target_compile_definitions(chihat_tests PRIVATE
  CHIHAT_TEST_DATA_DIR="${CMAKE_CURRENT_SOURCE_DIR}/data"
  CHIHAT_SHARED_DIR="${PROJECT_SOURCE_DIR}/../shared"
  CHIHAT_TOOL_PATH="$<TARGET_FILE:chihat>")
add_dependencies(chihat_tests chihat)
gtest_discover_tests(chihat_tests DISCOVERY_TIMEOUT 60 PROPERTIES TIMEOUT 300)
# The exact engine's narrower kernels (picked by CHIHAT_EXACT_ISA) against the fan on this machine.
foreach(isa baseline x86-64-v3)
  add_test(NAME ExactFrameEngine.KernelsFor.${isa} COMMAND chihat_tests --gtest_filter=ExactFrameEngine.*)
  set_tests_properties(ExactFrameEngine.KernelsFor.${isa} PROPERTIES ENVIRONMENT CHIHAT_EXACT_ISA=${isa} TIMEOUT 300)
endforeach()

if(TARGET chihat_server_core)
  add_subdirectory(server)
endif()
if(TARGET chihat_client_core)
  add_subdirectory(client)
endif()
if(TARGET chihat-view)
  add_subdirectory(viewer)
endif()
