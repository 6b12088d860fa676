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

double pixel_estimate(const Renderer& renderer, int x, int y, std::vector<Renderer::Contribution>& cs) {
  const Scene& scene = renderer.scene();
  const int level = scene.pixel_level(renderer.state(), x, y);
  if (level == 0 || !renderer.contributions(x, y, cs)) return 0.0;
  const octree::Octree* tree = scene.tree(0);
  const Ray ray = scene.camera().ray(x, y);
  double e = 0.0, shown = 0.0;
  for (const Renderer::Contribution& c : cs) {
    e += double(c.weight) * (tree ? double(tree->leaf_spread(scene.sample_point(ray, c.key, level))) : 1.0);
    shown += double(c.weight);
  }
  // What the coarse ray left vacant may hold fine detail the averaging
  // lost (thin parts): the vacant share times the range of the first
  // visible level-0 leaf along the ray, if there is one.
  const double vacant = 1.0 - std::min(1.0, shown);
  if (tree && vacant > 1e-3 && ray.hits()) {
    octree::Octree::RayCursor cur(*tree, ray.origin, ray.dir);
    const double a = cur.next(ray.t0).a;
    if (a < ray.t1) e += vacant * double(tree->leaf_spread(ray.origin + ray.dir * a));
  }
  return e * double(scene.factor(level) - 1);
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
  const Scene& scene = renderer.scene();
  const int w = scene.width(), h = scene.height();
  ProgressiveResult res;
  Clock::duration work{};
  const int top = renderer.state().base;
  int level = top;  // the coarsest level of a covered pixel
  std::size_t refined = 0;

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
  auto reached = [&](int l) {
    level = l;
    res.level = l;
    if (hooks.pass_done) hooks.pass_done(renderer, l);
  };

  auto t0 = Clock::now();
  renderer.render(res.counters);
  work += Clock::now() - t0;
  reached(top);
  if (point(true)) return res;
  if (top == 0) {
    res.stopped_by = "level 0";
    return res;
  }

  if (renderer.method() == Method::exact) {
    // Each level from scratch: every covered pixel at once.
    std::vector<std::uint32_t> all;
    for (int y = 0; y < h; ++y)
      for (int x = 0; x < w; ++x)
        if (scene.covers(x, y)) all.push_back(static_cast<std::uint32_t>(y * w + x));
    for (int l = top - 1; l >= 0; --l) {
      t0 = Clock::now();
      renderer.refine_pixels(all, l, res.counters);
      work += Clock::now() - t0;
      refined += all.size();
      reached(l);
      if (point(true)) return res;
    }
    res.stopped_by = "level 0";
    return res;
  }

  // vp, sb: the queue. Pixels still to refine (covered, above level 0),
  // their estimates, and how many pixels sit at each level.
  t0 = Clock::now();
  const auto n = static_cast<std::size_t>(w) * h;
  std::vector<double> est(n, 0.0);
  std::vector<std::uint32_t> open;
  std::vector<std::size_t> at_level(static_cast<std::size_t>(top) + 1, 0);
  for (int y = 0; y < h; ++y)
    for (int x = 0; x < w; ++x)
      if (scene.covers(x, y)) {
        open.push_back(static_cast<std::uint32_t>(y * w + x));
        ++at_level[static_cast<std::size_t>(top)];
      }
  auto estimate = [&](std::span<const std::uint32_t> pixels) {
    tbb::parallel_for(tbb::blocked_range<std::size_t>(0, pixels.size(), 256), [&](const tbb::blocked_range<std::size_t>& r) {
      std::vector<Renderer::Contribution> cs;
      for (std::size_t i = r.begin(); i < r.end(); ++i) {
        const std::uint32_t p = pixels[i];
        est[p] = pixel_estimate(renderer, static_cast<int>(p % static_cast<std::uint32_t>(w)),
                                static_cast<int>(p / static_cast<std::uint32_t>(w)), cs);
      }
    });
  };
  estimate(open);
  auto level_of = [&](std::uint32_t p) {
    return scene.pixel_level(renderer.state(), static_cast<int>(p % static_cast<std::uint32_t>(w)),
                             static_cast<int>(p / static_cast<std::uint32_t>(w)));
  };
  auto in_roi = [&](std::uint32_t p) {
    return options.roi && options.roi->contains(static_cast<int>(p % static_cast<std::uint32_t>(w)),
                                                static_cast<int>(p / static_cast<std::uint32_t>(w)), w);
  };
  // Strict total order: region first, then larger estimates, then index.
  auto before = [&](std::uint32_t a, std::uint32_t b) {
    const bool ra = in_roi(a), rb = in_roi(b);
    if (ra != rb) return ra;
    if (est[a] != est[b]) return est[a] > est[b];
    return a < b;
  };
  const std::size_t batch_size = std::max<std::size_t>(1, (open.size() + static_cast<std::size_t>(options.batches) - 1) /
                                                              static_cast<std::size_t>(options.batches));
  const Clock::duration est0 = Clock::now() - t0;
  work += est0;
  res.estimate_s += seconds(est0);
  std::vector<std::uint32_t> batch;
  while (!open.empty()) {
    t0 = Clock::now();
    // The next batch: the first batch_size pixels in the order, but never
    // region and other pixels mixed.
    std::size_t k = std::min(batch_size, open.size());
    std::nth_element(open.begin(), open.begin() + static_cast<std::ptrdiff_t>(k - 1), open.end(), before);
    if (options.roi) {
      std::sort(open.begin(), open.begin() + static_cast<std::ptrdiff_t>(k), before);
      if (in_roi(open[0]))
        while (k > 1 && !in_roi(open[k - 1])) --k;
    }
    batch.assign(open.begin(), open.begin() + static_cast<std::ptrdiff_t>(k));
    std::sort(batch.begin(), batch.end());  // memory order for the refinement
    const Clock::duration sel = Clock::now() - t0;
    // One level finer each; the batch's pixels may sit at different
    // levels, so one call per level they come from.
    t0 = Clock::now();
    std::vector<std::vector<std::uint32_t>> groups(static_cast<std::size_t>(top) + 1);
    for (std::uint32_t p : batch)
      groups[static_cast<std::size_t>(level_of(p))].push_back(p);
    for (int l = top; l >= 1; --l) {
      auto& g = groups[static_cast<std::size_t>(l)];
      if (!g.empty()) renderer.refine_pixels(g, l - 1, res.counters);
      at_level[static_cast<std::size_t>(l)] -= g.size();
      at_level[static_cast<std::size_t>(l) - 1] += g.size();
    }
    const Clock::duration ref = Clock::now() - t0;
    t0 = Clock::now();
    estimate(batch);
    // Pixels at level 0 leave the queue.
    open.erase(std::remove_if(open.begin(), open.end(), [&](std::uint32_t p) { return level_of(p) == 0; }), open.end());
    const Clock::duration sel2 = Clock::now() - t0;
    work += sel + ref + sel2;
    res.estimate_s += seconds(sel + sel2);
    refined += batch.size();
    // Levels every covered pixel has now reached.
    int coarsest = 0;
    for (int l = top; l >= 0; --l)
      if (at_level[static_cast<std::size_t>(l)] > 0) {
        coarsest = l;
        break;
      }
    bool end = false;
    while (level > coarsest) {
      reached(level - 1);
      end = true;
    }
    if (point(end)) return res;
  }
  res.stopped_by = "level 0";
  return res;
}

}  // namespace vplane::engine
