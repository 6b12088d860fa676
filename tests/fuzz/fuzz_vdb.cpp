// Fuzz target: the .vdb loader (datasets::read_vdb through read_volume) on
// arbitrary bytes. Bad files must give an InputError, never a crash, a
// sanitizer report or an allocation the file's fields alone ask for:
// check_vdb_file (datasets/vdb_check.h) walks every record OpenVDB's reader
// will read, with bounded reads, before OpenVDB opens the file. The memory
// limit is 512 MiB, as with --max-memory 512M, so that a few bytes of sparse
// data cannot ask for a dense box of gigabytes (refused with an InputError).
#include <cstdint>
#include <exception>
#include <stdexcept>

#include "datasets/error.h"
#include "datasets/memory_limit.h"
#include "datasets/volume_io.h"
#include "tests/fuzz/fuzz_common.h"

extern "C" int LLVMFuzzerInitialize(int*, char***) {
  vplane::datasets::set_memory_limit(std::size_t{512} << 20);
  return 0;
}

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
