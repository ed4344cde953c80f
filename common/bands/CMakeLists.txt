# chihat::bands — coefficient bands b <= |k| < b+1 in canonical order, the coefficients of a
# model's bands 0..B (ModelBands), band codecs and the band file format.
chihat_core_library(bands
  SOURCES
  src/bands.cpp
  src/model_bands.cpp
  src/band_codec.cpp
  src/band_file.cpp
  PUBLIC chihat::exact
)
