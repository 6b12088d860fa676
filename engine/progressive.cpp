#include "engine/progressive.h"

#include <algorithm>
#include <chrono>
#include <cmath>
#include <numeric>
#include <stdexcept>

#include <tbb/blocked_range.h>
#include <tbb/parallel_for.h>

namespace vplane::engine {

namespace {

using Clock = std::chrono::steady_clock;

double seconds(Clock::duration d) { return std::chrono::duration<double>(d).count(); }

}  // namespace

std::vector<std::uint32_t> pass_order(const Renderer& renderer, int from, const std::optional<Region>& roi,
                                      std::size_t& roi_count) {
  const Scene& scene = renderer.scene();
  const int w = scene.width(), h = scene.height();
  const auto n = static_cast<std::size_t>(w) * h;
  // Estimates of every pixel; -1 marks a pixel no ray of which meets the
  // volume (never refined: there is nothing there).
  std::vector<double> est(n, -1.0);
  const octree::Octree* tree = scene.tree(0);
  tbb::parallel_for(tbb::blocked_range<int>(0, h), [&](const tbb::blocked_range<int>& r) {
    std::vector<Renderer::Contribution> cs;
    for (int y = r.begin(); y < r.end(); ++y)
      for (int x = 0; x < w; ++x) {
        if (!scene.covers(x, y)) continue;
        double e = 0.0;
        if (renderer.contributions(x, y, cs))
          for (const Renderer::Contribution& c : cs)
            e += double(c.weight) *
                 (tree ? double(tree->leaf_spread(scene.sample_point(x, y, c.key, from))) : 1.0);
        est[static_cast<std::size_t>(y) * w + x] = e;
      }
  });
  std::vector<std::uint32_t> order;
  order.reserve(n);
  for (std::size_t i = 0; i < n; ++i)
    if (est[i] >= 0.0) order.push_back(static_cast<std::uint32_t>(i));
  auto in_roi = [&](std::uint32_t i) {
    return roi && roi->contains(static_cast<int>(i % static_cast<std::uint32_t>(w)),
                                static_cast<int>(i / static_cast<std::uint32_t>(w)), w);
  };
  std::stable_sort(order.begin(), order.end(), [&](std::uint32_t a, std::uint32_t b) {
    const bool ra = in_roi(a), rb = in_roi(b);
    if (ra != rb) return ra;
    return est[a] > est[b];
  });
  roi_count = 0;
  while (roi_count < order.size() && in_roi(order[roi_count])) ++roi_count;
  return order;
}

ProgressiveResult run_progressive(Renderer& renderer, const ProgressiveOptions& options,
                                  const ProgressiveHooks& hooks) {
  if (!(options.budget_s > 0.0)) throw std::invalid_argument("progressive: the time budget must be positive");
  if (!(options.target_rmse >= 0.0) || !std::isfinite(options.target_rmse))
    throw std::invalid_argument("progressive: the error target must be finite and >= 0");
  if (options.batches < 1 || options.batches > 1 << 20)
    throw std::invalid_argument("progressive: batches per pass must be in [1, 2^20]");
  if (options.target_rmse > 0.0 && !hooks.error)
    throw std::invalid_argument("progressive: an error target needs an error measure (a reference image)");
  ProgressiveResult res;
  Clock::duration work{};
  int level = renderer.state().base;
  std::size_t refined = 0;
  const bool whole_levels = renderer.method() == Method::exact;

  // One point of the log; true when a stop condition holds.
  auto point = [&](bool pass_end) {
    AnytimePoint p;
    p.elapsed_s = seconds(work);
    p.samples = res.counters.samples;
    if (hooks.error) p.rmse = hooks.error(renderer);
    p.level = level;
    p.refined = refined;
    p.pass_end = pass_end;
    res.log.push_back(p);
    if (options.target_rmse > 0.0 && p.rmse <= options.target_rmse) return res.stopped_by = "target", true;
    if (p.elapsed_s >= options.budget_s) return res.stopped_by = "budget", true;
    if (hooks.stop && hooks.stop()) return res.stopped_by = "interrupted", true;
    return false;
  };

  auto t0 = Clock::now();
  renderer.render(res.counters);
  work += Clock::now() - t0;
  res.level = level;
  if (hooks.pass_done) hooks.pass_done(renderer, level);
  if (point(true)) return res;

  while (level > 0) {
    const int to = level - 1;
    t0 = Clock::now();
    std::size_t roi_count = 0;
    const std::vector<std::uint32_t> order = pass_order(renderer, level, whole_levels ? std::nullopt : options.roi,
                                                        roi_count);
    const Clock::duration est = Clock::now() - t0;
    work += est;
    res.estimate_s += seconds(est);
    // Batches: the region of interest as one, then the rest in equal parts
    // (exact: the whole level at once, from scratch).
    std::vector<std::size_t> cuts{0};
    if (whole_levels) {
      cuts.push_back(order.size());
    } else {
      if (roi_count > 0) cuts.push_back(roi_count);
      const std::size_t rest = order.size() - roi_count;
      const auto b = static_cast<std::size_t>(options.batches);
      for (std::size_t k = 1; k <= b; ++k) {
        const std::size_t c = roi_count + (rest * k) / b;
        if (c > cuts.back()) cuts.push_back(c);
      }
    }
    level = to;
    refined = 0;
    for (std::size_t k = 0; k + 1 < cuts.size(); ++k) {
      const std::span<const std::uint32_t> batch(order.data() + cuts[k], cuts[k + 1] - cuts[k]);
      t0 = Clock::now();
      renderer.refine_pixels(batch, to, res.counters);
      work += Clock::now() - t0;
      refined = cuts[k + 1];
      const bool end = k + 2 == cuts.size();
      if (end) {
        res.level = to;
        if (hooks.pass_done) hooks.pass_done(renderer, to);
      }
      if (point(end)) return res;
    }
    if (cuts.size() == 1) {  // no covered pixel: nothing to refine
      res.level = to;
      if (hooks.pass_done) hooks.pass_done(renderer, to);
      if (point(true)) return res;
    }
  }
  res.stopped_by = "level 0";
  return res;
}

}  // namespace vplane::engine
