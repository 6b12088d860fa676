// Test volumes shared by the renderer and progressive tests, and the
// tolerance of the sample buffer's images against exact.
#pragma once

#include <algorithm>
#include <cmath>
#include <cstdint>
#include <memory>
#include <random>
#include <vector>

#include <glm/vec3.hpp>
#include <glm/vec4.hpp>

#include "datasets/volume.h"

namespace {

// A body of nested material shells with noise, in air: every class, thin
// and thick parts, rays that saturate and rays that do not.
inline std::shared_ptr<vplane::datasets::Volume> shells(std::uint64_t seed, vplane::datasets::Dims d = {20, 18, 32}) {
  auto v = std::make_shared<vplane::datasets::Volume>(d, -1000.0f);
  std::mt19937_64 rng(seed);
  std::normal_distribution<float> noise(0.0f, 12.0f);
  const float vals[] = {0.0f, -100.0f, 80.0f, -700.0f, 300.0f, 1000.0f};  // skin fat soft lung heart bone
  const glm::dvec3 c(d.x * 0.45, d.y * 0.5, d.z * 0.5);
  for (std::int64_t z = 0; z < d.z; ++z)
    for (std::int64_t y = 0; y < d.y; ++y)
      for (std::int64_t x = 0; x < d.x; ++x) {
        const glm::dvec3 p = (glm::dvec3(double(x), double(y), double(z)) - c) / glm::dvec3(d.x * 0.4, d.y * 0.45, d.z * 0.42);
        const double r = std::sqrt(p.x * p.x + p.y * p.y + p.z * p.z);
        if (r > 1.0) {
          // Dust: isolated faint voxels whose pairs along z average to air,
          // so the coarse level misses them and refinement must insert them.
          if (z % 2 == 1 && rng() % 16 == 0) v->at(x, y, z) = -850.0f;
          continue;
        }
        const int shell = std::min(5, static_cast<int>((1.0 - r) * 7.0));
        v->at(x, y, z) = vals[shell] + noise(rng);
      }
  return v;
}

// The sample buffer keeps the paper's 8-bit colours: each channel within
// 0.5/255 of the float colour (quantize_channel rounds c * 255 to the
// nearest integer). A pixel's colour is sum_i w_i c_i with weights
// w_i = T_i o_i >= 0 that add up to its alpha, the same weights as exact's
// (the opacities are not quantized), so each colour channel is within
// 0.5/255 times the alpha of the exact one; alpha itself only differs by
// round-off. On top, float round-off (images in float, the running
// transmittance against exact's log transmittance): 2e-6, the tolerance
// the sample buffer met with float colours. Returns the largest excess of
// |sb - exact| over that bound, over every pixel and channel: <= 0 when
// the images agree as they must.
inline double sb_excess(const std::vector<glm::vec4>& sb, const std::vector<glm::vec4>& exact) {
  constexpr double round_off = 2e-6;
  double worst = -1.0;
  if (sb.size() != exact.size()) return 1.0;
  for (std::size_t i = 0; i < sb.size(); ++i) {
    const double alpha = std::max(sb[i].a, exact[i].a);
    for (int c = 0; c < 4; ++c) {
      const double bound = (c < 3 ? 0.5 / 255.0 * alpha : 0.0) + round_off;
      worst = std::max(worst, std::abs(double(sb[i][c]) - double(exact[i][c])) - bound);
    }
  }
  return worst;
}

}  // namespace
