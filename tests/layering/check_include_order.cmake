# Fails when an #include points against the layering of docs/ARCHITECTURE.md:
#   - a folder of common/ includes a folder above it in the order
#       base <- mesh <- exact <- {spectrum, bands} <- {recon, store}
#     (spectrum and bands are siblings, recon and store are siblings: neither of a pair includes
#     the other, and bands does not include spectrum);
#   - common/ includes anything of the network side (server, client, proto, Asio, Beast) or MPI
#     (mpi.h: only server/fill/ runs on MPI);
#   - server/ includes client/ headers, or client/ includes server/ headers.
# Run by ctest (LayeringCheck.IncludeOrder): cmake -DROOT=<repo> -P check_include_order.cmake
# (LayeringCheck.CatchesUpwardInclude runs it on the fixture tree upward_include/, which must fail).
# The per-folder include roots make most such includes fail to compile as well; this check also
# catches those that compile by accident (a header reachable through a transitive dependency).
cmake_minimum_required(VERSION 3.25)
if(NOT ROOT)
  message(FATAL_ERROR "usage: cmake -DROOT=<repository root> -P check_include_order.cmake")
endif()

# Folder of common/ -> the folders of common/ it may include (besides itself).
set(allowed_base "")
set(allowed_mesh "base")
set(allowed_exact "base;mesh")
set(allowed_spectrum "base;mesh;exact")
set(allowed_bands "base;mesh;exact")
set(allowed_recon "base;mesh;exact;spectrum;bands")
set(allowed_store "base;mesh;exact;spectrum;bands")
set(allowed_tools "base;mesh;exact;spectrum;bands;recon;store")
set(common_folders base mesh exact spectrum bands recon store)

set(violations "")
set(checked 0)

function(scan_file file folder)
  file(STRINGS "${file}" lines REGEX "^[ \t]*#[ \t]*include[ \t]*[<\"]")
  file(RELATIVE_PATH rel "${ROOT}" "${file}")
  foreach(line IN LISTS lines)
    string(REGEX REPLACE "^[ \t]*#[ \t]*include[ \t]*[<\"]([^>\"]+)[>\"].*$" "\\1" target "${line}")
    set(bad "")
    if(folder STREQUAL "server")
      if(target MATCHES "^chihat/client/")
        set(bad "server includes the client")
      endif()
    elseif(folder STREQUAL "client")
      if(target MATCHES "^(core|net)/" OR target MATCHES "^chihat/server/")
        set(bad "client includes the server")
      endif()
    else()
      # common/<folder>
      if(target MATCHES "^chihat/(client|server|v1|wire)/" OR target MATCHES "^(core|net)/" OR
         target MATCHES "^boost/(asio|beast)" OR target MATCHES "\\.pb\\.h$" OR target STREQUAL "mpi.h")
        set(bad "common/ includes the network side")
      elseif(target MATCHES "^chihat/([a-z_]+)/")
        set(dep "${CMAKE_MATCH_1}")
        if(NOT dep STREQUAL folder)
          if(NOT dep IN_LIST common_folders)
            set(bad "unknown folder chihat/${dep}")
          elseif(NOT dep IN_LIST allowed_${folder})
            set(bad "common/${folder} may include only ${allowed_${folder}}")
          endif()
        endif()
      endif()
    endif()
    if(bad)
      set(violations "${violations}\n  ${rel}: #include \"${target}\": ${bad}" PARENT_SCOPE)
    endif()
  endforeach()
endfunction()

foreach(folder IN LISTS common_folders ITEMS tools)
  file(GLOB_RECURSE files "${ROOT}/common/${folder}/*.hpp" "${ROOT}/common/${folder}/*.cpp" "${ROOT}/common/${folder}/*.inc")
  list(LENGTH files n)
  math(EXPR checked "${checked} + ${n}")
  foreach(f IN LISTS files)
    scan_file("${f}" "${folder}")
  endforeach()
endforeach()
foreach(side server client)
  file(GLOB_RECURSE files "${ROOT}/${side}/*.hpp" "${ROOT}/${side}/*.cpp")
  list(LENGTH files n)
  math(EXPR checked "${checked} + ${n}")
  foreach(f IN LISTS files)
    scan_file("${f}" "${side}")
  endforeach()
endforeach()

# Every folder of common/ must be known to this check (a new folder needs its row above).
file(GLOB entries LIST_DIRECTORIES true "${ROOT}/common/*")
foreach(e IN LISTS entries)
  if(IS_DIRECTORY "${e}")
    get_filename_component(name "${e}" NAME)
    if(NOT name IN_LIST common_folders AND NOT name STREQUAL "tools")
      set(violations "${violations}\n  common/${name}: a folder without a row in tests/layering/check_include_order.cmake")
    endif()
  endif()
endforeach()

if(NOT DEFINED MIN_FILES)
  set(MIN_FILES 50)
endif()
if(checked LESS MIN_FILES)
  message(FATAL_ERROR "include order: only ${checked} files found under ${ROOT}: wrong ROOT?")
endif()
if(violations)
  message(FATAL_ERROR "include order: includes against the layering (docs/ARCHITECTURE.md):${violations}")
endif()
message(STATUS "include order: ${checked} files, no include against the layering")
