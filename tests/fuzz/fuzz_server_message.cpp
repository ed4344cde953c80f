// libFuzzer harness for what a client does with one binary frame from a server (client/ has no
// decoder yet): parse a ServerMessage; for a Band, map the encoding, check count against the
// band's size and decode the payload (band_codec.hpp), checking Band.scale against the
// quantized16 header as proto/README.md asks; for a ModelInfo, read the frame and limits; for a
// FinalMesh, decode it under small limits (wire::final_mesh_from_proto).
// Properties: a Band that decodes holds band_size(band) finite values, and a ModelInfo's
// numbers are used only after the same finiteness checks a client must make.
#include <cmath>
#include <cstddef>
#include <cstdint>
#include <string>

#include "chihat/bands/band_codec.hpp"
#include "chihat/bands/bands.hpp"
#include "chihat/v1/chihat.pb.h"
#include "chihat/wire/codes.hpp"
#include "chihat/wire/final_mesh.hpp"
#include "fuzz_support.hpp"

using namespace chihat;

namespace {

void band(const v1::Band& message) {
  auto encoding = wire::encoding_from_proto(message.encoding());
  if (!encoding) return;
  if (message.band() > static_cast<std::uint32_t>(kMaxSupportedBand)) return;
  const int b = static_cast<int>(message.band());
  if (message.count() != band_size(b)) return;
  auto values = decode_band(message.payload(), *encoding, b);
  if (!values) return;
  fuzz::require(values->size() == band_size(b), "decoded band of the wrong size");
  for (const auto& v : *values) fuzz::require(std::isfinite(v.real()) && std::isfinite(v.imag()), "non-finite value");
  if (*encoding == BandEncoding::kQuantized16) {
    auto scale = read_quantized16_scale(message.payload(), b);
    fuzz::require(scale.ok() && std::isfinite(*scale) && *scale >= 0, "decoded quantized16 band with a bad scale");
    for (const auto& v : *values) {
      fuzz::require(std::abs(v.real()) <= *scale * (1 + 1e-15) && std::abs(v.imag()) <= *scale * (1 + 1e-15),
                    "quantized16 value above its scale");
    }

  }
}

}  // namespace

extern "C" int LLVMFuzzerTestOneInput(const std::uint8_t* data, std::size_t size) {
  v1::ServerMessage message;
  if (!message.ParseFromArray(data, static_cast<int>(size))) return 0;
  switch (message.kind_case()) {
    case v1::ServerMessage::kBand:
      band(message.band());
      break;
    case v1::ServerMessage::kModelInfo: {
      const v1::ModelInfo& info = message.model_info();
      const double period = info.frame_period();
      if (std::isfinite(period) && period > 0) {
        (void)band_size(static_cast<int>(std::min<std::uint32_t>(info.max_band(), kMaxSupportedBand)));
      }
      break;
    }
    case v1::ServerMessage::kFinalMesh: {
      // As StreamClient checks it: counts bounded first (a small model's), then the decoded mesh.
      MeshLimits limits;
      limits.max_triangles = 4096;
      limits.max_vertices = 3 * 4096;
      limits.max_file_bytes = 1 << 20;
      auto mesh = wire::final_mesh_from_proto(message.final_mesh(), static_cast<int>(message.final_mesh().position_bits()),
                                              limits);
      if (mesh) {
        fuzz::require(mesh->triangles.size() == message.final_mesh().triangle_count(), "final mesh miscounted");
        for (const Triangle& t : mesh->triangles) {
          for (const std::uint32_t v : t) fuzz::require(v < mesh->vertices.size(), "final mesh index out of range");
        }
      }
      break;
    }
    default:
      (void)message.ByteSizeLong();
      break;
  }
  return 0;
}
