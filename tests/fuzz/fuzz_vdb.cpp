// Fuzz target: the .vdb loader (datasets::read_vdb through read_volume) on
// arbitrary bytes. Bad files must give an InputError, never a crash, a
// sanitizer report or an allocation the file's fields alone ask for:
// check_vdb_file (datasets/vdb_check.h) walks every record OpenVDB's reader
// will read, with bounded reads, before OpenVDB opens the file. The memory
// limit is 512 MiB, as with --max-memory 512M, so that a few bytes of sparse
// data cannot ask for a dense box of gigabytes (refused with an InputError).
// Then a valid volume made from the same bytes (fuzz_common.h, generate,
// as float; some voxels set to the background, which write_vdb leaves
// inactive) is written by write_vdb and must read back bit for bit, with
// its spacing.
#include <cstdint>
#include <cstring>
#include <limits>
#include <exception>
#include <cstdio>
#include <stdexcept>

#include "datasets/error.h"
#include "datasets/memory_limit.h"
#include "datasets/volume_io.h"
#include "tests/fuzz/fuzz_common.h"

extern "C" int LLVMFuzzerInitialize(int*, char***) {
  vplane::datasets::set_memory_limit(std::size_t{512} << 20);
  return 0;
}

namespace {

void round_trip(const std::uint8_t* data, std::size_t size) {
  using namespace vplane::datasets;
  // Writing and reading a .vdb costs about 20 times the damaged read: one
  // input in 8 (by its size) keeps the rest of the run for those.
  if (size < 6 || size % 8 != 0) return;
  const vplane_fuzz::Generated g = vplane_fuzz::generate(data, size);
  Volume v(g.dims, 0.0f, g.spacing);
  for (std::size_t i = 0; i < v.size(); ++i) v.data()[i] = static_cast<float>(g.values[i]);
  WriteOptions options;
  const float backgrounds[] = {air_value, 0.0f, -0.0f, v.data()[0]};
  options.background = backgrounds[data[5] % 4];
  if (data[5] & 4)
    for (std::size_t i = 0; i < v.size(); i += 3) v.data()[i] = options.background;
  static const std::string file = vplane_fuzz::scratch_path("_rt.vdb");
  write_vdb(file, v, "density", options);
  const Volume back = read_volume(file);
  if (back.dims() != v.dims() || back.spacing() != v.spacing()) __builtin_trap();
  if (std::memcmp(back.data().data(), v.data().data(), v.size() * sizeof(float)) != 0) {
    std::fprintf(stderr, "round trip: the .vdb read back differs from what was written\n");
    __builtin_trap();
  }
}

}  // namespace

extern "C" int LLVMFuzzerTestOneInput(const std::uint8_t* data, std::size_t size) {
  static const std::string path = vplane_fuzz::scratch_path(".vdb");
  vplane_fuzz::write_file(path, data, size);
  try {
    const auto v = vplane::datasets::read_volume(path);
    if (v.dims().count() != static_cast<std::int64_t>(v.size())) __builtin_trap();
  } catch (const vplane::datasets::InputError&) {
  }
  round_trip(data, size);
  return 0;
}
