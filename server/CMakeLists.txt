# chihat-server: the streaming daemon.
#   chihat::server_core  pure request handling (catalog, routing, limits, metrics); no sockets
#   chihat::server_net   Beast listener and sessions, shutdown; the only layer with sockets
#   chihat-server        the executable (flags, config file, logging)
# Beast is header-only and slow to compile: it is included by as few translation units as
# possible (core/http_*.cpp for the message types, the three net/*.cpp for the sessions).
add_library(chihat_server_core STATIC
  core/catalog.cpp
  core/catalog_record.cpp
  core/catalog_store.cpp
  core/compute_pool.cpp
  core/final_mesh_cache.cpp
  core/rate_limiter.cpp
  core/metrics.cpp
  core/model_wire.cpp
  core/band_formats.cpp
  core/service.cpp
  core/http_query.cpp
  core/http_response.cpp
  core/http_models.cpp
  core/http_bands.cpp
  core/http_writes.cpp
  core/http_reconstruction.cpp
  core/http_static.cpp
  core/stream_protocol.cpp
  core/http_api.cpp
)
add_library(chihat::server_core ALIAS chihat_server_core)
target_include_directories(chihat_server_core PUBLIC ${CMAKE_CURRENT_SOURCE_DIR})
target_link_libraries(chihat_server_core
  PUBLIC chihat::common chihat::proto chihat::wire Boost::headers TBB::tbb Threads::Threads
  PRIVATE chihat::boost_url nlohmann_json::nlohmann_json chihat::warnings)

add_library(chihat_server_net STATIC
  net/server.cpp
  net/http_session.cpp
  net/websocket_session.cpp
)
add_library(chihat::server_net ALIAS chihat_server_net)
target_link_libraries(chihat_server_net PUBLIC chihat::server_core PRIVATE spdlog::spdlog chihat::warnings)

# The --config reader (CLI11's INI/TOML reader or a JSON object), a library of its own so that
# tests/server/config_file_test.cpp drives the same code.
add_library(chihat_server_config STATIC config_file.cpp)
add_library(chihat::server_config ALIAS chihat_server_config)
target_include_directories(chihat_server_config PUBLIC ${CMAKE_CURRENT_SOURCE_DIR})
target_link_libraries(chihat_server_config PUBLIC CLI11::CLI11 PRIVATE nlohmann_json::nlohmann_json chihat::warnings)

# The Redis client and the replicas' shared store (--redis; docs/scaling.md), when hiredis is found.
if(HIREDIS_FOUND)
  add_library(chihat_server_store STATIC store/redis_client.cpp store/redis_store.cpp)
  add_library(chihat::server_store ALIAS chihat_server_store)
  target_link_libraries(chihat_server_store PUBLIC chihat::server_core PRIVATE PkgConfig::HIREDIS chihat::warnings)
endif()

add_executable(chihat-server main.cpp)
target_link_libraries(chihat-server PRIVATE chihat::server_net chihat::server_config spdlog::spdlog CLI11::CLI11
                                            chihat::warnings)
if(HIREDIS_FOUND)
  target_link_libraries(chihat-server PRIVATE chihat::server_store)
  target_compile_definitions(chihat-server PRIVATE CHIHAT_HAVE_REDIS=1)
endif()
target_compile_definitions(chihat-server PRIVATE CHIHAT_VERSION="${PROJECT_VERSION}")
install(TARGETS chihat-server RUNTIME DESTINATION bin)
add_subdirectory(fill)
