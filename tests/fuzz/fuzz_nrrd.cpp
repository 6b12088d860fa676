// Fuzz target: the NRRD reader (teem). The input is written as FILE.nrrd
// and read back (a detached "data file" may name any file; teem opens it
// read-only, and anything but a regular file is refused). Bad files must
// give an InputError (teem's biff message) and teem must print nothing to
// stderr; a file that reads must agree with its own header: the dims and
// spacing read_nrrd_header reports, finite positive spacing, finite voxels
// (the default policy refuses others), and for an integer type every voxel
// an integer inside that type's range. Then a valid volume made from the
// same bytes (fuzz_common.h, generate: any of the eight types) is written
// by teem (nrrdSave) in the raw, gzip, hex or ascii encoding, and must read
// back voxel for voxel.
#include <cmath>
#include <cstdint>
#include <cstdio>
#include <cstdlib>
#include <cstring>
#include <string>

#include "datasets/error.h"
#include "datasets/memory_limit.h"
#include "datasets/volume_io.h"
#include <teem/nrrd.h>
#include "tests/fuzz/fuzz_common.h"

namespace {

const int kNrrdTypes[] = {nrrdTypeUChar, nrrdTypeChar, nrrdTypeUShort, nrrdTypeShort,
                          nrrdTypeUInt, nrrdTypeInt, nrrdTypeFloat, nrrdTypeDouble};

void round_trip(const std::uint8_t* data, std::size_t size) {
  if (size < 6) return;
  vplane_fuzz::Generated g = vplane_fuzz::generate(data, size);
  const NrrdEncoding* encodings[] = {nrrdEncodingRaw, nrrdEncodingGzip, nrrdEncodingHex,
                                     nrrdEncodingAscii};
  const NrrdEncoding* encoding = encodings[data[5] % 4];
  if (!encoding->available()) return;
  if (encoding == nrrdEncodingAscii && g.type >= 6) {
    // teem writes ASCII floats with 8 significant digits (%.8g), one short
    // of what a float needs, so its own file can differ from the voxels by
    // an ulp: here floats are multiples of 1/4 under 10^4 (at most 6 digits).
    for (std::size_t i = 0; i < g.values.size(); ++i) {
      const double d = std::ldexp(std::nearbyint(std::fmod(g.values[i], 1e4) * 4), -2);
      g.values[i] = d;
      if (g.type == 6) {
        const float f = static_cast<float>(d);
        std::memcpy(g.bytes.data() + i * 4, &f, 4);
      } else {
        std::memcpy(g.bytes.data() + i * 8, &d, 8);
      }
    }
  }
  static const std::string file = vplane_fuzz::scratch_path("_rt.nrrd");
  Nrrd* nrrd = nrrdNew();
  NrrdIoState* nio = nrrdIoStateNew();
  nio->encoding = encoding;
  const bool saved =
      nrrdWrap_va(nrrd, g.bytes.data(), kNrrdTypes[g.type], 3u, std::size_t(g.dims.x),
                  std::size_t(g.dims.y), std::size_t(g.dims.z)) == 0 &&
      (nrrdAxisInfoSet_va(nrrd, nrrdAxisInfoSpacing, g.spacing.x, g.spacing.y, g.spacing.z),
       nrrdSave(file.c_str(), nrrd, nio) == 0);
  nrrdIoStateNix(nio);
  nrrdNix(nrrd);  // the data stay g's
  if (!saved) {
    char* err = biffGetDone(NRRD);
    std::fprintf(stderr, "nrrdSave: %s\n", err);
    std::free(err);
    __builtin_trap();
  }
  const auto h = vplane::datasets::read_nrrd_header(file);
  if (h.type != g.type_name() || h.encoding != encoding->name) __builtin_trap();
  vplane_fuzz::check_round_trip(vplane::datasets::read_volume(file), g);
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
    vplane_fuzz::check_read(v, h.dims, h.spacing, h.type);
    vplane::datasets::precheck_volume(file);
  } catch (const vplane::datasets::InputError&) {
  }
  vplane_fuzz::check_silent(capture);
  round_trip(data, size);
  return 0;
}
