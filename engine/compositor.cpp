// Exact compositing and opacity correction.
#include "engine/compositor.h"

#include <cmath>

namespace vplane::engine {

double correct_opacity(double o, double ratio) {
  o = sanitize_opacity(o);
  if (!(ratio > 0.0) || !std::isfinite(ratio)) return ratio > 0.0 ? (o > 0.0 ? 1.0 : 0.0) : 0.0;
  if (o >= 1.0) return 1.0;
  if (o == 0.0) return 0.0;
  // 1 - (1 - o)^n for a whole n as o (1 + (1 - o) + ... + (1 - o)^(n-1)):
  // positive terms, no cancellation, and no log1p and expm1 per sample for
  // the usual ratios (1 at the full level, 2, 4, ... for coarser levels).
  if (ratio <= 16.0 && ratio == std::floor(ratio)) {
    const double t = 1.0 - o;
    double sum = 1.0;
    for (int k = 1; k < static_cast<int>(ratio); ++k) sum = 1.0 + t * sum;
    return sanitize_opacity(o * sum);
  }
  return sanitize_opacity(-std::expm1(ratio * std::log1p(-o)));
}

glm::dvec4 composite(std::span<const Sample> samples) {
  ExactCompositor c;
  for (const Sample& s : samples) c.add(s);
  return c.rgba();
}


}  // namespace vplane::engine
