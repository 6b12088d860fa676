// vplane protocol: runs an exploration protocol (harness/protocol.h) on
// every listed method side by side (harness/protocol_runner.h) and writes
// the images, steps.csv and steps.md.
#include <cstdio>
#include <filesystem>

#include "datasets/atomic_file.h"
#include "datasets/error.h"
#include "harness/commands.h"
#include "harness/interrupt.h"
#include "harness/protocol_runner.h"
#include "harness/run_info.h"

namespace vplane::harness {

int cmd_protocol(Args& args) {
  args.accept({"out", "runs", "warmup"});
  if (args.help()) {
    std::printf(
        "usage: vplane protocol FILE.json [--out DIR] [--runs N] [--warmup N]\n\n"
        "Runs an exploration protocol (README, \"Protocols\") on every listed method: the\n"
        "steps apply cumulatively; each step is timed N times from the same state (median,\n"
        "min, max), after --warmup untimed runs (default 0). Writes DIR/STEP-METHOD.exr and\n"
        ".png, DIR/STEP-vp-error.png (|vp - exact| x 16), DIR/steps.csv and DIR/steps.md.\n"
        "DIR defaults to the protocol's \"out\", relative to the protocol file.\n");
    return 0;
  }
  if (args.positional().size() != 1) throw datasets::InputError(args.command(), "expects one protocol file");
  Protocol p = load_protocol(args.positional()[0]);
  if (args.get("runs")) p.runs = static_cast<int>(args.get_int("runs", 5, 1, 1000));
  RunOptions ro;
  ro.warmup = static_cast<int>(args.get_int("warmup", 0, 0, 100));
  if (auto o = args.get("out"))
    ro.out = *o;
  else if (p.out)
    ro.out = p.dir.empty() ? *p.out : (std::filesystem::path(p.dir) / *p.out).string();
  else
    throw datasets::InputError(p.path, "no output directory: give --out DIR or \"out\" in the protocol");
  const ProtocolRun run = run_protocol(p, ro);
  const RunInfo info = run_info();
  std::string unfinished;
  for (const auto& u : run.unfinished) unfinished += (unfinished.empty() ? "" : ", ") + u;
  const std::string stopped =
      run.interrupted ? "interrupted by " + std::string(interrupt_name()) + "; not run: " + unfinished : "";
  if (run.interrupted && run.rows.empty()) {
    std::fprintf(stderr, "vplane: protocol %s: %s; no step finished, nothing written\n", p.path.c_str(), stopped.c_str());
    return 130;
  }
  const std::string md = steps_markdown(p, run) + (stopped.empty() ? "" : "\n**" + stopped + ".**\n") + "\n" +
                         info.markdown_line();
  // Each whole or not at all.
  datasets::write_file_atomically((std::filesystem::path(ro.out) / "steps.csv").string(), [&](std::ostream& o) {
    o << info.csv_comment() << (stopped.empty() ? "" : "# " + stopped + "\n") << steps_csv(run);
  });
  datasets::write_file_atomically((std::filesystem::path(ro.out) / "steps.md").string(),
                                  [&](std::ostream& o) { o << md; });
  std::printf("%s", md.c_str());
  std::printf("wrote %s/steps.csv, steps.md and %zu images\n", ro.out.c_str(), run.rows.size() * 2);
  if (run.interrupted) {
    std::fprintf(stderr, "vplane: protocol %s: %s; the finished steps are in %s/steps.csv\n", p.path.c_str(),
                 stopped.c_str(), ro.out.c_str());
    return 130;
  }
  return 0;
}

}  // namespace vplane::harness
