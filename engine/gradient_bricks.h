// Values and central-difference gradients, precomputed once per level for
// the bricks a ray can sample: the sampler's fast path.
//
// A shaded sample needs the trilinear value at p and the gradient there,
// which Scene computed as central differences of the trilinear field, six
// more trilinear lookups (48 voxel reads). In the volume's interior that
// gradient is exactly the trilinear interpolation of the voxels' own
// central differences g_i = (v_{i+1} - v_{i-1}) / (2 h) (the difference of
// two trilinear fields one voxel apart has the same weights), so one
// trilinear lookup of (value, gx, gy, gz) at the 8 corners of p's cell
// gives both, in float, equal to the six-lookup form up to float rounding.
//
// Storage follows the octree: a brick is one leaf (leaf^3 cells, 8^3 by
// default, OpenVDB's leaf size) plus a one-voxel apron on its + faces, so
// the 8 corners of every cell whose base voxel lies in the leaf are in the
// brick, contiguous: (leaf + 1)^3 x 4 floats. Only leaves the transfer
// function leaves visible get a brick (no sample is taken in the others),
// and none whose voxels or neighbours are not all finite. A sample whose
// brick is missing, or within one voxel of a face (where the six-lookup
// form clamps), takes the six-lookup path: the fast path changes no sample
// by more than float rounding, whatever it covers.
#pragma once

#include <cstddef>
#include <cstdint>
#include <vector>

#include "datasets/volume.h"
#include "octree/octree.h"

namespace vplane::engine {

class GradientBricks {
 public:
  // Bricks for the visible leaves of `tree` (a tree over `volume`), with
  // axis `fastest` (0 x, 1 y, 2 z) varying fastest in memory: the rays'
  // main axis, so that a ray's samples one after another read neighbouring
  // voxels (16 bytes apart, not a plane of the brick apart).
  // Throws datasets::InputError if they would pass the memory limit.
  GradientBricks(const datasets::Volume& volume, const octree::Octree& tree, int fastest = 0);

  // The (leaf + 1)^3 x 4 floats of leaf (bx, by, bz), each voxel (value,
  // gx, gy, gz), voxel (lx, ly, lz) at lx stride(0) + ly stride(1) +
  // lz stride(2) floats; null when the leaf has none.
  const float* brick(std::int64_t bx, std::int64_t by, std::int64_t bz) const {
    const std::int32_t s = slots_[static_cast<std::size_t>((bz * leaves_.y + by) * leaves_.x + bx)];
    return s < 0 ? nullptr : pool_.data() + static_cast<std::size_t>(s) * brick_floats_;
  }
  std::int64_t stride(int axis) const { return strides_[axis]; }
  int leaf() const { return leaf_; }
  int leaf_shift() const { return shift_; }  // log2(leaf), -1 if leaf is not a power of two
  std::size_t bricks() const { return bricks_; }
  std::size_t bytes() const { return pool_.capacity() * sizeof(float) + slots_.capacity() * sizeof(std::int32_t); }
  double build_seconds() const { return build_seconds_; }

 private:
  int leaf_ = 8, shift_ = 3;
  std::int64_t strides_[3] = {4, 36, 324};
  datasets::Dims leaves_;
  std::size_t brick_floats_ = 0, bricks_ = 0;
  std::vector<std::int32_t> slots_;
  std::vector<float> pool_;
  double build_seconds_ = 0.0;
};

}  // namespace vplane::engine
