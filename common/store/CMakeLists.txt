# chihat::store — the coefficient cache (memory LRU, crash-safe disk tier, single flight) and
# incremental updates of a model's cached bands after an edit.
add_library(chihat_store
  src/coefficient_cache.cpp
  src/cache_disk_tier.cpp
  src/cache_entry_file.cpp
  src/model_edit.cpp
)
add_library(chihat::store ALIAS chihat_store)
target_include_directories(chihat_store PUBLIC ${CMAKE_CURRENT_SOURCE_DIR}/include)
target_link_libraries(chihat_store PUBLIC chihat::bands chihat::spectrum PRIVATE chihat::warnings)
