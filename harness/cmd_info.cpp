// vplane info: what a volume file holds — dims, spacing, value range, voxel
// count — and how a transfer function (default: the sloth's) splits its
// voxels into classes.
#include <unistd.h>

#include <chrono>
#include <cstdio>
#include <filesystem>
#include <string>
#include <vector>

#include "datasets/error.h"
#include "datasets/transfer_function.h"
#include "datasets/volume.h"
#include "datasets/volume_io.h"
#include "harness/commands.h"

namespace vplane::harness {

namespace {

using datasets::InputError;
using Clock = std::chrono::steady_clock;

void print_usage() {
  std::printf(
      "usage: vplane info FILE [--tf TF.json] [--grid NAME] [--nonfinite reject|zero|clamp]\n"
      "\n"
      "Print dims (WxHxD), spacing, value range and voxel count of a volume\n"
      "(FILE.vdb, FILE.raw or FILE.raw.json, NIfTI FILE.nii or FILE.nii.gz, NRRD\n"
      "FILE.nrrd or FILE.nhdr), and the voxels per class of a transfer function.\n"
      "\n"
      "  --tf TF.json    transfer function (default: the sloth's, datasets/sloth.tf.json)\n"
      "  --grid NAME     grid to read from a .vdb (default: density)\n"
      "  --nonfinite P   NaN/Inf voxels: reject (default), zero (map to -1000) or\n"
      "                  clamp (NaN -> -1000, +-Inf -> the largest/smallest finite value)\n");
}

// Large files take a while to read and classify; say what is happening then.
void note(const std::string& what) { std::fprintf(stderr, "vplane info: %s\n", what.c_str()); }
constexpr std::uintmax_t slow_file_bytes = std::uintmax_t{256} << 20;

}  // namespace

int cmd_info(Args& args) {
  args.accept({"tf", "grid", "nonfinite"});
  if (args.help()) {
    print_usage();
    return 0;
  }
  if (args.positional().empty()) throw InputError(args.command(), "missing FILE (see --help)");
  if (args.positional().size() > 1)
    throw InputError(args.command(), "expected one FILE, got " + std::to_string(args.positional().size()));
  const std::string file = args.positional().front();

  datasets::ReadOptions read;
  if (auto p = args.get("nonfinite")) {
    auto policy = datasets::nonfinite_from_name(*p);
    if (!policy)
      throw InputError(args.command(), "--nonfinite must be reject, zero or clamp, got '" + *p + "'");
    read.nonfinite = *policy;
  }
  std::size_t mapped = 0;
  read.mapped = &mapped;

  const auto format = datasets::volume_format(file);
  const auto grid = args.get("grid");
  if (grid && format != datasets::VolumeFormat::vdb)
    throw InputError(file, "--grid applies to .vdb files only");

  // The transfer function first: a bad one fails before a long read.
  const auto tf_path = args.get("tf");
  const datasets::TransferFunction tf =
      tf_path ? datasets::TransferFunction::load(*tf_path) : datasets::TransferFunction::sloth_default();

  datasets::precheck_volume(file);
  std::error_code ec;
  const auto data_file = format == datasets::VolumeFormat::raw ? datasets::raw_path(file) : file;
  const auto bytes = std::filesystem::file_size(data_file, ec);
  if (!ec && bytes >= slow_file_bytes)
    note("reading " + file + " (" + std::to_string(bytes >> 20) + " MiB)");
  const auto start = Clock::now();
  const datasets::Volume v = datasets::read_volume(file, read, grid.value_or("density"));

  const auto range = datasets::value_range(v);
  const int n = tf.class_count();
  std::vector<std::uint64_t> counts(static_cast<std::size_t>(n) + 1, 0);  // last: transparent
  const auto& data = v.data();
  const std::size_t slab = static_cast<std::size_t>(v.dims().x * v.dims().y);
  bool noted = false;
  for (std::size_t i = 0; i < data.size(); ++i) {
    const int c = tf.classify(data[i]);
    ++counts[c < 0 ? static_cast<std::size_t>(n) : static_cast<std::size_t>(c)];
    if (!noted && i % slab == 0 && Clock::now() - start > std::chrono::seconds(1)) {
      note("classifying " + std::to_string(data.size()) + " voxels");
      noted = true;
    }
  }

  const auto total = static_cast<double>(data.size());
  std::printf("file: %s\n", file.c_str());
  if (format == datasets::VolumeFormat::vdb) {
    std::printf("format: vdb, grid '%s'\n", grid.value_or("density").c_str());
  } else if (format == datasets::VolumeFormat::raw) {
    const auto h = datasets::read_raw_header(datasets::sidecar_path(file));
    std::printf("format: raw, %s %s endian\n", std::string(datasets::raw_type_name(h.type)).c_str(),
                h.endian == datasets::Endian::little ? "little" : "big");
  } else if (format == datasets::VolumeFormat::nifti) {
    const auto h = datasets::read_nifti_header(file);
    std::printf("format: nifti-%d, %s", h.version, h.type.c_str());
    if (h.scl_slope != 0) std::printf(", scl_slope %g scl_inter %g", h.scl_slope, h.scl_inter);
    if (h.volumes > 1) std::printf(", first of %lld volumes", static_cast<long long>(h.volumes));
    std::printf("\norientation: %s (not applied: voxels in file order)\n", h.orientation.c_str());
  } else {
    const auto h = datasets::read_nrrd_header(file);
    std::printf("format: nrrd, %s, %s encoding%s%s", h.type.c_str(), h.encoding.c_str(),
                h.endian.empty() ? "" : ", ", h.endian.empty() ? "" : (h.endian + " endian").c_str());
    for (const auto& d : h.data_files) std::printf(", data file %s", d.c_str());
    std::printf("\n");
  }
  std::printf("dims: %s\n", datasets::to_string(v.dims()).c_str());
  std::printf("spacing: %g %g %g\n", v.spacing().x, v.spacing().y, v.spacing().z);
  std::printf("voxels: %zu\n", data.size());
  if (range.min <= range.max)
    std::printf("range: %g .. %g\n", static_cast<double>(range.min), static_cast<double>(range.max));
  else
    std::printf("range: none (no finite voxels)\n");
  if (mapped)
    std::printf("non-finite: %zu voxels mapped (--nonfinite %s)\n", mapped,
                read.nonfinite == datasets::ReadOptions::NonFinite::zero ? "zero" : "clamp");
  std::printf("transfer function: %s\n", tf_path ? tf_path->c_str() : "sloth default");
  std::printf("  %-16s %12s %8s\n", "class", "voxels", "percent");
  auto row = [&](const std::string& name, std::uint64_t count) {
    std::printf("  %-16s %12llu %7.2f%%\n", name.c_str(), static_cast<unsigned long long>(count),
                total > 0 ? 100.0 * static_cast<double>(count) / total : 0.0);
  };
  for (int c = 0; c < n; ++c) row(tf.at(c).name, counts[static_cast<std::size_t>(c)]);
  row("transparent", counts[static_cast<std::size_t>(n)]);
  return 0;
}

}  // namespace vplane::harness
