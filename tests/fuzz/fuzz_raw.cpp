// Fuzz target: the raw + JSON sidecar loader. The input is split at the
// first NUL byte into the sidecar text and the raw bytes; both are written
// as FILE.raw.json and FILE.raw and read back. Bad pairs must give an
// InputError, never a crash or an allocation the header alone asks for.
#include <algorithm>
#include <cstdint>
#include <cstring>

#include "datasets/error.h"
#include "datasets/volume_io.h"
#include "tests/fuzz/fuzz_common.h"

extern "C" int LLVMFuzzerTestOneInput(const std::uint8_t* data, std::size_t size) {
  static const std::string raw = vplane_fuzz::scratch_path(".raw");
  static const std::string side = raw + ".json";
  const auto* nul = static_cast<const std::uint8_t*>(std::memchr(data, 0, size));
  const std::size_t n = nul ? static_cast<std::size_t>(nul - data) : size;
  vplane_fuzz::write_file(side, data, n);
  const std::size_t rest = nul ? size - n - 1 : 0;
  vplane_fuzz::write_file(raw, nul ? nul + 1 : data, rest);
  try {
    const auto v = vplane::datasets::read_volume(raw);
    if (v.dims().count() != static_cast<std::int64_t>(v.size())) __builtin_trap();
  } catch (const vplane::datasets::InputError&) {
  }
  return 0;
}
