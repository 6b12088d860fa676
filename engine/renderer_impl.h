// Template definitions for engine/renderer.h.
#pragma once

#include <tbb/blocked_range.h>
#include <tbb/blocked_range2d.h>
#include <tbb/combinable.h>
#include <tbb/parallel_for.h>

namespace vplane::engine {

template <class F>
void for_pixels(int x0, int y0, int x1, int y1, Counters& total, F&& f) {
  if (x0 >= x1 || y0 >= y1) return;
  tbb::combinable<Counters> local;
  // 16 x 16 tiles: each pixel depends only on its own ray, so the image
  // does not depend on how tiles are scheduled; counters are integer sums.
  tbb::parallel_for(tbb::blocked_range2d<int>(y0, y1, 16, x0, x1, 16), [&](const tbb::blocked_range2d<int>& r) {
    Counters& c = local.local();
    for (int y = r.rows().begin(); y < r.rows().end(); ++y)
      for (int x = r.cols().begin(); x < r.cols().end(); ++x) f(x, y, c);
  });
  local.combine_each([&](const Counters& c) { total += c; });
}

template <class F>
void for_pixel_list(std::span<const std::uint32_t> pixels, int width, Counters& total, F&& f) {
  if (pixels.empty()) return;
  tbb::combinable<Counters> local;
  tbb::parallel_for(tbb::blocked_range<std::size_t>(0, pixels.size(), 64), [&](const tbb::blocked_range<std::size_t>& r) {
    Counters& c = local.local();
    for (std::size_t i = r.begin(); i < r.end(); ++i)
      f(static_cast<int>(pixels[i] % static_cast<std::uint32_t>(width)),
        static_cast<int>(pixels[i] / static_cast<std::uint32_t>(width)), c);
  });
  local.combine_each([&](const Counters& c) { total += c; });
}

template <class F>
void Renderer::refine_region(const Refinement& r, Counters& counters, F&& f) {
  const SceneState before = state_;
  state_.refinements.push_back(r);
  for_pixels(r.region.x0, r.region.y0, r.region.x1, r.region.y1, counters,
             [&](int x, int y, Counters& c) { f(x, y, before, r, c); });
}

template <class F>
void Renderer::refine_listed(std::span<const std::uint32_t> pixels, int level, Counters& counters, F&& f) {
  const SceneState before = state_;
  const std::vector<std::uint32_t> changed = lower_pixel_levels(pixels, level);
  const Refinement r = whole(level);
  for_pixel_list(changed, scene_.width(), counters, [&](int x, int y, Counters& c) { f(x, y, before, r, c); });
}

template <class Walk>
void continue_reopened(VirtualPlane& plane, RayEnd& end, int x, int y, double stop_log_t, Counters& c, Walk&& walk) {
  if (!end.terminated) return;
  const double log_t = plane.log_transmittance(x, y);
  if (log_t < stop_log_t) return;
  thread_local std::vector<Sample> s;
  s.clear();
  end = walk(end.next, log_t, s);
  ++c.continued;
  if (!s.empty()) c.cells_written += plane.fill(x, y, s);
}

template <class Walk>
bool apply_refinement(VirtualPlane& plane, int x, int y, std::span<const Replacement> reps,
                      std::span<const Sample> added, RayEnd& end, double stop_log_t, Counters& c, Walk&& walk) {
  if (reps.empty() && added.empty()) return false;
  if (!reps.empty()) c.cells_written += plane.refine(x, y, reps).cells_written;
  if (!added.empty()) c.cells_written += plane.insert(x, y, added).cells_written;
  ++c.pixels;
  continue_reopened(plane, end, x, y, stop_log_t, c, walk);
  return true;
}

}  // namespace vplane::engine
