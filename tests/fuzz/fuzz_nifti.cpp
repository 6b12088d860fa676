// Fuzz target: the NIfTI reader (nifticlib for the header, znzlib for the
// voxels). The input is written as FILE.nii, or as FILE.nii.gz when it
// starts with the gzip magic, and read back. Bad files must give an
// InputError and nifticlib must print nothing to stderr; a file that reads must agree with its own header: the dims
// and spacing read_nifti_header reports, finite positive spacing, finite
// voxels (the default policy refuses others), and for an unscaled integer
// type every voxel an integer inside that type's range.
#include <cmath>
#include <cstdint>
#include <cstdio>
#include <string>

#include "datasets/error.h"
#include "datasets/memory_limit.h"
#include "datasets/volume_io.h"
#include "tests/fuzz/fuzz_common.h"

extern "C" int LLVMFuzzerTestOneInput(const std::uint8_t* data, std::size_t size) {
  static const std::string nii = vplane_fuzz::scratch_path(".nii");
  static const std::string gz = vplane_fuzz::scratch_path(".nii.gz");
  static const bool limited = (vplane::datasets::set_memory_limit(std::size_t{256} << 20), true);
  (void)limited;
  const bool compressed = size >= 2 && data[0] == 0x1f && data[1] == 0x8b;
  const std::string& file = compressed ? gz : nii;
  vplane_fuzz::write_file(file, data, size);
  vplane_fuzz::StderrCapture capture;
  try {
    const auto v = vplane::datasets::read_volume(file);
    const auto h = vplane::datasets::read_nifti_header(file);
    vplane_fuzz::check_read(v, h.dims, h.spacing, h.scl_slope == 0 ? h.type : std::string());
    vplane::datasets::precheck_volume(file);  // what reads must also pass the precheck
  } catch (const vplane::datasets::InputError&) {
  }
  vplane_fuzz::check_silent(capture);
  return 0;
}
