# The receiving side: chihat::client_core (the WebSocket client library shared by the frontends)
# and chihat-client (headless). Depends on common/ and proto/ (chihat::proto, chihat::wire) only,
# never on server/.
add_library(chihat_client_core STATIC
  core/src/text_forms.cpp
  core/src/lod_scheduler.cpp
  core/src/stream_client.cpp
  core/src/stream_client_session.cpp
  core/src/stream_client_connection.cpp
  core/src/model_info_http.cpp
)
add_library(chihat::client_core ALIAS chihat_client_core)
target_include_directories(chihat_client_core PUBLIC ${CMAKE_CURRENT_SOURCE_DIR}/core/include)
target_link_libraries(chihat_client_core
  PUBLIC chihat::common chihat::wire Threads::Threads
  PRIVATE chihat::proto chihat::boost_url Boost::headers nlohmann_json::nlohmann_json chihat::warnings)

add_executable(chihat-client headless/main.cpp)
target_link_libraries(chihat-client PRIVATE chihat::client_core CLI11::CLI11 nlohmann_json::nlohmann_json chihat::warnings)
target_compile_definitions(chihat-client PRIVATE CHIHAT_VERSION="${PROJECT_VERSION}")
install(TARGETS chihat-client RUNTIME DESTINATION bin)

# Frontends with their own dependencies are added below this line (e.g. the viewer).
add_subdirectory(viewer)
