# chihat-view: the GLFW + OpenGL 3.3 + Dear ImGui viewer (docs/viewer.md). Every dependency is a
# Debian 12 package (scripts/setup --with-viewer). Debian's libimgui.a already contains the GLFW
# and OpenGL 3 backends (imgui_impl_glfw.o, imgui_impl_opengl3.o), so nothing is compiled from
# /usr/share/doc/libimgui-dev/examples.
find_package(glfw3 3.3 QUIET)
set(OpenGL_GL_PREFERENCE GLVND)
find_package(OpenGL QUIET)
find_package(glm QUIET)
find_package(PkgConfig REQUIRED)
pkg_check_modules(IMGUI QUIET IMPORTED_TARGET imgui)
pkg_check_modules(STB QUIET IMPORTED_TARGET stb)

set(_viewer_missing "")
if(NOT glfw3_FOUND)
  list(APPEND _viewer_missing "GLFW 3.3 (libglfw3-dev)")
endif()
if(NOT OpenGL_FOUND)
  list(APPEND _viewer_missing "OpenGL (libgl-dev)")
endif()
if(NOT glm_FOUND)
  list(APPEND _viewer_missing "glm (libglm-dev)")
endif()
if(NOT IMGUI_FOUND)
  list(APPEND _viewer_missing "Dear ImGui (libimgui-dev)")
endif()
if(NOT STB_FOUND)
  list(APPEND _viewer_missing "stb (libstb-dev)")
endif()
if(NOT TARGET chihat::client_core)
  list(APPEND _viewer_missing "chihat::client_core")
endif()
if(_viewer_missing)
  set(_viewer_default OFF)
else()
  set(_viewer_default ON)
endif()
option(CHIHAT_BUILD_VIEWER "Build chihat-view (needs GLFW, OpenGL, Dear ImGui, glm, stb)" ${_viewer_default})
if(NOT CHIHAT_BUILD_VIEWER)
  if(_viewer_missing)
    list(JOIN _viewer_missing ", " _viewer_missing_text)
    message(STATUS "chihat-view: skipped, missing ${_viewer_missing_text} (scripts/setup --with-viewer installs them)")
  else()
    message(STATUS "chihat-view: skipped (CHIHAT_BUILD_VIEWER=OFF)")
  endif()
  return()
endif()
if(_viewer_missing)
  list(JOIN _viewer_missing ", " _viewer_missing_text)
  message(FATAL_ERROR "CHIHAT_BUILD_VIEWER=ON but ${_viewer_missing_text} not found (scripts/setup --with-viewer)")
endif()

# The viewer's logic without GLFW/ImGui (band sources, levels of detail, camera), so that it can
# be tested and reused without a window.
add_library(chihat_viewer_core STATIC lod.cpp sources.cpp camera.cpp)
target_include_directories(chihat_viewer_core PUBLIC ${CMAKE_CURRENT_SOURCE_DIR})
target_link_libraries(chihat_viewer_core PUBLIC chihat::client_core chihat::common glm::glm PRIVATE chihat::warnings)

add_executable(chihat-view main.cpp render.cpp)
target_link_libraries(chihat-view PRIVATE chihat_viewer_core glfw OpenGL::GL PkgConfig::IMGUI PkgConfig::STB
                                          CLI11::CLI11 chihat::warnings)
install(TARGETS chihat-view RUNTIME DESTINATION bin)
message(STATUS "chihat-view: building")

# The viewer's test lives with the suite but is added from here, so that it exists exactly when
# the viewer does, whatever the order of the top-level add_subdirectory calls.
if(CHIHAT_BUILD_TESTS)
  add_subdirectory(${CMAKE_CURRENT_SOURCE_DIR}/../../tests/viewer ${CMAKE_BINARY_DIR}/tests/viewer)
endif()
