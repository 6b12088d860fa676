// The sample-buffer renderers (engine/sample_buffer.h): every edit or
// refinement of a pixel walks its whole list once, changing the selected
// nodes and recompositing front to back.
#include <memory>
#include <stdexcept>

#include "engine/compositor.h"
#include "engine/renderer.h"
#include "engine/sample_buffer.h"

namespace vplane::engine {

namespace {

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
      ExactCompositor comp;
      for (const Sample& a : s) comp.add(glm::dvec3(a.colour), double(static_cast<float>(a.opacity)));
      image_[i] = glm::vec4(comp.rgba());
    });
  }

  void edit(const OpacityEdit& e, Counters& counters) override {
    check(e);
    if (ends_.empty()) throw std::logic_error("renderer: edit or refine before render");
    state_.edits.push_back(e);
    const int w = scene_.width();
    for_pixels(e.region.x0, e.region.y0, e.region.x1, e.region.y1, counters, [&](int x, int y, Counters& c) {
      if (!e.region.contains(x, y, w)) return;
      const std::size_t i = index(x, y);
      ExactCompositor comp;
      bool stopped = false;
      const double stop = scene_.stop_log_t();
      // One pass: change the selected nodes, composite until termination
      // (every node must still be visited: the edit applies to all of them).
      c.nodes_visited += store_.for_each(i, [&](SampleNodeData& n) {
        if (e.selects(x, y, w, n.class_id, static_cast<std::uint32_t>(n.object_num)))
          n.opacity = static_cast<float>(std::min(1.0, e.factor * double(n.opacity)));
        if (!stopped) {
          comp.add(glm::dvec3(n.r, n.g, n.b), n.opacity);
          stopped = comp.log_transmittance() < stop;
        }
        return true;
      });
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

  bool contributions(int x, int y, std::vector<Contribution>& out) const override {
    out.clear();
    if (ends_.empty()) return true;
    double t = 1.0;
    store_.for_each(index(x, y), [&](const SampleNodeData& n) {
      if (n.opacity > 0.0f) out.push_back({static_cast<std::uint32_t>(n.object_num), static_cast<float>(t * n.opacity)});
      t *= 1.0 - double(n.opacity);
      return true;
    });
    return true;
  }

  std::vector<glm::vec4> image() const override { return image_; }

  Bytes bytes() const override {
    // Nodes as the heap holds them (malloc's chunks for the list); by
    // sizeof as information.
    Bytes b;
    b.parts = {{"nodes", store_.heap_bytes()},
               {"index", store_.index_bytes()},
               {"image", image_.capacity() * sizeof(glm::vec4)},
               {"ray ends", ends_.capacity() * sizeof(RayEnd)}};
    b.info = {{"nodes by sizeof", store_.node_bytes()}};
    return b;
  }

  std::unique_ptr<Renderer> clone() const override { return std::make_unique<SbRenderer>(*this); }

  SbRenderer(const SbRenderer&) = default;

 private:
  std::size_t index(int x, int y) const { return static_cast<std::size_t>(y) * scene_.width() + x; }

  // Refinement r of one pixel, from the state `before` it to state_.
  void refine_pixel(int x, int y, const SceneState& before, const Refinement& r, Counters& c) {
    thread_local std::vector<KeySpan> runs;
    thread_local std::vector<Sample> fine;
    const std::size_t i = index(x, y);
    refined_segments(scene_, before, r, x, y, ends_[i].next, runs);
    if (runs.empty()) return;
    for (const KeySpan& k : runs) {
      fine.clear();
      scene_.walk_range(state_, x, y, k.lo, k.hi, fine, c, keep_);
      c.nodes_visited += store_.replace(i, k.lo, k.hi, fine);
    }
    ExactCompositor comp;
    bool stopped = false;
    const double stop = scene_.stop_log_t();
    c.nodes_visited += store_.for_each(i, [&](SampleNodeData& n) {
      comp.add(glm::dvec3(n.r, n.g, n.b), n.opacity);
      stopped = comp.log_transmittance() < stop;
      return !stopped;
    });
    ++c.pixels;
    finish(x, y, comp, stopped, c);
  }

  // After a pass over the list: continue a terminated ray whose
  // transmittance is back above the threshold, then store the pixel.
  void finish(int x, int y, ExactCompositor& comp, bool stopped, Counters& c) {
    const std::size_t i = index(x, y);
    RayEnd& e = ends_[i];
    if (e.terminated && !stopped) {
      thread_local std::vector<Sample> s;
      s.clear();
      e = scene_.walk(state_, x, y, e.next, comp.log_transmittance(), s, c, keep_);
      ++c.continued;
      if (!s.empty()) {
        c.nodes_visited += store_.append(i, s);
        for (const Sample& a : s) comp.add(glm::dvec3(a.colour), double(static_cast<float>(a.opacity)));
      }
    }
    image_[i] = glm::vec4(comp.rgba());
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
