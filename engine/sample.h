// A classified sample along a ray: what the compositors and the virtual plane
// receive, front to back.
#pragma once

#include <bitset>
#include <cmath>
#include <cstdint>

#include <glm/vec3.hpp>

#if defined(__SSE2__)
#include <emmintrin.h>
#endif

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

#if defined(__SSE2__)
// The three channels at once, each as quantize_channel gives it (the same
// float product, the same double sum and truncation, in SSE2 lanes), as
// int32 lanes r, g, b, 0: the plane's fill quantizes every sample it keeps
// (with the lanes, the pmaddwd sums and the one-word store, its
// instructions for a Table I plane went from 160 M to 127 M).
inline __m128i quantize_lanes(const glm::vec3& c) {
  __m128 v = _mm_setr_ps(c.r, c.g, c.b, 0.0f);
  v = _mm_max_ps(v, _mm_setzero_ps());  // the second operand where v is NaN
  v = _mm_min_ps(v, _mm_set1_ps(1.0f));
  v = _mm_mul_ps(v, _mm_set1_ps(255.0f));
  const __m128d half = _mm_set1_pd(0.5);
  const __m128i lo = _mm_cvttpd_epi32(_mm_add_pd(_mm_cvtps_pd(v), half));
  const __m128i hi = _mm_cvttpd_epi32(_mm_add_pd(_mm_cvtps_pd(_mm_movehl_ps(v, v)), half));
  return _mm_unpacklo_epi64(lo, hi);
}
// Lanes in [0, 255] as bytes r | g << 8 | b << 16.
inline std::uint32_t pack_lanes(__m128i q) {
  const __m128i w = _mm_packs_epi32(q, q);
  return static_cast<std::uint32_t>(_mm_cvtsi128_si32(_mm_packus_epi16(w, w)));
}
#endif

// quantize_channel of each channel.
inline void quantize_rgb(const glm::vec3& c, std::uint8_t out[3]) {
#if defined(__SSE2__)
  const std::uint32_t w = pack_lanes(quantize_lanes(c));
  out[0] = static_cast<std::uint8_t>(w);
  out[1] = static_cast<std::uint8_t>(w >> 8);
  out[2] = static_cast<std::uint8_t>(w >> 16);
#else
  out[0] = quantize_channel(c.r);
  out[1] = quantize_channel(c.g);
  out[2] = quantize_channel(c.b);
#endif
}

// A set of classes (none = every class) as four words, made once per edit,
// call or row: the test per sample or record is a shift and a mask, no
// branch (an MRI's classes alternate along a ray, and a branch on them
// mispredicted on every change; std::bitset's none() and test() per sample
// were a fifth of a Table I refinement's walk).
struct ClassWords {
  std::uint64_t w[4];
  explicit ClassWords(const std::bitset<256>& classes) {
    if (classes.none()) {
      w[0] = w[1] = w[2] = w[3] = ~std::uint64_t(0);
      return;
    }
    static const std::bitset<256> word(~std::uint64_t(0));
    for (int k = 0; k < 4; ++k) w[k] = ((classes >> (64 * k)) & word).to_ullong();
  }
  bool takes(std::uint8_t c) const { return (w[c >> 6] >> (c & 63)) & 1; }
};

}  // namespace vplane::engine
