// Fuzz target: the NRRD reader (teem). The input is written as FILE.nrrd
// and read back (a detached "data file" may name any file; teem opens it
// read-only, and anything but a regular file is refused). Bad files must
// give an InputError (teem's biff message) and teem must print nothing to
// stderr; a file that reads must agree with its own header: the dims and
// spacing read_nrrd_header reports, finite positive spacing, finite voxels
// (the default policy refuses others), and for an integer type every voxel
// an integer inside that type's range.
#include <cmath>
#include <cstdint>
#include <cstdio>
#include <string>

#include "datasets/error.h"
#include "datasets/memory_limit.h"
#include "datasets/volume_io.h"
#include "tests/fuzz/fuzz_common.h"

extern "C" int LLVMFuzzerTestOneInput(const std::uint8_t* data, std::size_t size) {
  static const std::string file = vplane_fuzz::scratch_path(".nrrd");
  static const bool limited = (vplane::datasets::set_memory_limit(std::size_t{256} << 20), true);
  (void)limited;
  vplane_fuzz::write_file(file, data, size);
  vplane_fuzz::StderrCapture capture;
  try {
    const auto v = vplane::datasets::read_volume(file);
    const auto h = vplane::datasets::read_nrrd_header(file);
    vplane_fuzz::check_read(v, h.dims, h.spacing, h.type);
    vplane::datasets::precheck_volume(file);
  } catch (const vplane::datasets::InputError&) {
  }
  vplane_fuzz::check_silent(capture);
  return 0;
}
