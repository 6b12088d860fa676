// Test volumes shared by the renderer and progressive tests.
#pragma once

#include <algorithm>
#include <cmath>
#include <cstdint>
#include <memory>
#include <random>

#include <glm/vec3.hpp>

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

}  // namespace
