#pragma once
// Geometric texture transfer (the paper's application): the detail bands of a source solid S
// added to a target solid T in one common frame, then reconstructed.
//
//   c_k(result) = c_k(T) + G · c_k(S)   for B0 <= |k| < B1 + 1,
//   c_k(result) = c_k(T)                for |k| < B0,
//
// all in T's model frame, bands 0..B1. Placement decides the frame S's coefficients are
// computed in:
//   kFit      S in its own model frame (model_frame.hpp: the period cube around its own bounding
//             box). Coefficients are dimensionless (volume fractions of the cube), so adding them
//             to T's is the same as scaling S uniformly by L_T/L_S and moving its frame centre
//             onto T's: S "fits" T's box, whatever the two solids' sizes and positions.
//   kAsGiven  S where it lies, in T's frame: the two solids must already be registered (S
//             outside T's period cube wraps around periodically; transfer() refuses that).
//
// Units: gains dimensionless; bands as in bands.hpp. Ownership: inputs borrowed, results owned.
// Thread safety: free functions without shared state. Complexity: transfer_bands O(C);
// transfer O((T_S + T_T)·C) through compute_bands (C = cumulative_size(B1)).

#include <string_view>

#include "chihat/exact/exact_transform.hpp"
#include "chihat/mesh/mesh.hpp"
#include "chihat/recon/reconstruct.hpp"
#include "chihat/base/result.hpp"

namespace chihat {

enum class Placement : std::uint8_t { kFit, kAsGiven };

// "fit", "as-given".
const char* to_string(Placement placement) noexcept;
Result<Placement> parse_placement(std::string_view name);

// The combination above; the result has target's frame and bands 0..to_band. kInvalidArgument
// unless 0 <= from_band <= to_band <= both inputs' max_band() and gain is finite (check_bands
// applies to both inputs).
Result<ModelBands> transfer_bands(const ModelBands& target, const ModelBands& source, int from_band, int to_band,
                                  double gain);

struct TransferOptions {
  int from_band = 8;
  int to_band = 32;
  double gain = 1.0;
  Placement placement = Placement::kFit;
};

// Bands of both solids (closed, outward: make_solid) per the placement, then transfer_bands.
// With kAsGiven, kInvalidArgument if S's bounding box leaves T's period cube.
Result<ModelBands> transfer(const TriangleMesh& source, const TriangleMesh& target, const TransferOptions& options,
                            const EvalOptions& eval = {});

}  // namespace chihat
