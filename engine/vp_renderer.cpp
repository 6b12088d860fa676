// The virtual-plane renderer: rays fill a plane of K x K cells per pixel;
// edits and refinements change the cells of the selected samples only, and
// a ray is continued from where it stopped when an edit leaves its pixel
// short of cells (the reduction tool's "continue this ray").
#include <algorithm>
#include <cmath>
#include <memory>
#include <stdexcept>
#include <optional>

#include "engine/renderer.h"
#include "engine/tool_math.h"

namespace vplane::engine {

namespace {

class VpRenderer final : public Renderer {
 public:
  VpRenderer(const Scene& scene, const SceneState& state, const PlaneConfig& config, VpRays rays)
      : Renderer(scene, state), config_(config), rays_(rays) {
    config_.width = scene.width();
    config_.height = scene.height();
    // Carry policy: no sample behind the point where round(N (1 - T)) = N
    // can own a cell. When the scene's own threshold stops rays first
    // (above 1 / (2N)), it rules, as for the other methods, and nothing is
    // dropped. Thresholds are transmittances, multiplied as the plane does.
    stop_ = continue_stop_ = std::exp(scene.stop_log_t());
    config_.stop_at_full = false;
    if (config_.policy == Policy::carry && rays != VpRays::keep) {
      const double full = CarryTable(config_.rate * config_.rate).full_below();
      if (full > stop_) {
        config_.stop_at_full = true;
        // A ray is continued only into vacant cells.
        continue_stop_ = full;
        // A reserve behind the full net: the walk goes on until the
        // transmittance is a quarter of the full net's, so that an edit
        // that raises it up to 4 x finds its samples in the plane (Table I:
        // the reduction continues no ray instead of 398, for 3 % more
        // samples in the first render; results/README.md). The reserve
        // holds whatever the scene's threshold below the full net: with
        // one between the two (VTK's 255/32767 at K = 8) the walk goes
        // past it, and what it finds there owns no cell (the net is full)
        // until an edit reopens the net, when exact's re-render walks
        // there too (the peer run's reduction continued a ray per pixel
        // it reopened without it).
        if (rays == VpRays::full) stop_ = full * full_reserve;
      }
    }
  }

  Method method() const override { return Method::vp; }

  void render(Counters& counters) override {
    plane_.emplace(config_);
    ends_.assign(static_cast<std::size_t>(config_.width) * config_.height, RayEnd{});
    for_pixels(0, 0, config_.width, config_.height, counters, [&](int x, int y, Counters& c) {
      thread_local std::vector<Sample> s;
      s.clear();
      ends_[index(x, y)] = scene_.walk_to(state_, x, y, 0, 1.0, stop_, s, c);
      if (!s.empty()) c.cells_written += plane_->fill(x, y, s);
    });
  }

  void edit(const OpacityEdit& e, Counters& counters) override {
    check(e);
    if (ends_.empty()) throw std::logic_error("renderer: edit or refine before render");
    state_.edits.push_back(e);
    if (e.key_hi == 0) return;
    // The plane tests the selection (classes, depth range, the region's
    // rectangle and mask) row by row, without a call per pixel; the rays
    // of the pixels it reopened are continued by the same thread.
    Selection sel;
    sel.x0 = e.region.x0;
    sel.x1 = e.region.x1;
    sel.mask = e.region.mask.get();
    sel.classes = e.classes;
    sel.id_lo = e.key_lo;
    sel.id_hi = e.key_hi - 1;
    sel.folded = fold_classes(sel.classes);
    const std::int64_t area = std::int64_t(std::max(0, e.region.x1 - e.region.x0)) * std::max(0, e.region.y1 - e.region.y0);
    for_rows(std::max(e.region.y0, 0), std::min(e.region.y1, config_.height), area, counters,
             [&](int ya, int yb, Counters& c) {
               thread_local std::vector<PixelChange> changed;
               changed.clear();
               Selection band = sel;
               band.y0 = ya;
               band.y1 = yb;
               c.cells_written += plane_->scale_region(band, e.factor, changed).cells_written;
               for (std::size_t i = 0; i < changed.size(); ++i) {
                 const PixelChange& p = changed[i];
                 // A pixel's ray end is out of cache after a large band.
                 if (i + 8 < changed.size()) __builtin_prefetch(&ends_[index(changed[i + 8].x, changed[i + 8].y)]);
                 RayEnd& end = ends_[index(p.x, p.y)];
                 if (p.dropped_from != UINT32_MAX) note_dropped(p.dropped_from, end);
                 if (!p.edited) continue;
                 ++c.pixels;
                 // Rays that stop at the full net (carry policy): a full
                 // net's transmittance is below full_below(), which is
                 // continue_stop_, so its ray is not continued, and the
                 // plane said so without a second look at the block. (Rays
                 // kept to the threshold go on behind a full net.)
                 if (p.full && config_.stop_at_full) continue;
                 continue_ray(p.x, p.y, c);
               }
             });
  }

