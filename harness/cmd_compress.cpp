// vplane compress: the paper's preparation step — average pairs of voxels
// along one axis (compress_pairs) and write the result in the format the
// output name asks for.
#include <chrono>
#include <cstdio>
#include <filesystem>
#include <string>

#include "datasets/atomic_file.h"
#include "datasets/error.h"
#include "datasets/volume.h"
#include "datasets/volume_io.h"
#include "harness/commands.h"

namespace vplane::harness {

namespace {

using datasets::InputError;
using Clock = std::chrono::steady_clock;

void print_usage() {
  std::printf(
      "usage: vplane compress --axis x|y|z FILE --out FILE [--grid NAME]\n"
      "                       [--nonfinite reject|zero|clamp]\n"
      "\n"
      "Average pairs of voxels along one axis (128x197x128 -> 128x197x64 along z);\n"
      "an odd last voxel is kept, the spacing along the axis doubles.\n"
      "\n"
      "  --axis A        x, y or z\n"
      "  --out FILE      FILE.vdb (float grid, air -1000 inactive) or FILE.raw (f32 +\n"
      "                  FILE.raw.json); the input may be either, or NIfTI (.nii,\n"
      "                  .nii.gz) or NRRD (.nrrd, .nhdr)\n"
      "  --grid NAME     grid to read from a .vdb input, also the output grid's name\n"
      "                  (default: density)\n"
      "  --nonfinite P   NaN/Inf voxels in the input: reject (default), zero or clamp\n"
      "\n"
      "Prints: axis=A dims=WxHxD compressed=WxHxD seconds=T out=FILE\n");
}

constexpr std::uintmax_t slow_file_bytes = std::uintmax_t{256} << 20;

}  // namespace

int cmd_compress(Args& args) {
  args.accept({"axis", "out", "grid", "nonfinite"});
  if (args.help()) {
    print_usage();
    return 0;
  }
  if (args.positional().empty()) throw InputError(args.command(), "missing input FILE (see --help)");
  if (args.positional().size() > 1)
    throw InputError(args.command(), "expected one input FILE, got " + std::to_string(args.positional().size()));
  const std::string in = args.positional().front();

  const std::string axis_name = args.require("axis");
  const int axis = axis_name == "x" ? 0 : axis_name == "y" ? 1 : axis_name == "z" ? 2 : -1;
  if (axis < 0) throw InputError(args.command(), "--axis must be x, y or z, got '" + axis_name + "'");

  datasets::ReadOptions read;
  if (auto p = args.get("nonfinite")) {
    auto policy = datasets::nonfinite_from_name(*p);
    if (!policy)
      throw InputError(args.command(), "--nonfinite must be reject, zero or clamp, got '" + *p + "'");
    read.nonfinite = *policy;
  }

  const auto in_format = datasets::volume_format(in);
  const auto grid = args.get("grid");
  if (grid && in_format != datasets::VolumeFormat::vdb)
    throw InputError(in, "--grid applies to .vdb files only");

  // Output checked before reading: a bad name fails at once.
  const std::string out = args.require("out");
  const auto out_format = datasets::output_volume_format(out);
  datasets::check_output_directory(out);

  datasets::precheck_volume(in);
  const auto start = Clock::now();
  std::error_code ec;
  const auto bytes = std::filesystem::file_size(
      in_format == datasets::VolumeFormat::raw ? datasets::raw_path(in) : in, ec);
  if (!ec && bytes >= slow_file_bytes)
    std::fprintf(stderr, "vplane compress: reading %s (%llu MiB)\n", in.c_str(),
                 static_cast<unsigned long long>(bytes >> 20));
  const datasets::Volume v = datasets::read_volume(in, read, grid.value_or("density"));
  const datasets::Volume c = datasets::compress_pairs(v, axis);

  if (Clock::now() - start > std::chrono::seconds(1))
    std::fprintf(stderr, "vplane compress: writing %s\n", out.c_str());
  datasets::WriteOptions write;
  write.description = "compressed along " + axis_name + " from " + in;
  if (out_format == datasets::VolumeFormat::vdb)
    datasets::write_vdb(out, c, grid.value_or("density"), write);
  else
    datasets::write_volume(out, c, write);

  const double seconds = std::chrono::duration<double>(Clock::now() - start).count();
  std::printf("axis=%s dims=%s compressed=%s seconds=%.2f out=%s\n", axis_name.c_str(),
              datasets::to_string(v.dims()).c_str(), datasets::to_string(c.dims()).c_str(), seconds,
              out.c_str());
  return 0;
}

}  // namespace vplane::harness
