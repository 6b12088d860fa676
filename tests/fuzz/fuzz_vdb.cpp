// Fuzz target: the .vdb loader (datasets::read_vdb through read_volume) on
// arbitrary bytes. Bad files must give an InputError, never a crash. Not in
// the default run of tests/fuzz/run: OpenVDB's reader allocates from damaged
// length fields, which AddressSanitizer reports as fatal (a release build
// turns them into std::bad_alloc and an error line).
#include <cstdint>
#include <exception>
#include <stdexcept>

#include "datasets/error.h"
#include "datasets/volume_io.h"
#include "tests/fuzz/fuzz_common.h"

extern "C" int LLVMFuzzerTestOneInput(const std::uint8_t* data, std::size_t size) {
  static const std::string path = vplane_fuzz::scratch_path(".vdb");
  vplane_fuzz::write_file(path, data, size);
  try {
    const auto v = vplane::datasets::read_volume(path);
    if (v.dims().count() != static_cast<std::int64_t>(v.size())) __builtin_trap();
  } catch (const vplane::datasets::InputError&) {
  }
  return 0;
}
