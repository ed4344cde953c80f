# One test executable per library layer; ctest runs each GoogleTest case as its own test. The
# tests of common/ mirror its folders (tests/common/<folder>/); helpers shared by every test
# executable live in tests/support/ (included as "support/...").
include(GoogleTest)
add_subdirectory(support)

add_executable(chihat_tests
  common/exact/divided_difference_test.cpp
  common/exact/exact_transform_test.cpp
  common/exact/reference_vectors_test.cpp
  common/exact/model_frame_test.cpp
  common/mesh/mesh_io_test.cpp
  common/mesh/mesh_io_bad_input_test.cpp
  common/mesh/mesh_check_test.cpp
  common/mesh/solid_check_test.cpp
  common/tools/tool_test.cpp
  common/mesh/openmesh_crosscheck_test.cpp
  common/exact/exact_frame_engine_test.cpp
  common/bands/bands_test.cpp
  proto/proto_test.cpp
  proto/wire_test.cpp
  common/mesh/selection_test.cpp
  common/store/band_planner_test.cpp
  common/store/coefficient_cache_test.cpp
  common/store/mesh_edit_test.cpp
  common/store/selection_surface_test.cpp
  common/recon/reconstruction_test.cpp
  common/recon/lod_test.cpp
  common/mesh/mesh_distance_test.cpp
  common/mesh/draco_codec_test.cpp
  common/bands/band_file_test.cpp
  common/base/hmac_test.cpp
  common/recon/transfer_test.cpp
  common/tools/recon_tool_test.cpp
  common/spectrum/spectrum_engine_test.cpp
  common/spectrum/nufft_test.cpp
  fuzz/fuzz_regression_test.cpp
)
target_link_libraries(chihat_tests PRIVATE chihat::common chihat::proto chihat::wire GTest::gtest GTest::gtest_main
                                           OpenMeshCore chihat::test_support chihat::warnings)
target_include_directories(chihat_tests PRIVATE ${CMAKE_CURRENT_SOURCE_DIR})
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
if(TARGET chihat-server AND NOT CHIHAT_SANITIZE)
  add_subdirectory(web)  # node and Chromium tests of the web viewer; none under the sanitizers
endif()

# The layering of docs/ARCHITECTURE.md: no include points up the order of common/'s folders,
# common/ knows nothing of the network side, server/ and client/ never include each other.
add_test(NAME LayeringCheck.IncludeOrder
         COMMAND ${CMAKE_COMMAND} -DROOT=${PROJECT_SOURCE_DIR} -P ${CMAKE_CURRENT_SOURCE_DIR}/layering/check_include_order.cmake)
# The check itself must find an upward include and a server -> client include in a fixture tree.
add_test(NAME LayeringCheck.CatchesUpwardInclude
         COMMAND ${CMAKE_COMMAND} -DROOT=${CMAKE_CURRENT_SOURCE_DIR}/layering/upward_include -DMIN_FILES=2
                 -P ${CMAKE_CURRENT_SOURCE_DIR}/layering/check_include_order.cmake)
set_tests_properties(LayeringCheck.CatchesUpwardInclude PROPERTIES
  PASS_REGULAR_EXPRESSION "upward.cpp: #include \"chihat/mesh/mesh.hpp\": common/base may include only.*client_include.cpp: #include \"chihat/client/stream_client.hpp\": server includes the client")
