// Fuzz target: the NIfTI reader (nifticlib for the header, znzlib for the
// voxels). The input is written as FILE.nii, or as FILE.nii.gz when it
// starts with the gzip magic, and read back. Bad files must give an
// InputError and nifticlib must print nothing to stderr; a file that reads must agree with its own header: the dims
// and spacing read_nifti_header reports, finite positive spacing, finite
// voxels (the default policy refuses others), and for an unscaled integer
// type every voxel an integer inside that type's range. Then a valid volume
// made from the same bytes (fuzz_common.h, generate: any of the eight
// types, a scaling or none) is written by nifticlib (NIfTI-1) or with a
// header nifticlib made (NIfTI-2), as .nii or .nii.gz, and must read back
// voxel for voxel.
#include <cmath>
#include <cstdint>
#include <cstdio>
#include <string>

#include "datasets/error.h"
#include "datasets/memory_limit.h"
#include "datasets/volume_io.h"
#include "nifti2_io.h"
#include "tests/fuzz/fuzz_common.h"

namespace {

constexpr int kDatatypes[] = {DT_UINT8, DT_INT8, DT_UINT16, DT_INT16,
                              DT_UINT32, DT_INT32, DT_FLOAT32, DT_FLOAT64};

void round_trip(const std::uint8_t* data, std::size_t size) {
  if (size < 6) return;
  const vplane_fuzz::Generated g = vplane_fuzz::generate(data, size);
  const std::uint8_t pick = data[5];
  const bool nifti2 = pick & 1, gzip = pick & 2;
  // Scalings a float holds exactly (NIfTI-1 stores them as float); slope 0
  // means none.
  const double slopes[] = {0, 0.5, 2, -1.5}, inters[] = {0, -1024, 3.5, 0};
  const double slope = slopes[(pick >> 2) % 4], inter = slope != 0 ? inters[(pick >> 4) % 4] : 0;
  const std::int64_t dims[8] = {3, g.dims.x, g.dims.y, g.dims.z, 1, 1, 1, 1};
  nifti_image* nim = nifti_make_new_nim(dims, kDatatypes[g.type], 1);
  if (!nim) __builtin_trap();
  std::memcpy(nim->data, g.bytes.data(), g.bytes.size());
  nim->pixdim[1] = nim->dx = g.spacing.x;
  nim->pixdim[2] = nim->dy = g.spacing.y;
  nim->pixdim[3] = nim->dz = g.spacing.z;
  nim->scl_slope = slope;
  nim->scl_inter = inter;
  static const std::string base = vplane_fuzz::scratch_path("_rt.nii");
  const std::string file = base + (gzip ? ".gz" : "");
  if (!nifti2) {
    if (nifti_set_filenames(nim, file.c_str(), 0, 1) != 0) __builtin_trap();
    nifti_image_write(nim);
  } else {
    // nifticlib 3.0.1's nifti_image_write truncates a single-file NIfTI-2
    // to its voxels (it opens the image file anew after the header), so
    // here nifticlib makes the header (nifti_convert_nim2n2hdr) and the
    // file is the header, the 4-byte extension flag and the voxels.
    nifti_2_header hdr;
    if (nifti_convert_nim2n2hdr(nim, &hdr) != 0) __builtin_trap();
    hdr.vox_offset = sizeof hdr + 4;
    std::memcpy(hdr.magic, "n+2\0\r\n\032\n", 8);
    znzFile f = znzopen(file.c_str(), "wb", gzip);
    if (znz_isnull(f)) __builtin_trap();
    const char extension[4] = {0, 0, 0, 0};
    znzwrite(&hdr, sizeof hdr, 1, f);
    znzwrite(extension, 4, 1, f);
    znzwrite(g.bytes.data(), 1, g.bytes.size(), f);
    znzclose(f);
  }
  nifti_image_free(nim);
  const auto h = vplane::datasets::read_nifti_header(file);
  if (h.version != (nifti2 ? 2 : 1) || h.type != g.type_name()) {
    std::fprintf(stderr, "round trip: NIfTI-%d %s written, NIfTI-%d %s read\n", nifti2 ? 2 : 1,
                 g.type_name().c_str(), h.version, h.type.c_str());
    __builtin_trap();
  }
  vplane_fuzz::check_round_trip(vplane::datasets::read_volume(file), g, slope, inter);
}

}  // namespace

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
  round_trip(data, size);
  return 0;
}
