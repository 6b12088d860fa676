// Fuzz target: the transfer-function JSON parser. A text it accepts must
// give a function whose lookups are finite, whose JSON round-trips to the
// same lookups bit for bit (at every class end, ramp point and between), and
// whose range() over [v, v] holds lookup(v).
#include <cmath>
#include <cstdint>
#include <string>
#include <vector>

#include "datasets/error.h"
#include "datasets/transfer_function.h"

extern "C" int LLVMFuzzerTestOneInput(const std::uint8_t* data, std::size_t size) {
  const std::string text(reinterpret_cast<const char*>(data), size);
  try {
    const auto tf = vplane::datasets::TransferFunction::parse(text, "fuzz.tf.json");
    for (float v : {-1e30f, -1000.0f, -1.0f, 0.0f, 0.5f, 100.0f, 3000.0f, 1e30f, NAN, INFINITY}) {
      const auto s = tf.lookup(v);
      if (!(s.opacity >= 0.0f && s.opacity <= 1.0f) || !std::isfinite(s.colour.x)) __builtin_trap();
      (void)tf.transparent_everywhere(v, v + 1.0f);
    }
    const auto again = vplane::datasets::TransferFunction::parse(tf.to_json(), "round trip");
    if (again.class_count() != tf.class_count()) __builtin_trap();
    std::vector<float> probes{-1000.0f, 0.0f, 100.0f};
    for (int c = 0; c < tf.class_count(); ++c) {
      const auto& k = tf.at(c);
      for (float v : {k.lo, k.hi, 0.5f * (k.lo + k.hi), std::nextafter(k.hi, -INFINITY)}) probes.push_back(v);
      for (const auto& p : k.opacity) probes.push_back(p.x), probes.push_back(std::nextafter(p.x, INFINITY));
    }
    for (float v : probes) {
      if (!std::isfinite(v)) continue;
      const auto a = tf.lookup(v), b = again.lookup(v);
      if (a.class_id != b.class_id || !(a.opacity == b.opacity) || a.colour != b.colour) __builtin_trap();
      const auto r = tf.range(v, v);
      if (!(r.opacity_lo <= a.opacity && a.opacity <= r.opacity_hi)) __builtin_trap();
    }
  } catch (const vplane::datasets::InputError&) {
  }
  return 0;
}
