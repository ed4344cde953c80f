#pragma once
// Coefficient bands of the model frame (model_frame.hpp).
//
// Band b holds the integer frequencies k with b <= |k| < b + 1 (Euclidean norm), so bands
// 0..B together are the ball |k| < B + 1: isotropic detail, about half the coefficients of the
// cube |k|∞ <= B. Only one of each pair ±k is stored and sent (c_{-k} = conj c_k): the
// representative whose first non-zero component is positive; k = 0 is the first element of
// band 0. The order inside a band is canonical, so a band on the wire carries values only:
// increasing |k|², then increasing k_x, k_y, k_z (lexicographic).
//
// Thread safety: pure functions. Complexity: band_size and cumulative_size O(b²) (a lattice
// count per column), band_wavenumbers O(b² log b) (a sort of its ~4πb² output), band_of O(1).

#include <cstddef>
#include <vector>

#include "chihat/exact/model_frame.hpp"

namespace chihat {

// The largest band any component accepts; bands are bounded by this before anything is
// allocated (band 512 holds ~1.6M representatives).
inline constexpr int kMaxSupportedBand = 512;

// Number of representatives in band b (0 for b < 0), counted exactly in 64-bit integers.
// O(b²) for any b: bound an untrusted b by kMaxSupportedBand first.
std::size_t band_size(int b);
// Number of representatives in bands 0..b (0 for b < 0), i.e. the offset of band b + 1.
std::size_t cumulative_size(int b);
// The representatives of band b in canonical order; empty when b < 0 or b > kMaxSupportedBand.
std::vector<Wavenumber> band_wavenumbers(int b);
// The band holding k (or -k): floor(|k|), computed exactly in integers.
int band_of(const Wavenumber& k);
// True when k is the stored one of ±k.
bool is_representative(const Wavenumber& k);

}  // namespace chihat
