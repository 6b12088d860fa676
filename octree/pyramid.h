// The level-of-detail pyramid: level 0 is the volume itself (shared, not
// copied); level L holds the mean of each 2^L x 2^L x 2^L block of voxels,
// with 2^L times the spacing. Blocks cut by the far faces average the voxels
// they have, so every value is the exact mean of the voxels under it, the
// same number as the octree node mean over the same block. Only the levels
// asked for are built.
#pragma once

#include <cstddef>
#include <memory>
#include <vector>

#include "datasets/volume.h"

namespace vplane::octree {

class Pyramid {
 public:
  // Levels 0 .. top. Throws std::invalid_argument for an empty volume or
  // top outside [0, 16].
  Pyramid(std::shared_ptr<const datasets::Volume> volume, int top);

  int levels() const { return static_cast<int>(levels_.size()); }
  const std::shared_ptr<const datasets::Volume>& level(int l) const { return levels_.at(static_cast<std::size_t>(l)); }
  // Bytes of the levels built here (level 0 belongs to the caller).
  std::size_t bytes() const;
  double build_seconds() const { return build_seconds_; }

 private:
  std::vector<std::shared_ptr<const datasets::Volume>> levels_;
  double build_seconds_ = 0.0;
};

}  // namespace vplane::octree
