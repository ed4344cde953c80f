# chihat::recon — levels of detail: the windowed band-limited indicator on a grid (one inverse
# FFT), its isosurface as a closed solid, and the paper's spectral applications (filtering,
# geometric texture transfer).
add_library(chihat_recon
  src/window.cpp
  src/sampled_field.cpp
  src/reconstruct.cpp
  src/isosurface.cpp
  src/transfer.cpp
)
add_library(chihat::recon ALIAS chihat_recon)
target_include_directories(chihat_recon PUBLIC ${CMAKE_CURRENT_SOURCE_DIR}/include)
target_link_libraries(chihat_recon PUBLIC chihat::bands chihat::spectrum PRIVATE chihat::warnings)
