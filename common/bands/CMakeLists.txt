# chihat::bands — coefficient bands b <= |k| < b+1 in canonical order, the coefficients of a
# model's bands 0..B (ModelBands), band codecs and the band file format.
add_library(chihat_bands
  src/bands.cpp
  src/model_bands.cpp
  src/band_codec.cpp
  src/band_file.cpp
)
add_library(chihat::bands ALIAS chihat_bands)
target_include_directories(chihat_bands PUBLIC ${CMAKE_CURRENT_SOURCE_DIR}/include)
target_link_libraries(chihat_bands PUBLIC chihat::exact PRIVATE chihat::warnings)
