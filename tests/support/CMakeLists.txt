# chihat_test_support: the compiled half of tests/support/ (child processes), shared by every test
# executable and by bench/ (no GoogleTest in it, so benchmark programs may link it). The
# header-only helpers next to it (temp_dir, test_support, ws_test_client) are included as
# "support/<name>.hpp" through the same include root, tests/.
add_library(chihat_test_support STATIC src/child_process.cpp)
target_include_directories(chihat_test_support PUBLIC ${PROJECT_SOURCE_DIR}/tests)
target_link_libraries(chihat_test_support PRIVATE chihat::warnings)
add_library(chihat::test_support ALIAS chihat_test_support)
