// A classified sample along a ray: what the compositors and the virtual plane
// receive, front to back.
#pragma once

#include <cmath>
#include <cstdint>

#include <glm/vec3.hpp>

namespace vplane::engine {

struct Sample {
  glm::vec3 colour{0.0f};   // shaded colour, each channel in [0, 1]
  double opacity = 0.0;     // for this sample's spacing, in [0, 1]
  std::uint8_t class_id = 0;
  // Depth key (the paper's object_num): strictly increasing front to back
  // along one ray, at most 2^31 - 1 (the paper's cell keeps it in an int).
  // Renderers derive it from the sample's position.
  std::uint32_t id = 0;
};

// Opacity as the compositors accept it: NaN and values below 0 become 0,
// values above 1 become 1, so no NaN or Inf can reach a cell or a pixel.
inline double sanitize_opacity(double o) {
  if (!(o > 0.0)) return 0.0;  // also NaN
  return o < 1.0 ? o : 1.0;
}

// 8-bit colour channel, as the paper's cells store it.
inline std::uint8_t quantize_channel(float c) {
  if (!(c > 0.0f)) return 0;
  if (c >= 1.0f) return 255;
  // lround of the float product, without the call: in double, x + 0.5 is
  // exact and its truncation rounds half away from zero as lround does.
  return static_cast<std::uint8_t>(static_cast<int>(double(c * 255.0f) + 0.5));
}

}  // namespace vplane::engine
