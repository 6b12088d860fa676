// The sample-buffer renderers (engine/sample_buffer.h): every edit or
// refinement of a pixel walks its list once, changing the selected nodes
// and recompositing front to back with the over operator on a running
// transmittance, as a careful implementation of Ke and Chang's buffer
// would: the region is tested once per pixel, a transparent node costs one
// compare, and behind the point where the ray terminates an edit only
// changes the opacities of the nodes it selects.
#include <algorithm>
#include <array>
#include <bitset>
#include <cmath>
#include <memory>
#include <stdexcept>

#include "engine/renderer.h"
#include "engine/sample_buffer.h"

namespace vplane::engine {

namespace {

// Front to back over nodes: C += T o c, T *= 1 - o, the colours c / 255
// (the sums are kept in units of 1/255 and divided once).
struct NodeCompositor {
  double t = 1.0;
  double r = 0.0, g = 0.0, b = 0.0;
  void add(const SampleNodeData& n) {
    const double o = n.opacity, w = t * o;
    r += w * n.r;
    g += w * n.g;
    b += w * n.b;
    t *= 1.0 - o;
  }
  glm::vec4 rgba() const {
    constexpr double k = 1.0 / 255.0;
    return glm::vec4(glm::dvec4(r * k, g * k, b * k, 1.0 - t));
  }
};

// An edit's class selection as one bit per class id (none = every class).
class ClassBits {
 public:
  explicit ClassBits(const std::bitset<256>& classes) {
    for (std::size_t c = 0; c < 256; ++c)
      if (classes.none() || classes[c]) w_[c >> 6] |= std::uint64_t{1} << (c & 63);
  }
  bool test(std::uint8_t c) const { return (w_[c >> 6] >> (c & 63)) & 1u; }

 private:
  std::array<std::uint64_t, 4> w_{};
};

template <class Store>
class SbRenderer final : public Renderer {
 public:
  SbRenderer(const Scene& scene, const SceneState& state, Method m, Keep keep)
      : Renderer(scene, state), method_(m), keep_(keep) {}

  Method method() const override { return method_; }

  void render(Counters& counters) override {
    const int w = scene_.width(), h = scene_.height();
    const auto n = static_cast<std::size_t>(w) * h;
    store_ = Store(n);
    ends_.assign(n, RayEnd{});
    image_.assign(n, glm::vec4(0.0f));
    for_pixels(0, 0, w, h, counters, [&](int x, int y, Counters& c) {
      thread_local std::vector<Sample> s;
      s.clear();
      const std::size_t i = index(x, y);
      ends_[i] = scene_.walk(state_, x, y, 0, 0.0, s, c, keep_);
      if (s.empty()) return;
      c.nodes_visited += store_.append(i, s);
      // The ray's nodes as just stored (their colours quantized once).
      NodeCompositor comp;
      for (auto it = store_.begin(i), end = store_.end(i); it != end; ++it) {
        const auto& n = *it;
        if (n.opacity != 0.0f) comp.add(n);
      }
      image_[i] = comp.rgba();
    });
  }

  void edit(const OpacityEdit& e, Counters& counters) override {
    check(e);
    if (ends_.empty()) throw std::logic_error("renderer: edit or refine before render");
    state_.edits.push_back(e);
    const int w = scene_.width();
    const ClassBits classes(e.classes);
    // key in [key_lo, key_hi) as one unsigned compare.
    const std::uint32_t key_lo = e.key_lo, key_hi = e.key_hi, keys = key_hi > key_lo ? key_hi - key_lo : 0;
    const double factor = e.factor, t_stop = std::exp(scene_.stop_log_t());
    // O' = min(1, factor O), rounded to float: what Scene::edited_opacity gives.
    auto apply = [factor](float& o) { o = static_cast<float>(std::min(1.0, factor * double(o))); };
    for_pixels(e.region.x0, e.region.y0, e.region.x1, e.region.y1, counters, [&](int x, int y, Counters& c) {
      if (!e.region.contains(x, y, w)) return;
      const std::size_t i = index(x, y);
      NodeCompositor comp;
      bool stopped = false;
      std::uint64_t visited = 0;
      auto it = store_.begin(i);
      const auto end = store_.end(i);
      // Change the selected nodes and composite, up to the node that
      // brings the transmittance below the threshold.
      for (; it != end; ++it) {
        ++visited;
        auto& n = *it;
        if (n.opacity == 0.0f) continue;
        if (std::uint32_t(n.object_num) - key_lo < keys && classes.test(n.class_id)) apply(n.opacity);
        comp.add(n);
        if (comp.t < t_stop) {
          stopped = true;
          ++it;
          break;
        }
      }
      // Behind it the edit still applies to every node it selects (a later
      // edit may reopen the ray), and nothing else is done; keys increase
      // along the ray, so the walk ends at the edit's last key.
      for (; it != end; ++it) {
        ++visited;
        auto& n = *it;
        if (n.opacity == 0.0f) continue;
        const auto key = std::uint32_t(n.object_num);
        if (key >= key_hi) break;
        if (key >= key_lo && classes.test(n.class_id)) apply(n.opacity);
      }
      c.nodes_visited += visited;
      ++c.pixels;
      finish(x, y, comp, stopped, c);
    });
  }

  void refine(const Refinement& r, Counters& counters) override {
    check(r);
    if (ends_.empty()) throw std::logic_error("renderer: edit or refine before render");
    refine_region(r, counters, [&](auto&&... a) { refine_pixel(a...); });
  }

  // Ke and Chang's use of the buffer: refinement inserts the finer nodes
  // in place of the coarse one and recomposites the list.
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

