# chihat::store — the coefficient cache (memory LRU, crash-safe disk tier, single flight) and
# incremental updates of a model's cached bands after an edit.
chihat_core_library(store
  SOURCES
  src/coefficient_cache.cpp
  src/cache_disk_tier.cpp
  src/cache_entry_file.cpp
  src/planner_derivation.cpp
  src/band_planner.cpp
  src/model_edit.cpp
  src/whole_model.cpp
  PUBLIC chihat::bands chihat::spectrum
)