  void refine(const Refinement& r, Counters& counters) override {
    check(r);
    if (ends_.empty()) throw std::logic_error("renderer: edit or refine before render");
    refine_region(r, counters, [&](auto&&... a) { refine_pixel(a...); });
  }

  void refine_pixels(std::span<const std::uint32_t> pixels, int level, Counters& counters) override {
    if (ends_.empty()) throw std::logic_error("renderer: edit or refine before render");
    refine_listed(pixels, level, counters, [&](auto&&... a) { refine_pixel(a...); });
  }

  void refine_fronts(std::span<const FrontRefinement> list, Counters& counters) override {
    if (ends_.empty()) throw std::logic_error("renderer: edit or refine before render");
    refine_listed_fronts(list, counters, [&](auto&&... a) { refine_pixel(a...); });
  }

  void refine_segments(std::span<const SegmentRefinement> list, Counters& counters) override {
    if (ends_.empty()) throw std::logic_error("renderer: edit or refine before render");
    refine_listed_segments(list, counters, [&](auto&&... a) { refine_spans(a...); });
  }

  double transmittance_before(int x, int y, std::uint32_t key) const override {
    if (!plane_) return 1.0;
    double t = 1.0;
    for (const SampleRecord& r : plane_->samples(x, y)) {
      if (r.id >= key) break;
      t = absorb(t, r.opacity);
    }
    return t;
  }
  std::uint32_t key_below(int x, int y, std::uint32_t from, double t) const override {
    if (!plane_) return UINT32_MAX;
    double tr = 1.0;
    for (const SampleRecord& r : plane_->samples(x, y)) {
      tr = absorb(tr, r.opacity);
      if (r.id >= from && tr < t) return r.id + 1;
    }
    return UINT32_MAX;
  }
  double rounding_bound(int x, int y) const override {
    if (!plane_) return 0.0;
    const int n = plane_->cells_per_pixel();
    return std::max(carry_bound(plane_->samples(x, y), n) + 0.5 / 255.0, 0.5 / n);
  }

  bool contributions(int x, int y, std::vector<Contribution>& out) const override {
    out.clear();
    if (!plane_) return true;
    const double n = plane_->cells_per_pixel();
    for (const SampleRecord& r : plane_->samples(x, y))
      out.push_back({r.id, static_cast<float>(r.count / n), r.opacity, {r.rgb[0], r.rgb[1], r.rgb[2]}});
    return true;
  }

  std::vector<glm::vec4> image() const override { return plane_ ? plane_->image() : std::vector<glm::vec4>{}; }

  Bytes bytes() const override {
    Bytes b = plane_bytes(plane_ ? &*plane_ : nullptr, ends_);
    return b;
  }

  std::unique_ptr<Renderer> clone() const override {
    auto c = std::make_unique<VpRenderer>(scene_, state_, config_, rays_);
    c->config_ = config_;
    c->stop_ = stop_;
    c->continue_stop_ = continue_stop_;
    if (plane_) c->plane_.emplace(plane_->clone());
    c->ends_ = ends_;
    return c;
  }

  // The plane's invariants, and the rays': a ray that stopped early holds
  // nothing at or behind the key it would continue from.
  std::string validate() const override {
    if (!plane_) return {};
    for (int y = 0; y < config_.height; ++y)
      for (int x = 0; x < config_.width; ++x) {
        const auto recs = plane_->samples(x, y);
        const RayEnd& e = ends_[index(x, y)];
        if (e.terminated && !recs.empty() && recs.back().id >= e.next)
          return "pixel (" + std::to_string(x) + ", " + std::to_string(y) + ") holds key " + std::to_string(recs.back().id) +
                 " behind its ray's end " + std::to_string(e.next);
      }
    return plane_->validate();
  }

