#include "chihat/recon/transfer.hpp"

#include <cmath>
#include <string>

namespace chihat {

const char* to_string(Placement placement) noexcept {
  switch (placement) {
    case Placement::kFit: return "fit";
    case Placement::kAsGiven: return "as-given";
  }
  return "?";
}

Result<Placement> parse_placement(std::string_view name) {
  if (name == "fit") return Placement::kFit;
  if (name == "as-given") return Placement::kAsGiven;
  return make_error(ErrorCode::kInvalidArgument,
                    "unknown placement '" + std::string(name) + "' (expected fit or as-given)");
}

Result<ModelBands> transfer_bands(const ModelBands& target, const ModelBands& source, int from_band, int to_band,
                                  double gain) {
  if (auto ok = check_bands(target); !ok) return make_error(ok.error().code, "target: " + ok.error().message);
  if (auto ok = check_bands(source); !ok) return make_error(ok.error().code, "source: " + ok.error().message);
  if (from_band < 0 || to_band < from_band) {
    return make_error(ErrorCode::kInvalidArgument, "transfer: bands " + std::to_string(from_band) + ".." +
                                                       std::to_string(to_band) + " are not a range");
  }
  if (to_band > target.max_band() || to_band > source.max_band()) {
    return make_error(ErrorCode::kInvalidArgument,
                      "transfer: band " + std::to_string(to_band) + " asked for, the target stops at band " +
                          std::to_string(target.max_band()) + " and the source at band " +
                          std::to_string(source.max_band()));
  }
  if (!std::isfinite(gain)) return make_error(ErrorCode::kInvalidArgument, "transfer: the gain must be finite");
  ModelBands out{target.frame, {}};
  out.bands.assign(target.bands.begin(), target.bands.begin() + to_band + 1);
  for (int b = from_band; b <= to_band; ++b) {
    auto& values = out.bands[static_cast<std::size_t>(b)];
    const auto& add = source.bands[static_cast<std::size_t>(b)];
    for (std::size_t i = 0; i < values.size(); ++i) values[i] += gain * add[i];
  }
  return out;
}

Result<ModelBands> transfer(const TriangleMesh& source, const TriangleMesh& target, const TransferOptions& options,
                            const EvalOptions& eval) {
  auto target_frame = ModelFrame::around(bounding_box(target));
  if (!target_frame) return make_error(target_frame.error().code, "target: " + target_frame.error().message);
  Result<ModelFrame> source_frame = *target_frame;
  if (options.placement == Placement::kFit) {
    source_frame = ModelFrame::around(bounding_box(source));
    if (!source_frame) return make_error(source_frame.error().code, "source: " + source_frame.error().message);
  } else {
    const BoundingBox box = bounding_box(source);
    const double half = 0.5 * target_frame->period();
    const Vec3 c = target_frame->centre();
    for (int a = 0; a < 3; ++a) {
      if (box.min[a] < c[a] - half || box.max[a] > c[a] + half) {
        return make_error(ErrorCode::kInvalidArgument,
                          "transfer: with placement as-given the source must lie inside the target's period cube "
                          "(it would wrap around); use placement fit or move the source");
      }
    }
  }
  auto target_bands = compute_bands(target, *target_frame, options.to_band, eval);
  if (!target_bands) return make_error(target_bands.error().code, "target: " + target_bands.error().message);
  auto source_bands = compute_bands(source, *source_frame, options.to_band, eval);
  if (!source_bands) return make_error(source_bands.error().code, "source: " + source_bands.error().message);
  return transfer_bands(*target_bands, *source_bands, options.from_band, options.to_band, options.gain);
}

}  // namespace chihat
