// vplane phantom: generate a seeded phantom (datasets/phantom.h) and write it
// as .vdb or raw + sidecar, optionally with its label volume. Prints one
// summary line on stdout; progress goes to stderr.
#include <unistd.h>

#include <cctype>
#include <chrono>
#include <climits>
#include <cstdio>
#include <string>

#include "datasets/atomic_file.h"
#include "datasets/error.h"
#include "datasets/phantom.h"
#include "datasets/volume_io.h"
#include "harness/commands.h"

namespace vplane::harness {

namespace {

using datasets::InputError;
using Clock = std::chrono::steady_clock;

std::string kind_list() {
  std::string s;
  for (auto name : datasets::phantom_kind_names()) {
    if (!s.empty()) s += ", ";
    s += name;
  }
  return s;
}

void print_usage() {
  std::printf(
      "usage: vplane phantom --kind KIND --out FILE.vdb|FILE.raw [--scale S] [--seed N]\n"
      "                      [--labels FILE.raw]\n"
      "\n"
      "Generate a seeded phantom volume and write it (atomically).\n"
      "\n"
      "  --kind KIND     %s\n"
      "  --scale S       sloth voxels per axis are multiplied by S, 1..8 (default 1)\n"
      "  --seed N        noise seed, 0..%lld (default 1); changes the noise only\n"
      "  --out FILE      FILE.vdb: float grid \"density\", air (-1000) left inactive;\n"
      "                  FILE.raw: f32 little endian with sidecar FILE.raw.json\n"
      "  --labels FILE   also write the material id of every voxel (datasets/materials.h)\n"
      "                  as FILE.raw, u8, with sidecar FILE.raw.json\n"
      "\n"
      "Prints: kind=K dims=WxHxD voxels=N seconds=T out=FILE\n",
      kind_list().c_str(), LLONG_MAX);
}

// Percentages on stderr once the work has taken over a second: rewritten in
// place on a terminal, one line per second otherwise (logs).
class Progress {
 public:
  explicit Progress(std::string label)
      : label_(std::move(label)), start_(Clock::now()), last_(start_), tty_(::isatty(2) != 0) {}

  void report(double fraction) {
    const auto now = Clock::now();
    if (now - start_ < std::chrono::seconds(1)) return;
    if (printed_ && now - last_ < (tty_ ? std::chrono::milliseconds(200) : std::chrono::seconds(1)))
      return;
    last_ = now;
    printed_ = true;
    std::fprintf(stderr, tty_ ? "\r%s %3.0f%%" : "%s %3.0f%%\n", label_.c_str(), 100.0 * fraction);
  }
  // A stage that may itself take a while (e.g. writing).
  void note(const std::string& what) {
    if (Clock::now() - start_ < std::chrono::seconds(1)) return;
    if (printed_ && tty_) std::fputc('\n', stderr);
    printed_ = false;
    std::fprintf(stderr, "%s\n", what.c_str());
  }
  void finish() {
    if (printed_ && tty_) std::fputc('\n', stderr);
    printed_ = false;
  }

 private:
  std::string label_;
  Clock::time_point start_, last_;
  bool tty_;
  bool printed_ = false;
};

bool ends_with_raw(const std::string& path) {
  if (path.size() < 4) return false;
  std::string ext = path.substr(path.size() - 4);
  for (char& c : ext) c = static_cast<char>(std::tolower(static_cast<unsigned char>(c)));
  return ext == ".raw";
}

}  // namespace

int cmd_phantom(Args& args) {
  args.accept({"kind", "scale", "seed", "out", "labels"});
  if (args.help()) {
    print_usage();
    return 0;
  }
  if (!args.positional().empty())
    throw InputError(args.command(), "unexpected argument '" + args.positional().front() + "' (see --help)");

  const std::string kind_name = args.require("kind");
  const auto kind = datasets::phantom_kind_from_name(kind_name);
  if (!kind) throw InputError(args.command(), "unknown --kind '" + kind_name + "' (kinds: " + kind_list() + ")");

  datasets::PhantomOptions options;
  options.kind = *kind;
  options.scale = static_cast<int>(args.get_int("scale", 1, 1, 8));
  options.seed = static_cast<std::uint64_t>(args.get_int("seed", 1, 0, LLONG_MAX));

  // Every output name is checked before the (possibly long) generation.
  const std::string out = args.require("out");
  if (datasets::output_volume_format(out) == datasets::VolumeFormat::raw && !ends_with_raw(out))
    throw InputError(out, "give the name of the .raw file; its sidecar is FILE.raw.json");
  datasets::check_output_directory(out);
  const auto labels = args.get("labels");
  if (labels) {
    if (!ends_with_raw(*labels))
      throw InputError(*labels, "labels are written as FILE.raw (u8) with sidecar FILE.raw.json");
    if (*labels == out) throw InputError(*labels, "--labels and --out name the same file");
    datasets::check_output_directory(*labels);
  }
  options.labels = labels.has_value();

  const auto start = Clock::now();
  Progress progress("vplane phantom: generating " + kind_name);
  options.progress = [&](double f) { progress.report(f); };
  datasets::Phantom phantom = datasets::make_phantom(options);
  progress.finish();

  progress.note("vplane phantom: writing " + out);
  datasets::WriteOptions write;
  write.description = phantom.description;
  datasets::write_volume(out, phantom.volume, write);
  if (labels) {
    progress.note("vplane phantom: writing " + *labels);
    datasets::write_raw(*labels, phantom.labels, phantom.description);
  }
  const double seconds = std::chrono::duration<double>(Clock::now() - start).count();

  std::printf("kind=%s dims=%s voxels=%lld seconds=%.2f out=%s\n", kind_name.c_str(),
              datasets::to_string(phantom.volume.dims()).c_str(),
              static_cast<long long>(phantom.volume.dims().count()), seconds, out.c_str());
  return 0;
}

}  // namespace vplane::harness
