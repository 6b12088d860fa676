#include "octree/pyramid.h"

#include <algorithm>
#include <chrono>
#include <stdexcept>

#include <tbb/blocked_range.h>
#include <tbb/parallel_for.h>

namespace vplane::octree {

Pyramid::Pyramid(std::shared_ptr<const datasets::Volume> volume, int top) {
  if (!volume || volume->empty()) throw std::invalid_argument("pyramid: no volume");
  if (top < 0 || top > 16) throw std::invalid_argument("pyramid: the top level must be in [0, 16]");
  const auto t0 = std::chrono::steady_clock::now();
  const auto& d0 = volume->dims();  // before the move
  const std::int64_t n0[3] = {d0.x, d0.y, d0.z};
  levels_.push_back(std::move(volume));
  const datasets::Volume& v0 = *levels_[0];
  for (int l = 1; l <= top; ++l) {
    // Straight from level 0, summed in double: each value is the mean of
    // its block rounded once to float.
    const std::int64_t b = std::int64_t{1} << l;
    const datasets::Dims cd{(n0[0] + b - 1) / b, (n0[1] + b - 1) / b, (n0[2] + b - 1) / b};
    auto c = std::make_shared<datasets::Volume>(cd, 0.0f, v0.spacing() * double(b));
    tbb::parallel_for(tbb::blocked_range<std::int64_t>(0, cd.z), [&](const tbb::blocked_range<std::int64_t>& r) {
      for (std::int64_t k = r.begin(); k < r.end(); ++k)
        for (std::int64_t j = 0; j < cd.y; ++j)
          for (std::int64_t i = 0; i < cd.x; ++i) {
            double sum = 0.0;
            std::int64_t cnt = 0;
            for (std::int64_t z = k * b; z < std::min((k + 1) * b, n0[2]); ++z)
              for (std::int64_t y = j * b; y < std::min((j + 1) * b, n0[1]); ++y)
                for (std::int64_t x = i * b; x < std::min((i + 1) * b, n0[0]); ++x) {
                  sum += double(v0.at(x, y, z));
                  ++cnt;
                }
            c->at(i, j, k) = static_cast<float>(sum / double(cnt));
          }
    });
    levels_.push_back(std::move(c));
  }
  build_seconds_ = std::chrono::duration<double>(std::chrono::steady_clock::now() - t0).count();
}

std::size_t Pyramid::bytes() const {
  std::size_t b = 0;
  for (std::size_t l = 1; l < levels_.size(); ++l) b += levels_[l]->data().capacity() * sizeof(float);
  return b;
}

}  // namespace vplane::octree
