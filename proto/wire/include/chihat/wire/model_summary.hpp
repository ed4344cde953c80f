#pragma once
// chihat.v1.ModelInfo in core types (no protobuf in this header, so client headers can expose it).
// Values: positions and lengths in mesh units. A plain value type; copy freely.

#include <cstdint>
#include <string>

#include "chihat/base/vec3.hpp"

namespace chihat::wire {

struct ModelSummary {
  std::string id;
  std::string name;
  std::string content_hash;
  std::uint64_t triangles = 0;
  std::uint64_t vertices = 0;
  double volume = 0;            // mesh units³
  Vec3 bbox_min{}, bbox_max{};  // mesh units
  Vec3 frame_centre{};          // the model frame (model_frame.hpp), mesh units
  double frame_period = 1;      // L, mesh units
  int bands_available = 0;      // bands 0..bands_available-1 are cached on the server
  int max_band = 0;             // the largest band the server streams for the model
};

}  // namespace chihat::wire
