# The web viewer's files, assembled into ${CMAKE_BINARY_DIR}/share/chihat/web (the directory
# chihat-server serves by default, ../share/chihat/web from its executable, as once installed; a
# folder of its own so that nothing of CMake's is served): our sources from web/src, the .proto the page
# parses at run time, and three.js / protobufjs from web/node_modules, which `scripts/setup
# --with-web` installs from the committed package-lock.json (nothing is fetched at build or run
# time). Without node_modules the viewer is skipped with a message.
set(CHIHAT_WEB_MODULES ${CMAKE_CURRENT_SOURCE_DIR}/node_modules)
set(CHIHAT_WEB_OUT ${CMAKE_BINARY_DIR}/share/chihat/web)
if(NOT EXISTS ${CHIHAT_WEB_MODULES}/three/build/three.module.min.js OR
   NOT EXISTS ${CHIHAT_WEB_MODULES}/protobufjs/dist/protobuf.min.js)
  message(STATUS "web viewer: skipped, web/node_modules is missing (scripts/setup --with-web runs npm ci)")
  return()
endif()

set(sources index.html style.css app.js lod_worker.js recon.js fft.js bands.js codec.js)
# output path (relative to web/) -> input file
set(pairs
  "vendor/three.module.js=${CHIHAT_WEB_MODULES}/three/build/three.module.min.js"
  "vendor/addons/controls/OrbitControls.js=${CHIHAT_WEB_MODULES}/three/examples/jsm/controls/OrbitControls.js"
  # The final mesh's decoder (app.js, final=1): three.js's DRACOLoader and the WebAssembly
  # Draco decoder it loads into its worker (draco_decoder.js: the fallback without WebAssembly).
  "vendor/addons/loaders/DRACOLoader.js=${CHIHAT_WEB_MODULES}/three/examples/jsm/loaders/DRACOLoader.js"
  "vendor/draco/draco_wasm_wrapper.js=${CHIHAT_WEB_MODULES}/three/examples/jsm/libs/draco/draco_wasm_wrapper.js"
  "vendor/draco/draco_decoder.wasm=${CHIHAT_WEB_MODULES}/three/examples/jsm/libs/draco/draco_decoder.wasm"
  "vendor/draco/draco_decoder.js=${CHIHAT_WEB_MODULES}/three/examples/jsm/libs/draco/draco_decoder.js"
  "vendor/protobuf.min.js=${CHIHAT_WEB_MODULES}/protobufjs/dist/protobuf.min.js"
  "chihat.proto=${PROJECT_SOURCE_DIR}/proto/chihat/v1/chihat.proto")
foreach(s ${sources})
  list(APPEND pairs "${s}=${CMAKE_CURRENT_SOURCE_DIR}/src/${s}")
endforeach()

set(outputs)
foreach(pair ${pairs})
  string(FIND "${pair}" "=" eq)
  string(SUBSTRING "${pair}" 0 ${eq} out)
  math(EXPR from "${eq} + 1")
  string(SUBSTRING "${pair}" ${from} -1 in)
  add_custom_command(OUTPUT ${CHIHAT_WEB_OUT}/${out}
                     COMMAND ${CMAKE_COMMAND} -E copy ${in} ${CHIHAT_WEB_OUT}/${out}
                     DEPENDS ${in}
                     COMMENT "web: ${out}")
  list(APPEND outputs ${CHIHAT_WEB_OUT}/${out})
endforeach()
add_custom_target(chihat_web ALL DEPENDS ${outputs})
install(DIRECTORY ${CHIHAT_WEB_OUT}/ DESTINATION share/chihat/web)
message(STATUS "web viewer: assembled into ${CHIHAT_WEB_OUT}")
