# chihat::spectrum — the full-spectrum engine: triangle quadrature rules, the type-1 NUFFT and
# SpectrumEngine (every |k|∞ <= K at once, within a stated tolerance). Owns the process-wide
# FFTW planner lock (fftw_planner.hpp) that the reconstruction shares.
chihat_core_library(spectrum
  SOURCES
  src/triangle_quadrature.cpp
  src/nufft.cpp
  src/nufft_plan.cpp
  src/spectrum_engine.cpp
  src/spectrum_plan.cpp
  src/spectrum_run.cpp
  src/spreader.cpp
  src/low_band.cpp
  PUBLIC chihat::exact TBB::tbb PkgConfig::FFTW3 ${FFTW3_THREADS_LIBRARY}
)
# Private to this folder: spread_pieces.hpp (pieces, Duffy rules), spectrum_run.hpp (the stages of
# one computation), low_band.hpp. GCC contracts a*b + c into FMAs in the AVX2/AVX-512 spreader by
# default, and which expressions it contracts depends on what it inlines there: moving code
# between these files can change results by an ulp (seen: <= 3.5e-18 on knight-1k at K >= 20).
