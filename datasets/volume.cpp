// Dense grid helpers: printing dims, value ranges, pairwise compression.
#include "datasets/volume.h"

#include <cmath>
#include <stdexcept>

namespace vplane::datasets {

std::string to_string(const Dims& d) {
  return std::to_string(d.x) + "x" + std::to_string(d.y) + "x" + std::to_string(d.z);
}

ValueRange value_range(const Volume& v) {
  ValueRange r;
  for (float f : v.data()) {
    if (!std::isfinite(f)) {
      ++r.non_finite;
      continue;
    }
    if (f < r.min) r.min = f;
    if (f > r.max) r.max = f;
  }
  return r;
}

Volume compress_pairs(const Volume& v, int axis) {
  if (axis < 0 || axis > 2) throw std::invalid_argument("compress_pairs: axis must be 0, 1 or 2");
  const Dims in = v.dims();
  Dims out = in;
  std::int64_t* n = axis == 0 ? &out.x : axis == 1 ? &out.y : &out.z;
  *n = (*n + 1) / 2;
  glm::dvec3 sp = v.spacing();
  sp[axis] *= 2.0;
  Volume r(out, 0.0f, sp);
  const std::int64_t len = axis == 0 ? in.x : axis == 1 ? in.y : in.z;
  for (std::int64_t z = 0; z < out.z; ++z)
    for (std::int64_t y = 0; y < out.y; ++y)
      for (std::int64_t x = 0; x < out.x; ++x) {
        std::int64_t p[3] = {x, y, z};
        const std::int64_t a = p[axis] * 2;
        p[axis] = a;
        const double va = v.at(p[0], p[1], p[2]);
        double sum = va;
        int cnt = 1;
        if (a + 1 < len) {
          p[axis] = a + 1;
          sum += v.at(p[0], p[1], p[2]);
          cnt = 2;
        }
        r.at(x, y, z) = static_cast<float>(sum / cnt);
      }
  return r;
}

}  // namespace vplane::datasets
