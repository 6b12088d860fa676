// Exact compositing and opacity correction.
#include "engine/compositor.h"

#include <cmath>

namespace vplane::engine {

double correct_opacity(double o, double ratio) {
  o = sanitize_opacity(o);
  if (!(ratio > 0.0) || !std::isfinite(ratio)) return ratio > 0.0 ? (o > 0.0 ? 1.0 : 0.0) : 0.0;
  if (o >= 1.0) return 1.0;
  if (o == 0.0) return 0.0;
  return sanitize_opacity(-std::expm1(ratio * std::log1p(-o)));
}

glm::dvec4 composite(std::span<const Sample> samples) {
  ExactCompositor c;
  for (const Sample& s : samples) c.add(s);
  return c.rgba();
}

}  // namespace vplane::engine