  bool contributions(int x, int y, std::vector<Contribution>& out) const override {
    out.clear();
    if (ends_.empty()) return true;
    double t = 1.0;
    const std::size_t i = index(x, y);
    for (auto it = store_.begin(i), end = store_.end(i); it != end; ++it) {
      const auto& n = *it;
      if (n.opacity > 0.0f)
        out.push_back({static_cast<std::uint32_t>(n.object_num), static_cast<float>(t * n.opacity), n.opacity, {n.r, n.g, n.b}});
      t *= 1.0 - double(n.opacity);
    }
    return true;
  }

  std::uint32_t key_below(int x, int y, std::uint32_t from, double t) const override {
    if (ends_.empty()) return UINT32_MAX;
    double tr = 1.0;
    const std::size_t i = index(x, y);
    for (auto it = store_.begin(i), end = store_.end(i); it != end; ++it) {
      tr *= 1.0 - double((*it).opacity);
      const auto key = static_cast<std::uint32_t>((*it).object_num);
      if (key >= from && tr < t) return key + 1;
    }
    return UINT32_MAX;
  }
  // 8-bit colours (tests/worlds.h, sb_excess) and float round-off.
  double rounding_bound(int, int) const override { return 0.5 / 255.0 + 2e-6; }

  double transmittance_before(int x, int y, std::uint32_t key) const override {
    if (ends_.empty()) return 1.0;
    double t = 1.0;
    const std::size_t i = index(x, y);
    for (auto it = store_.begin(i), end = store_.end(i); it != end; ++it) {
      if (static_cast<std::uint32_t>((*it).object_num) >= key) break;
      t *= 1.0 - double((*it).opacity);
    }
    return t;
  }

  std::vector<glm::vec4> image() const override { return image_; }

  Bytes bytes() const override {
    // Nodes as the heap holds them (malloc's chunks for the list); by
    // sizeof, and the sizeof of one node, as information.
    Bytes b;
    b.parts = {{"nodes", store_.heap_bytes()},
               {"index", store_.index_bytes()},
               {"image", image_.capacity() * sizeof(glm::vec4)},
               {"ray ends", ends_.capacity() * sizeof(RayEnd)}};
    b.info = {{"nodes by sizeof", store_.node_bytes()}, {"bytes per node", sizeof(typename Store::Node)}};
    return b;
  }

  std::unique_ptr<Renderer> clone() const override { return std::make_unique<SbRenderer>(*this); }

  SbRenderer(const SbRenderer&) = default;

 private:
  std::size_t index(int x, int y) const { return static_cast<std::size_t>(y) * scene_.width() + x; }

  // Refinement r of one pixel, from the state `before` it to state_.
  void refine_pixel(int x, int y, const SceneState& before, const Refinement& r, Counters& c) {
    thread_local std::vector<KeySpan> runs;
    refined_segments(scene_, before, r, x, y, ends_[index(x, y)].next, runs);
    refine_runs(x, y, runs, c);
  }
  void refine_spans(int x, int y, const SceneState& before, std::span<const KeySpan> spans, Counters& c) {
    thread_local std::vector<KeySpan> runs;
    refined_spans(scene_, before, spans, x, y, ends_[index(x, y)].next, runs);
    refine_runs(x, y, runs, c);
  }
  // Inserts the fine nodes of `runs` (segments coarse before) in place of
  // the coarse ones, and recomposites the list.
  void refine_runs(int x, int y, std::span<const KeySpan> runs, Counters& c) {
    thread_local std::vector<Sample> fine;
    const std::size_t i = index(x, y);
    if (runs.empty()) return;
    for (const KeySpan& k : runs) {
      fine.clear();
      scene_.walk_range(state_, x, y, k.lo, k.hi, fine, c, keep_);
      c.nodes_visited += store_.replace(i, k.lo, k.hi, fine);
    }
    NodeCompositor comp;
    bool stopped = false;
    const double t_stop = std::exp(scene_.stop_log_t());
    std::uint64_t visited = 0;
    for (auto it = store_.begin(i), end = store_.end(i); it != end; ++it) {
      ++visited;
      const auto& n = *it;
      if (n.opacity == 0.0f) continue;
      comp.add(n);
      if (comp.t < t_stop) {
        stopped = true;
        break;
      }
    }
    c.nodes_visited += visited;
    ++c.pixels;
    finish(x, y, comp, stopped, c);
  }

  // After a pass over the list: continue a terminated ray whose
  // transmittance is back above the threshold, then store the pixel.
  void finish(int x, int y, NodeCompositor& comp, bool stopped, Counters& c) {
    const std::size_t i = index(x, y);
    RayEnd& e = ends_[i];
    if (e.terminated && !stopped) {
      thread_local std::vector<Sample> s;
      s.clear();
      e = scene_.walk(state_, x, y, e.next, std::log(comp.t), s, c, keep_);
      ++c.continued;
      if (!s.empty()) {
        c.nodes_visited += store_.append(i, s);
        for (const Sample& a : s) comp.add(make_node(a));
      }
    }
    image_[i] = comp.rgba();
  }

  Method method_;
  Keep keep_;
  Store store_;
  std::vector<RayEnd> ends_;
  std::vector<glm::vec4> image_;
};

}  // namespace

std::unique_ptr<Renderer> make_sb_renderer(const Scene& scene, const SceneState& state, bool array, Keep keep) {
  if (array) return std::make_unique<SbRenderer<NodeArray>>(scene, state, Method::sb_array, keep);
  return std::make_unique<SbRenderer<NodeList>>(scene, state, Method::sb, keep);
}

}  // namespace vplane::engine
