// Reading and writing volumes: OpenVDB (.vdb) and raw voxels with a JSON
// sidecar (FILE.raw + FILE.raw.json); reading NIfTI-1/-2 (.nii, .nii.gz,
// through nifticlib) and NRRD (.nrrd, .nhdr, through teem). Every reader checks its input and
// throws InputError(path, problem) rather than trusting it; every writer is
// atomic (see atomic_file.h). The file conventions are described in the
// README section "Volume files".
#pragma once

#include <cstddef>
#include <cstdint>
#include <optional>
#include <string>
#include <string_view>
#include <vector>

#include <glm/vec3.hpp>

#include "datasets/volume.h"

namespace vplane::datasets {

// Dense boxes larger than this are refused at load (and never computed in a
// type that could wrap): 2^34 voxels, 64 GiB of floats.
inline constexpr std::int64_t max_voxels = std::int64_t{1} << 34;

// Air in our phantoms; the default background of written .vdb grids and the
// value non-finite voxels are mapped to.
inline constexpr float air_value = -1000.0f;

struct ReadOptions {
  // What to do with NaN/Inf voxels: refuse the file (default), map them all
  // to `background`, or clamp (NaN -> background, +Inf -> the largest finite
  // value of the volume, -Inf -> the smallest).
  enum class NonFinite { reject, zero, clamp };
  NonFinite nonfinite = NonFinite::reject;
  float background = air_value;
  // If set, receives the number of voxels the zero/clamp mapping changed.
  std::size_t* mapped = nullptr;
};

// "reject", "zero", "clamp" (the --nonfinite values); nullopt otherwise.
std::optional<ReadOptions::NonFinite> nonfinite_from_name(std::string_view name);

struct WriteOptions {
  // .vdb: voxels bit-identical to this value are left inactive (sparse).
  float background = air_value;
  // Free text kept with the file (grid metadata "vplane_description" in a
  // .vdb, "description" in a sidecar); empty: none.
  std::string description;
};

enum class RawType { u8, u16, i16, f32 };
enum class Endian { little, big };

std::string_view raw_type_name(RawType t);      // "u8", "u16", "i16", "f32"
std::optional<RawType> raw_type_from_name(std::string_view name);
std::size_t raw_type_size(RawType t);

// Everything the sidecar says about a raw file.
struct RawHeader {
  Dims dims;
  RawType type = RawType::f32;
  Endian endian = Endian::little;
  glm::dvec3 spacing{1.0};
  std::uint64_t offset = 0;  // header bytes to skip at the start of the raw file
  std::string description;   // optional free text
};

// ---- OpenVDB ---------------------------------------------------------------

// Reads the float grid `grid_name` into a dense volume. The dense box is the
// one the writer recorded ("vplane_dims" metadata, voxel (0,0,0) at index
// (0,0,0)), else the active voxel bounding box; spacing is the transform's
// voxel size.
Volume read_vdb(const std::string& path, const std::string& grid_name = "density",
                const ReadOptions& options = {});

// Writes one FloatGrid named `grid_name`; voxels equal to options.background
// stay inactive, the dense box is stored as "vplane_dims" metadata.
void write_vdb(const std::string& path, const Volume& volume,
               const std::string& grid_name = "density", const WriteOptions& options = {});

// Names of the grids in a .vdb file (InputError if it is not one).
std::vector<std::string> vdb_grid_names(const std::string& path);

// ---- Raw + JSON sidecar ----------------------------------------------------

// The sidecar of FILE.raw is FILE.raw.json; given either name, these return
// the other half of the pair.
std::string sidecar_path(const std::string& path_of_raw_or_sidecar);
std::string raw_path(const std::string& path_of_raw_or_sidecar);

// Parses and checks a sidecar (not the raw file it describes).
RawHeader read_raw_header(const std::string& sidecar);

// Reads FILE.raw given either FILE.raw or FILE.raw.json; integer types are
// converted to float exactly.
Volume read_raw(const std::string& path_of_raw_or_sidecar, const ReadOptions& options = {});

// Writes FILE.raw and FILE.raw.json. For integer types every voxel must be
// finite and inside the type's range once rounded to the nearest integer,
// else InputError (and nothing is written).
void write_raw(const std::string& path_raw, const Volume& volume, RawType type = RawType::f32,
               Endian endian = Endian::little, const std::string& description = {});

// Labels (material ids) as u8 raw + sidecar.
void write_raw(const std::string& path_raw, const LabelVolume& labels,
               const std::string& description = {});
LabelVolume read_label_raw(const std::string& path_of_raw_or_sidecar);

// ---- NIfTI (.nii, .nii.gz) -------------------------------------------------

// What the header of a single-file NIfTI-1 or NIfTI-2 volume says, after the
// checks (dims, datatype, pixdim, scaling, offset, file size when not
// compressed). Spacing is |pixdim[1..3]|; the qform/sform are not applied
// (voxels stay in file order, i fastest), `orientation` only describes them.
struct NiftiHeader {
  int version = 1;                 // 1 or 2
  Dims dims;                       // dim[1..3] (1 past dim[0])
  glm::dvec3 spacing{1.0};
  std::string type;                // "u8", "i8", "u16", "i16", "u32", "i32", "f32", "f64"
  std::int64_t volumes = 1;        // dim[4] * ... * dim[dim[0]]; only the first is read
  double scl_slope = 0, scl_inter = 0;  // slope 0: no scaling
  std::uint64_t data_offset = 0;   // vox_offset as nifticlib applies it
  std::string orientation;         // e.g. "sform: i L->R, j P->A, k I->S" or "none"
};

NiftiHeader read_nifti_header(const std::string& path);

// The first 3-D volume of FILE.nii or FILE.nii.gz as float, scl_slope and
// scl_inter applied (when the slope is not 0).
Volume read_nifti(const std::string& path, const ReadOptions& options = {});

// ---- NRRD (.nrrd, .nhdr) ----------------------------------------------------

// What the header of a NRRD file says, after the checks. Spacing per axis:
// |spacings| or the length of the space direction; 1 where the file gives
// neither (or "nan", NRRD's unknown). Space directions and origin are not
// applied (voxels stay in file order, axis 0 fastest).
struct NrrdHeader {
  Dims dims;                // sizes of the first three axes (1 past dimension)
  glm::dvec3 spacing{1.0};
  std::string type;         // "u8", "i8", "u16", "i16", "u32", "i32", "f32", "f64"
  std::string encoding;     // teem's name: "raw", "gzip", "ascii", ...
  std::string endian;       // "little", "big" or "" (not needed for the type)
  std::vector<std::string> data_files;  // detached data (.nhdr); empty when attached
};

NrrdHeader read_nrrd_header(const std::string& path);

Volume read_nrrd(const std::string& path, const ReadOptions& options = {});

// ---- By extension ----------------------------------------------------------

enum class VolumeFormat { vdb, raw, nifti, nrrd };
// .vdb -> vdb; .raw or .json -> raw; .nii or .nii.gz -> nifti; .nrrd or
// .nhdr -> nrrd; anything else: InputError(path, ...).
VolumeFormat volume_format(const std::string& path);

// The format of an output name: vdb or raw; InputError for any other name,
// NIfTI and NRRD included (vplane reads those, it does not write them).
VolumeFormat output_volume_format(const std::string& path);

// "vdb", "raw", "nifti", "nrrd".
std::string_view volume_format_name(VolumeFormat f);

// The checks a read makes before it reads the data: for a raw pair the
// sidecar, the file size it implies and the memory limit; for NIfTI and NRRD
// the header checks and the memory limit; nothing for .vdb (its header is
// read in the read itself). For a progress line that should come only once
// the input is known to be readable.
void precheck_volume(const std::string& path);

// read_vdb, read_raw, read_nifti or read_nrrd by extension; `grid_name` is
// used for .vdb only.
Volume read_volume(const std::string& path, const ReadOptions& options = {},
                   const std::string& grid_name = "density");

// write_vdb ("density") or write_raw (f32, little endian) by extension;
// InputError for any other name (see output_volume_format).
void write_volume(const std::string& path, const Volume& volume, const WriteOptions& options = {});

}  // namespace vplane::datasets