 private:
  std::size_t index(int x, int y) const { return static_cast<std::size_t>(y) * config_.width + x; }

  // Continues pixel (x, y)'s ray with the current state.
  auto walker(int x, int y, Counters& c) {
    return [this, x, y, &c](std::uint32_t from, double t, std::vector<Sample>& out) {
      return scene_.walk_to(state_, x, y, from, t, stop_, out, c);
    };
  }
  // Refinement r of one pixel, from the state `before` it to state_.
  void refine_pixel(int x, int y, const SceneState& before, const Refinement& r, Counters& c) {
    thread_local std::vector<KeySpan> runs;
    // No finer sample where none can own a cell: what lies behind a full
    // net goes first (and comes back, refined, if cells reopen).
    note_dropped(plane_->drop_behind_full(x, y), ends_[index(x, y)]);
    refined_segments(scene_, before, r, x, y, ends_[index(x, y)].next, runs);
    refine_runs(x, y, before, runs, c);
  }
  // The same for spans of keys to level 0 (refine_segments).
  void refine_spans(int x, int y, const SceneState& before, std::span<const KeySpan> spans, Counters& c) {
    thread_local std::vector<KeySpan> runs;
    note_dropped(plane_->drop_behind_full(x, y), ends_[index(x, y)]);
    refined_spans(scene_, before, spans, x, y, ends_[index(x, y)].next, runs);
    refine_runs(x, y, before, runs, c);
  }
  // Replaces the coarse samples of `runs` (segments coarse under `before`)
  // by the fine ones of the present state.
  void refine_runs(int x, int y, const SceneState& before, std::span<const KeySpan> runs, Counters& c) {
    thread_local std::vector<Sample> fine, added;
    thread_local std::vector<Replacement> reps;
    if (runs.empty()) return;
    fine.clear();
    for (const KeySpan& k : runs) scene_.walk_range(state_, x, y, k.lo, k.hi, fine, c);
    // Each old segment's coarse sample (if it had one) is replaced by the
    // fine samples of its span; fine samples of a segment whose coarse
    // sample was transparent are inserted.
    reps.clear();
    added.clear();
    const auto recs = plane_->samples(x, y);
    std::size_t f = 0;
    auto it = recs.begin();  // segments come front to back: the records are met in order
    // Only the segments that hold a fine sample or a coarse record are
    // visited: the walk jumps to the segment of the nearer of the two (most
    // of a span is empty space, and a segment look-up per segment was a
    // sixth of a scale-4 Table I refinement's time).
    for (const KeySpan& k : runs)
      for (std::uint32_t s = k.lo; s < k.hi;) {
        while (it != recs.end() && it->id < s) ++it;
        std::uint32_t next = k.hi;
        if (f < fine.size()) next = std::min(next, fine[f].id);
        if (it != recs.end()) next = std::min(next, it->id);
        if (next >= k.hi) break;
        const Scene::Segment seg = scene_.segment(before, x, y, std::max(next, s));
        s = std::max(s, seg.key);
        const std::uint32_t end = seg.key + static_cast<std::uint32_t>(scene_.factor(seg.level));
        const std::size_t f0 = f;
        while (f < fine.size() && fine[f].id < end) ++f;
        if (it != recs.end() && it->id == s)
          reps.push_back({s, std::span<const Sample>(fine.data() + f0, f - f0)});
        else
          added.insert(added.end(), fine.begin() + static_cast<std::ptrdiff_t>(f0),
                       fine.begin() + static_cast<std::ptrdiff_t>(f));
        s = end;
      }
    apply_refinement(*plane_, x, y, reps, added, ends_[index(x, y)], continue_stop_, c, walker(x, y, c));
  }

  void continue_ray(int x, int y, Counters& c) {
    continue_reopened(*plane_, ends_[index(x, y)], x, y, continue_stop_, c, walker(x, y, c));
  }

  PlaneConfig config_;
  VpRays rays_;
  double stop_;           // a walk stops below this transmittance
  double continue_stop_;  // a ray whose plane's transmittance is below this is not continued
  std::optional<VirtualPlane> plane_;
  std::vector<RayEnd> ends_;
};

}  // namespace

std::unique_ptr<Renderer> make_vp_renderer(const Scene& scene, const SceneState& state, const PlaneConfig& config,
                                           VpRays rays) {
  return std::make_unique<VpRenderer>(scene, state, config, rays);
}

}  // namespace vplane::engine
