// Fuzz target: the protocol JSON parser (harness/protocol.h). Anything it
// does not accept must be an InputError naming the file.
#include <cstdint>
#include <string>

#include "datasets/error.h"
#include "harness/protocol.h"

extern "C" int LLVMFuzzerTestOneInput(const std::uint8_t* data, std::size_t size) {
  const std::string text(reinterpret_cast<const char*>(data), size);
  try {
    const auto p = vplane::harness::parse_protocol(text, "fuzz.json");
    (void)p;
  } catch (const vplane::datasets::InputError& e) {
    if (std::string(e.what()).rfind("fuzz.json", 0) != 0) __builtin_trap();
  }
  return 0;
}
