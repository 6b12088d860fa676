// Fuzz target: the transfer-function JSON parser. A text it accepts must
// give a function whose lookups are finite and whose JSON round-trips.
#include <cmath>
#include <cstdint>
#include <string>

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
  } catch (const vplane::datasets::InputError&) {
  }
  return 0;
}
