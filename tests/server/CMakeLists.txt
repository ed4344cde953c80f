# chihat_server_tests: the server's core without sockets (core_test.cpp, stream_protocol_test.cpp) and the real server on
# 127.0.0.1:0 with Beast HTTP and WebSocket clients (server_test.cpp; the only TU with Beast's
# client side), plus one child-process run of chihat-server for SIGTERM.
add_executable(chihat_server_tests
  core_test.cpp
  stream_protocol_test.cpp
  server_test.cpp
  server_http_test.cpp
  server_lifecycle_test.cpp
  hostile_network_test.cpp
  hostile_http_test.cpp
  fairness_test.cpp
  config_file_test.cpp
  http_static_test.cpp
  catalog_store_test.cpp
)
target_link_libraries(chihat_server_tests PRIVATE chihat::server_net chihat::server_core nlohmann_json::nlohmann_json
                                                  GTest::gtest GTest::gtest_main chihat::test_support chihat::server_config
                                                  chihat::warnings)
target_include_directories(chihat_server_tests PRIVATE ${PROJECT_SOURCE_DIR}/tests)
target_compile_definitions(chihat_server_tests PRIVATE
  CHIHAT_TEST_DATA_DIR="${PROJECT_SOURCE_DIR}/tests/data"
  CHIHAT_SHARED_DIR="${PROJECT_SOURCE_DIR}/../shared"
  CHIHAT_SERVER_PATH="$<TARGET_FILE:chihat-server>")
add_dependencies(chihat_server_tests chihat-server)
gtest_discover_tests(chihat_server_tests DISCOVERY_TIMEOUT 60 PROPERTIES TIMEOUT 120 LABELS server)

# chihat_server_process_tests(NAME SOURCES...): a test executable driving chihat-server child
# processes (CHIHAT_SERVER_PATH), with the test data and the shared test support.
function(chihat_server_process_tests name)
  add_executable(${name} ${ARGN})
  target_link_libraries(${name} PRIVATE chihat::server_core chihat::proto nlohmann_json::nlohmann_json GTest::gtest
                                        GTest::gtest_main chihat::test_support chihat::warnings)
  target_include_directories(${name} PRIVATE ${PROJECT_SOURCE_DIR}/tests)
  target_compile_definitions(${name} PRIVATE
    CHIHAT_SOURCE_DIR="${PROJECT_SOURCE_DIR}"
    CHIHAT_TEST_DATA_DIR="${PROJECT_SOURCE_DIR}/tests/data"
    CHIHAT_SHARED_DIR="${PROJECT_SOURCE_DIR}/../shared"
    CHIHAT_SERVER_PATH="$<TARGET_FILE:chihat-server>")
  add_dependencies(${name} chihat-server)
endfunction()

# chihat_fault_tests: SIGKILL/restart cycles and a full disk against chihat-server child processes
# (docs/RELIABILITY.md, "Faults"); CHIHAT_FAULT_KILLS=N for longer runs. Durability.*: writes
# answered then SIGKILL and restart (--data-dir).
chihat_server_process_tests(chihat_fault_tests fault_test.cpp durability_test.cpp)
# One label, server-fault: ctest -L takes a regex, so -L server and -L fault both select these
# (a list "server;fault" is split by gtest_discover_tests's PROPERTIES and labelled nothing).
gtest_discover_tests(chihat_fault_tests DISCOVERY_TIMEOUT 60 PROPERTIES TIMEOUT 180 LABELS server-fault)

# chihat_fill_tests (server/fill/, built when MPI is found): FillPlan.* in process, FillMpi.*
# running chihat-fill alone and under mpirun -np 2 / -np 3 --oversubscribe (~25 s in all). CI
# runs as root, which OpenMPI refuses without the two OMPI_ALLOW_RUN_AS_ROOT variables. Under
# CHIHAT_SANITIZE the FillMpi tests are not registered: OpenMPI's own allocations (never freed
# at MPI_Finalize) make LeakSanitizer fail every chihat-fill run.
if(TARGET chihat-fill)
  add_executable(chihat_fill_tests fill_test.cpp)
  target_link_libraries(chihat_fill_tests PRIVATE chihat::fill_plan chihat::proto chihat::wire Boost::headers
                                                  Threads::Threads nlohmann_json::nlohmann_json GTest::gtest
                                                  GTest::gtest_main chihat::test_support chihat::warnings)
  target_include_directories(chihat_fill_tests PRIVATE ${PROJECT_SOURCE_DIR}/tests)
  target_compile_definitions(chihat_fill_tests PRIVATE
    CHIHAT_SOURCE_DIR="${PROJECT_SOURCE_DIR}"
    CHIHAT_FILL_PATH="$<TARGET_FILE:chihat-fill>"
    CHIHAT_SERVER_PATH="$<TARGET_FILE:chihat-server>"
    CHIHAT_MPIEXEC="${MPIEXEC_EXECUTABLE}")
  add_dependencies(chihat_fill_tests chihat-fill chihat-server)
  if(TARGET chihat_server_store)
    target_compile_definitions(chihat_fill_tests PRIVATE CHIHAT_FILL_HAS_REDIS=1)
  endif()
  add_test(NAME FillPlan COMMAND chihat_fill_tests --gtest_filter=FillPlan.*)
  set_tests_properties(FillPlan PROPERTIES TIMEOUT 120 LABELS server)
  if(MPIEXEC_EXECUTABLE AND NOT CHIHAT_SANITIZE)
    foreach(name TwoRanksSpectrumMatchesOneProcess TwoRanksExactMatchesOneProcess
                 ThreeRanksOversubscribedMatchOneProcess ServerServesTheFilledBandsFromDisk
                 ARankKilledDuringTheComputationFailsTheJobAndWritesNothing ClearErrorsAloneAndUnderMpirun
                 RedisOutputIsServedByAReplicaWithoutComputing KeyedOutputIsServedByAServerWithTheSameKey)
      add_test(NAME FillMpi.${name} COMMAND chihat_fill_tests --gtest_filter=FillMpi.${name})
      set_tests_properties(FillMpi.${name} PROPERTIES TIMEOUT 180 LABELS server
        ENVIRONMENT "OMPI_ALLOW_RUN_AS_ROOT=1;OMPI_ALLOW_RUN_AS_ROOT_CONFIRM=1")
    endforeach()
  endif()
endif()

# chihat_replica_tests: chihat-server replicas sharing a real redis-server on a unix socket
# (--redis; docs/scaling.md). Built when hiredis is found; the tests skip when redis-server is
# not installed.
if(TARGET chihat_server_store)
  chihat_server_process_tests(chihat_replica_tests replica_test.cpp)
  target_link_libraries(chihat_replica_tests PRIVATE chihat::server_store)
  if(TARGET chihat-client)
    target_compile_definitions(chihat_replica_tests PRIVATE CHIHAT_CLIENT_PATH="$<TARGET_FILE:chihat-client>")
    add_dependencies(chihat_replica_tests chihat-client)
  endif()
  gtest_discover_tests(chihat_replica_tests DISCOVERY_TIMEOUT 60 PROPERTIES TIMEOUT 120 LABELS server)
endif()
