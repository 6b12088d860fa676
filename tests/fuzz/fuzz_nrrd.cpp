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

namespace {

bool integer_range(const std::string& type, double& lo, double& hi) {
  if (type == "u8") return lo = 0, hi = 255, true;
  if (type == "i8") return lo = -128, hi = 127, true;
  if (type == "u16") return lo = 0, hi = 65535, true;
  if (type == "i16") return lo = -32768, hi = 32767, true;
  if (type == "u32") return lo = 0, hi = 4294967296.0, true;
  if (type == "i32") return lo = -2147483648.0, hi = 2147483648.0, true;
  return false;
}

}  // namespace

extern "C" int LLVMFuzzerTestOneInput(const std::uint8_t* data, std::size_t size) {
  static const std::string file = vplane_fuzz::scratch_path(".nrrd");
  static const bool limited = (vplane::datasets::set_memory_limit(std::size_t{256} << 20), true);
  (void)limited;
  vplane_fuzz::write_file(file, data, size);
  vplane_fuzz::StderrCapture capture;
  try {
    const auto v = vplane::datasets::read_volume(file);
    const auto h = vplane::datasets::read_nrrd_header(file);
    if (v.dims() != h.dims || v.spacing() != h.spacing) __builtin_trap();
    if (v.dims().count() != static_cast<std::int64_t>(v.size())) __builtin_trap();
    for (int a = 0; a < 3; ++a)
      if (!std::isfinite(v.spacing()[a]) || !(v.spacing()[a] > 0)) __builtin_trap();
    double lo = 0, hi = 0;
    const bool exact = integer_range(h.type, lo, hi);
    for (float f : v.data()) {
      if (!std::isfinite(f)) __builtin_trap();
      if (exact && (f < lo || f > hi || f != std::nearbyint(f))) __builtin_trap();
    }
    vplane::datasets::precheck_volume(file);
  } catch (const vplane::datasets::InputError&) {
  }
  const std::string printed = capture.printed();
  if (!printed.empty()) {
    std::fprintf(stderr, "the reader printed to stderr: %s\n", printed.substr(0, 500).c_str());
    __builtin_trap();
  }
  return 0;
}
