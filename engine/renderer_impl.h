// Template definitions for engine/renderer.h.
#pragma once

#include <algorithm>

#include <tbb/blocked_range.h>
#include <tbb/blocked_range2d.h>
#include <tbb/combinable.h>
#include <tbb/parallel_for.h>

namespace vplane::engine {

template <class F>
void for_pixels(int x0, int y0, int x1, int y1, Counters& total, F&& f, std::int64_t serial_below) {
  if (x0 >= x1 || y0 >= y1) return;
  if (std::int64_t(x1 - x0) * (y1 - y0) <= serial_below) {
    Counters c;
    for (int y = y0; y < y1; ++y)
      for (int x = x0; x < x1; ++x) f(x, y, c);
    total += c;
    return;
  }
  tbb::combinable<Counters> local;
  // 8 x 8 tiles (one 8^3 brick column of an ortho-z view: 16 x 16 measured
  // 25 % slower from cache misses): each pixel depends only on its own ray, so the image
  // does not depend on how tiles are scheduled; counters are integer sums.
  tbb::parallel_for(tbb::blocked_range2d<int>(y0, y1, 8, x0, x1, 8), [&](const tbb::blocked_range2d<int>& r) {
    Counters& c = local.local();
    for (int y = r.rows().begin(); y < r.rows().end(); ++y)
      for (int x = r.cols().begin(); x < r.cols().end(); ++x) f(x, y, c);
  });
  local.combine_each([&](const Counters& c) { total += c; });
}

template <class F>
void for_rows(int y0, int y1, std::int64_t pixels, Counters& total, F&& f) {
  if (y0 >= y1) return;
  if (pixels <= serial_pixels) {
    Counters c;
    f(y0, y1, c);
    total += c;
    return;
  }
  tbb::combinable<Counters> local;
  tbb::parallel_for(tbb::blocked_range<int>(y0, y1, 8),
                    [&](const tbb::blocked_range<int>& r) { f(r.begin(), r.end(), local.local()); });
  local.combine_each([&](const Counters& c) { total += c; });
}

template <class F>
void for_pixel_list(std::span<const std::uint32_t> pixels, int width, Counters& total, F&& f) {
  if (pixels.empty()) return;
  if (pixels.size() <= static_cast<std::size_t>(serial_sampling_pixels)) {
    Counters c;
    for (std::uint32_t p : pixels)
      f(static_cast<int>(p % static_cast<std::uint32_t>(width)), static_cast<int>(p / static_cast<std::uint32_t>(width)), c);
    total += c;
    return;
  }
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
  for_pixels(
      r.region.x0, r.region.y0, r.region.x1, r.region.y1, counters,
      [&](int x, int y, Counters& c) { f(x, y, before, r, c); }, serial_sampling_pixels);
}

template <class F>
void Renderer::refine_listed(std::span<const std::uint32_t> pixels, int level, Counters& counters, F&& f) {
  const SceneState before = state_;
  const std::vector<std::uint32_t> changed = lower_pixel_levels(pixels, level);
  const Refinement r = whole(level);
  for_pixel_list(changed, scene_.width(), counters, [&](int x, int y, Counters& c) { f(x, y, before, r, c); });
}

template <class F>
void Renderer::refine_listed_fronts(std::span<const FrontRefinement> list, Counters& counters, F&& f) {
  const SceneState before = state_;
  const std::vector<std::uint32_t> changed = advance_fronts(list);
  const int w = scene_.width();
  for_pixel_list(changed, w, counters, [&](int x, int y, Counters& c) {
    const std::size_t p = static_cast<std::size_t>(y) * w + x;
    Refinement r = whole(0);
    r.key_lo = before.fine_until.empty() ? 0 : before.fine_until[p];
    r.key_hi = state_.fine_until[p];
    f(x, y, before, r, c);
  });
}

template <class F>
void Renderer::refine_listed_segments(std::span<const SegmentRefinement> list, Counters& counters, F&& f) {
  const SceneState before = state_;
  std::vector<KeySpan> spans;
  std::vector<std::size_t> starts;
  const std::vector<std::uint32_t> changed = advance_segments(list, spans, starts);
  const int w = scene_.width();
  for_pixel_list(changed, w, counters, [&](int x, int y, Counters& c) {
    const auto p = static_cast<std::uint32_t>(y * w + x);
    const auto i = static_cast<std::size_t>(std::lower_bound(changed.begin(), changed.end(), p) - changed.begin());
    f(x, y, before, std::span<const KeySpan>(spans.data() + starts[i], starts[i + 1] - starts[i]), c);
  });
}

template <class Walk>
void continue_reopened(VirtualPlane& plane, RayEnd& end, int x, int y, double stop_t, Counters& c, Walk&& walk) {
  if (!end.terminated) return;
  const double t = plane.transmittance(x, y);
  if (t < stop_t) return;
  thread_local std::vector<Sample> s;
  s.clear();
  end = walk(end.next, t, s);
  ++c.continued;
  if (!s.empty()) c.cells_written += plane.fill(x, y, s);
}

// After an edit that dropped the samples behind a full net
// (PlaneConfig::stop_at_full): the ray continues from the first dropped one.
inline void note_dropped(std::uint32_t dropped_from, RayEnd& end) {
  if (dropped_from == UINT32_MAX) return;
  if (!end.terminated || dropped_from < end.next) end = {dropped_from, true};
}
inline void note_dropped(const EditStats& st, RayEnd& end) { note_dropped(st.dropped_from, end); }

template <class Walk>
bool apply_refinement(VirtualPlane& plane, int x, int y, std::span<const Replacement> reps,
                      std::span<const Sample> added, RayEnd& end, double stop_t, Counters& c, Walk&& walk) {
  if (reps.empty() && added.empty()) return false;
  if (!reps.empty()) {
    const EditStats st = plane.refine(x, y, reps);
    c.cells_written += st.cells_written;
    note_dropped(st, end);
  }
  // A ray that stopped early holds nothing from end.next on (a replacement
  // that fills the net drops what lies behind and moves end.next to the
  // first dropped key): fine samples there would own no cell, and the ray
  // takes them again if cells reopen. So none is inserted there.
  if (end.terminated)
    added = added.first(static_cast<std::size_t>(
        std::lower_bound(added.begin(), added.end(), end.next, [](const Sample& s, std::uint32_t k) { return s.id < k; }) -
        added.begin()));
  if (!added.empty()) {
    const EditStats st = plane.insert(x, y, added);
    c.cells_written += st.cells_written;
    note_dropped(st, end);
  }
  ++c.pixels;
  continue_reopened(plane, end, x, y, stop_t, c, walk);
  return true;
}

}  // namespace vplane::engine
