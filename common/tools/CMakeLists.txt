add_executable(chihat chihat.cpp recon_commands.cpp)
target_link_libraries(chihat PRIVATE chihat::common CLI11::CLI11 chihat::warnings)
install(TARGETS chihat RUNTIME DESTINATION bin)
