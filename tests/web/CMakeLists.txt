# The web viewer's tests (docs/web-viewer.md), registered only where their tools are found:
#   web.vectors   web_vectors writes the reference vectors (codec, FFTW, common/recon) into the build
#   web.units     node --test web/test/*.test.js: the JS codec, FFT and reconstruction against them
#   web.browser   headless Debian Chromium driven by playwright-core against a real chihat-server
# tests/CMakeLists.txt leaves this folder out of the sanitizer build (nothing here is C++ that
# the sanitizers would check beyond web_vectors, and CI's time is short).
find_program(CHIHAT_NODE node)
if(NOT CHIHAT_NODE)
  message(STATUS "web tests: skipped, node not found (scripts/setup --with-web)")
  return()
endif()

add_executable(chihat_web_vectors web_vectors.cpp)
target_link_libraries(chihat_web_vectors PRIVATE chihat::common chihat::wire chihat::proto PkgConfig::FFTW3 nlohmann_json::nlohmann_json
                                                 chihat::warnings)
set(vectors_dir ${CMAKE_BINARY_DIR}/web-vectors)
add_test(NAME web.vectors COMMAND chihat_web_vectors ${PROJECT_SOURCE_DIR}/tests/data/reference/knight-1k.ply
                                  ${vectors_dir})
set_tests_properties(web.vectors PROPERTIES FIXTURES_SETUP web_vectors LABELS web TIMEOUT 60)

file(GLOB unit_tests CONFIGURE_DEPENDS ${PROJECT_SOURCE_DIR}/web/test/*.test.js)
add_test(NAME web.units COMMAND ${CHIHAT_NODE} --test ${unit_tests})
set_tests_properties(web.units PROPERTIES FIXTURES_REQUIRED web_vectors LABELS web TIMEOUT 120
                                          ENVIRONMENT "CHIHAT_WEB_VECTORS=${vectors_dir}")

find_program(CHIHAT_CHROMIUM NAMES chromium chromium-browser)
if(NOT CHIHAT_CHROMIUM OR NOT TARGET chihat_web OR
   NOT EXISTS ${PROJECT_SOURCE_DIR}/web/node_modules/playwright-core/package.json)
  message(STATUS "web.browser: skipped, needs chromium and web/node_modules (scripts/setup --with-web)")
  return()
endif()
add_test(NAME web.browser COMMAND ${CHIHAT_NODE} ${PROJECT_SOURCE_DIR}/web/test/browser.mjs)
set_tests_properties(web.browser PROPERTIES LABELS web TIMEOUT 150 ENVIRONMENT
  "CHIHAT_SERVER=$<TARGET_FILE:chihat-server>;CHIHAT_WEB_ROOT=${CMAKE_BINARY_DIR}/share/chihat/web;CHIHAT_MODELS=${PROJECT_SOURCE_DIR}/samples;CHIHAT_CHROMIUM=${CHIHAT_CHROMIUM};CHIHAT_WEB_FIGURES=${CMAKE_BINARY_DIR}/web-figures")
message(STATUS "web.browser: registered (${CHIHAT_CHROMIUM})")
