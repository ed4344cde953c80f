# chihat_viewer_tests: chihat-view under xvfb-run against a real chihat-server child process
# (screenshots decoded with stb_image) and offline. Added by tests/CMakeLists.txt only when the
# chihat-view target exists; skipped with a message when xvfb-run is missing.
find_program(CHIHAT_XVFB_RUN xvfb-run)
if(NOT CHIHAT_XVFB_RUN)
  message(STATUS "chihat_viewer_tests: skipped, xvfb-run not found (xvfb and xauth: scripts/setup --with-viewer)")
  return()
endif()
include(GoogleTest)
pkg_check_modules(VIEWER_TEST_STB REQUIRED IMPORTED_TARGET stb)
add_executable(chihat_viewer_tests viewer_test.cpp)
target_include_directories(chihat_viewer_tests PRIVATE ${PROJECT_SOURCE_DIR}/tests)
target_link_libraries(chihat_viewer_tests PRIVATE chihat_viewer_core PkgConfig::VIEWER_TEST_STB GTest::gtest
                                                  GTest::gtest_main chihat::test_support chihat::warnings)
target_compile_definitions(chihat_viewer_tests PRIVATE
  CHIHAT_TEST_DATA_DIR="${CMAKE_CURRENT_SOURCE_DIR}/../data"
  CHIHAT_SERVER_PATH="$<TARGET_FILE:chihat-server>"
  CHIHAT_VIEW_PATH="$<TARGET_FILE:chihat-view>"
  CHIHAT_XVFB_RUN="${CHIHAT_XVFB_RUN}"
  CHIHAT_LSAN_SUPPRESSIONS="${CMAKE_CURRENT_SOURCE_DIR}/lsan.supp")
add_dependencies(chihat_viewer_tests chihat-view chihat-server)
gtest_discover_tests(chihat_viewer_tests DISCOVERY_TIMEOUT 60 PROPERTIES TIMEOUT 120 LABELS viewer)
message(STATUS "chihat_viewer_tests: registered (label viewer, xvfb-run ${CHIHAT_XVFB_RUN})")
