# chihat_client_tests: the client library's pure parts, StreamClient against chihat-server (a
# child process on an ephemeral port) and a fake hostile WebSocket server, and chihat-client as
# a process.
add_executable(chihat_client_tests
  text_forms_test.cpp
  stream_client_test.cpp
  cli_test.cpp
)
target_link_libraries(chihat_client_tests PRIVATE chihat::client_core chihat::proto Boost::headers
                                                  nlohmann_json::nlohmann_json GTest::gtest GTest::gtest_main
                                                  chihat::test_support chihat::warnings)
target_include_directories(chihat_client_tests PRIVATE ${PROJECT_SOURCE_DIR}/tests)
target_compile_definitions(chihat_client_tests PRIVATE
  CHIHAT_TEST_DATA_DIR="${PROJECT_SOURCE_DIR}/tests/data"
  CHIHAT_SERVER_PATH="$<TARGET_FILE:chihat-server>"
  CHIHAT_CLIENT_PATH="$<TARGET_FILE:chihat-client>")
add_dependencies(chihat_client_tests chihat-server chihat-client)
gtest_discover_tests(chihat_client_tests DISCOVERY_TIMEOUT 60 PROPERTIES TIMEOUT 180 LABELS client)
