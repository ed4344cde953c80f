# chihat::proto — the generated C++ of the wire protocol (chihat/v1/chihat.proto), nothing else.
# Consumers include "chihat/v1/chihat.pb.h". Debian 12 ships protobuf 3.21 and CMake's
# FindProtobuf; the generated headers match the installed runtime library by construction.
find_package(Protobuf REQUIRED)

add_library(chihat_proto STATIC chihat/v1/chihat.proto)
add_library(chihat::proto ALIAS chihat_proto)
protobuf_generate(
  TARGET chihat_proto
  LANGUAGE cpp
  IMPORT_DIRS ${CMAKE_CURRENT_SOURCE_DIR}
  PROTOC_OUT_DIR ${CMAKE_CURRENT_BINARY_DIR})
# SYSTEM: generated code is not ours to keep -Wshadow/-Wpedantic clean, so its warnings stay
# out of the consumers' builds; the target itself is compiled without chihat::warnings.
target_include_directories(chihat_proto SYSTEM PUBLIC ${CMAKE_CURRENT_BINARY_DIR})
target_link_libraries(chihat_proto PUBLIC protobuf::libprotobuf)
set_target_properties(chihat_proto PROPERTIES POSITION_INDEPENDENT_CODE ON)

add_subdirectory(wire)
