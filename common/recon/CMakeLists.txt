# chihat::recon — levels of detail: the windowed band-limited indicator on a grid (one inverse
# FFT), its isosurface as a closed solid, simplified (meshoptimizer) and checked, and the
# paper's spectral applications (filtering, geometric texture transfer).
chihat_core_library(recon
  SOURCES
  src/window.cpp
  src/sampled_field.cpp
  src/reconstruct.cpp
  src/band_limited_fft.cpp
  src/isosurface.cpp
  src/simplify.cpp
  src/transfer.cpp
  PUBLIC chihat::bands chihat::spectrum
  PRIVATE meshoptimizer::meshoptimizer
)
