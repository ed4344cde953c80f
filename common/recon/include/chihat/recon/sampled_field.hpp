#pragma once
// The sampling grid of a reconstruction and the samples on it.
//
// Grid rule: n samples per axis over the period cube, sample (i, j, l) at
//   x = c − L/2 + (i, j, l)·L/n,
// n = the smallest even 2^a·3^b·5^c >= max(⌈2·(b+1)·oversampling⌉, kMinGridSize), oversampling 2
// by default (four samples per shortest wavelength L/b). An explicit n must be even and
// >= 2·(b+1) (every |k_a| <= b is then below the Nyquist index n/2), and <= kMaxGridSize.
//
// Units: positions in mesh units. Ownership: SampledField owns its buffer. Thread safety: a
// SampledField is a plain value; grid_size_for_band is pure. Memory: 8·n³ bytes a field.

#include <cstddef>
#include <memory>
#include <utility>

#include "chihat/base/result.hpp"
#include "chihat/base/vec3.hpp"

namespace chihat {

inline constexpr int kMinGridSize = 32;
inline constexpr int kMaxGridSize = 512;  // 512³ doubles = 1 GiB

// The grid rule above. kInvalidArgument for band < 0, oversampling not in [1, 8], or a size
// beyond kMaxGridSize. O(log n).
Result<int> grid_size_for_band(int band, double oversampling = 2.0);

// Samples of the band-limited indicator on the periodic grid of the frame. Owns its buffer
// (64-byte aligned, n³ doubles; huge pages asked for when large, src/large_buffer.hpp). Move-only.
class SampledField {
 public:
  // kInvalidArgument for n outside 2..kMaxGridSize or a non-positive spacing; kLimit when the
  // allocation fails.
  static Result<SampledField> create(int n, Vec3 origin, double spacing);

  int n() const { return n_; }
  Vec3 origin() const { return origin_; }    // position of sample (0, 0, 0), mesh units
  double spacing() const { return spacing_; }  // L / n, mesh units
  std::size_t size() const { return static_cast<std::size_t>(n_) * n_ * n_; }
  // Sample (x, y, z) at data()[(z·n + y)·n + x].
  double* data() { return data_.get(); }
  const double* data() const { return data_.get(); }
  double at(int x, int y, int z) const {
    return data_[(static_cast<std::size_t>(z) * n_ + static_cast<std::size_t>(y)) * n_ + static_cast<std::size_t>(x)];
  }
  Vec3 position(double x, double y, double z) const {
    return {origin_.x + x * spacing_, origin_.y + y * spacing_, origin_.z + z * spacing_};
  }
  // The field's gradient at p (mesh units⁻¹): central differences at the samples (the field is
  // periodic, so the grid wraps around), trilinearly interpolated — continuous across cells,
  // unlike the gradient of the trilinear interpolant. O(1): 48 reads.
  Vec3 gradient(Vec3 p) const;

 private:
  struct Free {
    void operator()(double* p) const;
  };
  SampledField(int n, Vec3 origin, double spacing, std::unique_ptr<double[], Free> data)
      : n_(n), origin_(origin), spacing_(spacing), data_(std::move(data)) {}
  int n_ = 0;
  Vec3 origin_{};
  double spacing_ = 0;
  std::unique_ptr<double[], Free> data_;
};

}  // namespace chihat
