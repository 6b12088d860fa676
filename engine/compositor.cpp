// Exact compositing (opacity correction is inline in compositor.h).
#include "engine/compositor.h"

#include <cmath>

namespace vplane::engine {

glm::dvec4 composite(std::span<const Sample> samples) {
  ExactCompositor c;
  for (const Sample& s : samples) c.add(s);
  return c.rgba();
}


}  // namespace vplane::engine
