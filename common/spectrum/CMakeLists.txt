# chihat::spectrum — the full-spectrum engine: triangle quadrature rules, the type-1 NUFFT and
# SpectrumEngine (every |k|∞ <= K at once, within a stated tolerance). Owns the process-wide
# FFTW planner lock (fftw_planner.hpp) that the reconstruction shares.
add_library(chihat_spectrum
  src/triangle_quadrature.cpp
  src/nufft.cpp
  src/spectrum_engine.cpp
)
add_library(chihat::spectrum ALIAS chihat_spectrum)
target_include_directories(chihat_spectrum PUBLIC ${CMAKE_CURRENT_SOURCE_DIR}/include)
target_link_libraries(chihat_spectrum PUBLIC chihat::exact TBB::tbb PkgConfig::FFTW3 ${FFTW3_THREADS_LIBRARY}
                                      PRIVATE chihat::warnings)
