// The progressive renderer: a coarse image at once from a level of the
// pyramid (samples 2^L steps apart, opacity corrected), then passes that
// take every pixel one level finer until level 0, a time budget or an error
// target. In a pass each pixel's coarse samples A are replaced by the finer
// level's samples B_1..B_m along A's segment through the renderer's own
// refinement: the virtual plane's newstp operator for vp (with the
// intensification or reduction it implies), node insertion for the sample
// buffer (what Ke and Chang built it for), and for exact a re-render of the
// whole level from scratch.
//
// Order (vp, sb): one queue over all pixels. Each batch takes the pixels
// with the largest error estimate one level finer, then estimates them
// again: the pixels of the region of interest first (until they reach
// level 0), then by the estimate, largest first (ties by pixel index). A
// pixel's estimate at level L is (2^L - 1) times the sum over its samples of
// the value range of the level-0 octree leaf the sample lies in times the
// share of the pixel the sample holds (for vp the cells it owns over K^2),
// plus the share the coarse ray left vacant times the range of the first
// visible level-0 leaf on the ray (thin parts the averaging lost): where the
// data vary and the sample shows, a coarse sample is wrong. So a
// detailed pixel may reach level 0 before a flat one leaves the first
// level; a level's pass is done when the last pixel reaches it. exact
// re-renders each level whole. After each batch the anytime log gets a point
// and the stop conditions are checked.
#pragma once

#include <cstdint>
#include <functional>
#include <limits>
#include <optional>
#include <string>
#include <vector>

#include "engine/renderer.h"

namespace vplane::engine {

struct ProgressiveOptions {
  double budget_s = std::numeric_limits<double>::infinity();  // work time, s
  double target_rmse = 0.0;  // stop at or below this measured error (0 = off)
  std::optional<Region> roi;  // refined first in every pass
  int batches = 16;           // vp, sb: a batch is 1/batches of the covered pixels
};

struct AnytimePoint {
  double elapsed_s = 0.0;     // work time since the start (hooks excluded)
  std::uint64_t samples = 0;  // volume samples taken so far
  double rmse = std::numeric_limits<double>::quiet_NaN();  // from the error hook, NaN without one
  int level = 0;              // the coarsest level any covered pixel is at
  std::size_t refined = 0;    // pixel refinements (one level each) so far
  bool pass_end = false;      // the point at which `level` was reached
};

struct ProgressiveHooks {
  // Error of the renderer's current image (not timed); empty = none.
  std::function<double(const Renderer&)> error;
  // When every covered pixel has reached `level` (not timed).
  std::function<void(const Renderer&, int level)> pass_done;
  // Polled between batches: true stops the run (an interruption).
  std::function<bool()> stop;
};

struct ProgressiveResult {
  std::vector<AnytimePoint> log;
  int level = 0;           // finest level every covered pixel reached
  std::string stopped_by;  // "level 0", "budget", "target", "interrupted"
  Counters counters;
  double estimate_s = 0.0;  // of elapsed, the time spent ordering pixels
};

// Runs the schedule on a renderer made for the scene with state.base = the
// first level, nothing rendered yet (a base of 0 renders once). Throws
// std::invalid_argument for bad options.
ProgressiveResult run_progressive(Renderer& renderer, const ProgressiveOptions& options,
                                  const ProgressiveHooks& hooks = {});

// The error estimate of pixel (x, y) at its current level (see above);
// `scratch` is reused between calls.
double pixel_estimate(const Renderer& renderer, int x, int y, std::vector<Renderer::Contribution>& scratch);

}  // namespace vplane::engine
