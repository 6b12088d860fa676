// Running a protocol (harness/protocol.h) on its methods side by side: the
// engine of `vplane protocol` and `vplane table1`. Each step is timed
// `runs` times from the same state (the structure cloned before each run,
// untimed), after `warmup` untimed runs, methods interleaved run by run so
// that drift of the machine hits all alike.
#pragma once

#include <memory>
#include <string>
#include <vector>

#include <glm/vec4.hpp>

#include "datasets/volume.h"
#include "engine/renderer.h"
#include "harness/protocol.h"

namespace vplane::harness {

struct MethodStep {
  std::string step, method;
  std::vector<double> seconds;
  engine::Counters counters;
  engine::Bytes bytes;
  double rmse = 0.0, max_abs = 0.0;
  std::size_t peak_rss = 0;
  // vp with the carry policy: pixels outside its stated bound of the exact
  // image (colour TV / 2N + half an 8-bit step, alpha 1/2N, plus T_stop and
  // 1/N when rays stop early); -1 when not checked.
  long long outside_bound = -1;
  std::vector<glm::vec4> image;
  double median() const;
  double min() const;
  double max() const;
};

// The ratio num / den of two methods' times in one step, run by run: the
// methods of a run are timed back to back, so a ratio per run cancels the
// drift of the machine's speed between runs (a shared VM's medians moved by
// up to 50 % from run to run) that a ratio of two medians keeps. Median and
// quartiles over the runs both methods finished.
struct PairedRatio {
  double median = 0.0, q1 = 0.0, q3 = 0.0;
  std::size_t runs = 0;
};
PairedRatio paired_ratio(const MethodStep& num, const MethodStep& den);

struct ProtocolRun {
  std::string volume_name, camera, level;
  datasets::Dims dims;
  int width = 0, height = 0;
  std::vector<MethodStep> rows;             // step-major, methods in the listed order
  std::vector<std::vector<glm::vec4>> truth;  // the exact image of each step
  // Stopped by SIGINT or SIGTERM: `rows` holds the steps that finished, and
  // `unfinished` names the others.
  bool interrupted = false;
  std::vector<std::string> unfinished;
  const MethodStep* find(const std::string& step, const std::string& method) const;
};

struct RunOptions {
  std::string out;          // images go here (STEP-METHOD.exr/.png, STEP-vp-error.png); empty: none
  int warmup = 0;           // untimed runs of each step and method first
  bool keep_images = false;  // fill MethodStep::image
  // After the protocol's runs, a step goes on with more (interleaved as
  // before) until its fastest method has spent this many seconds in timed
  // runs, or until max_runs_factor x the protocol's runs: a 40 us edit
  // timed 15 times gave ratios whose quartiles spanned 3 x on a shared VM.
  double min_step_seconds = 0.0;
  int max_runs_factor = 20;
};

// Loads the volume (or makes the phantom), builds the scene, checks every
// step against it and the memory each method needs, then runs. Throws
// InputError for bad input before anything is written.
ProtocolRun run_protocol(const Protocol& p, const RunOptions& options);

// Pixels of a vp image outside the carry policy's bound of the exact image
// of `state` (colour TV / 2N + half an 8-bit step, alpha 1/2N, plus T_stop
// and 1/N when rays stop early), N = `cells`: the check behind
// MethodStep::outside_bound, also the viewer's.
long long count_outside_bound(const engine::Scene& scene, const engine::SceneState& state,
                              const std::vector<glm::vec4>& vp, const std::vector<glm::vec4>& exact, int cells);

// steps.csv rows (the header first) and the steps.md table.
std::string steps_csv(const ProtocolRun& run);
std::string steps_markdown(const Protocol& p, const ProtocolRun& run);

}  // namespace vplane::harness
