#include "engine/gradient_bricks.h"

#include <algorithm>
#include <bit>
#include <chrono>
#include <cmath>

#include <tbb/blocked_range.h>
#include <tbb/parallel_for.h>

#include "datasets/memory_limit.h"

namespace vplane::engine {

GradientBricks::GradientBricks(const datasets::Volume& v, const octree::Octree& tree, int fastest) {
  const auto t0 = std::chrono::steady_clock::now();
  leaf_ = tree.leaf();
  shift_ = (leaf_ & (leaf_ - 1)) == 0 ? static_cast<int>(std::countr_zero(static_cast<unsigned>(leaf_))) : -1;
  leaves_ = tree.nodes(0);
  const std::int64_t e = leaf_ + 1;
  // The fastest axis, then the other two in order.
  fastest = std::clamp(fastest, 0, 2);
  std::int64_t s = 4;
  strides_[fastest] = s;
  for (int a = 0; a < 3; ++a)
    if (a != fastest) strides_[a] = (s *= e);
  brick_floats_ = static_cast<std::size_t>(e * e * e * 4);
  slots_.assign(static_cast<std::size_t>(leaves_.count()), -1);
  std::vector<std::int64_t> visible;
  for (std::int64_t z = 0; z < leaves_.z; ++z)
    for (std::int64_t y = 0; y < leaves_.y; ++y)
      for (std::int64_t x = 0; x < leaves_.x; ++x)
        if (!tree.transparent({0, x, y, z})) visible.push_back((z * leaves_.y + y) * leaves_.x + x);
  datasets::check_allocation(double(visible.size()) * double(brick_floats_) * sizeof(float), "scene",
                             "the gradient bricks");
  pool_.resize(visible.size() * brick_floats_);
  const auto& d = v.dims();
  const std::int64_t n[3] = {d.x, d.y, d.z};
  const glm::dvec3 h2 = 2.0 * v.spacing();
  std::vector<std::uint8_t> keep(visible.size(), 1);
  tbb::parallel_for(tbb::blocked_range<std::size_t>(0, visible.size(), 4), [&](const tbb::blocked_range<std::size_t>& r) {
    for (std::size_t b = r.begin(); b < r.end(); ++b) {
      const std::int64_t li = visible[b];
      const std::int64_t bx = li % leaves_.x, by = li / leaves_.x % leaves_.y, bz = li / (leaves_.x * leaves_.y);
      float* const brick = pool_.data() + b * brick_floats_;
      bool finite = true;
      for (std::int64_t lz = 0; lz < e; ++lz) {
        const std::int64_t k = std::min(bz * leaf_ + lz, n[2] - 1);
        const std::int64_t k0 = std::max<std::int64_t>(k - 1, 0), k1 = std::min(k + 1, n[2] - 1);
        for (std::int64_t ly = 0; ly < e; ++ly) {
          const std::int64_t j = std::min(by * leaf_ + ly, n[1] - 1);
          const std::int64_t j0 = std::max<std::int64_t>(j - 1, 0), j1 = std::min(j + 1, n[1] - 1);
          for (std::int64_t lx = 0; lx < e; ++lx) {
            float* const out = brick + lx * strides_[0] + ly * strides_[1] + lz * strides_[2];
            const std::int64_t i = std::min(bx * leaf_ + lx, n[0] - 1);
            const std::int64_t i0 = std::max<std::int64_t>(i - 1, 0), i1 = std::min(i + 1, n[0] - 1);
            const float a = v.at(i, j, k);
            out[0] = a;
            out[1] = static_cast<float>((double(v.at(i1, j, k)) - double(v.at(i0, j, k))) / h2.x);
            out[2] = static_cast<float>((double(v.at(i, j1, k)) - double(v.at(i, j0, k))) / h2.y);
            out[3] = static_cast<float>((double(v.at(i, j, k1)) - double(v.at(i, j, k0))) / h2.z);
            finite = finite && std::isfinite(out[0]) && std::isfinite(out[1]) && std::isfinite(out[2]) &&
                     std::isfinite(out[3]);
          }
        }
      }
      if (!finite) keep[b] = 0;
    }
  });
  // Slots in leaf order; a brick with a non-finite voxel is left to the
  // six-lookup path (its pool entry stays, unused).
  for (std::size_t b = 0; b < visible.size(); ++b)
    if (keep[b]) {
      slots_[static_cast<std::size_t>(visible[b])] = static_cast<std::int32_t>(b);
      ++bricks_;
    }
  build_seconds_ = std::chrono::duration<double>(std::chrono::steady_clock::now() - t0).count();
}

}  // namespace vplane::engine
