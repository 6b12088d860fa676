// The exact renderer: every change re-renders the whole image from scratch
// with the edited state, compositing in double (engine/compositor.h).
#include <memory>

#include "engine/compositor.h"
#include "engine/renderer.h"

namespace vplane::engine {

namespace {

class ExactRenderer final : public Renderer {
 public:
  ExactRenderer(const Scene& scene, const SceneState& state) : Renderer(scene, state) {}

  Method method() const override { return Method::exact; }

  void render(Counters& counters) override {
    const int w = scene_.width(), h = scene_.height();
    image_.assign(static_cast<std::size_t>(w) * h, glm::vec4(0.0f));
    for_pixels(0, 0, w, h, counters, [&](int x, int y, Counters& c) { render_pixel(x, y, c); });
  }
  void edit(const OpacityEdit& e, Counters& counters) override {
    check(e);
    state_.edits.push_back(e);
    render(counters);
  }
  void refine(const Refinement& r, Counters& counters) override {
    check(r);
    state_.refinements.push_back(r);
    render(counters);
  }
  // Each level from scratch is the exact schedule; refining listed pixels
  // re-renders just those.
  void refine_pixels(std::span<const std::uint32_t> pixels, int level, Counters& counters) override {
    const std::vector<std::uint32_t> changed = lower_pixel_levels(pixels, level);
    if (image_.empty()) return;
    const int w = scene_.width();
    for_pixel_list(changed, w, counters, [&](int x, int y, Counters& c) { render_pixel(x, y, c); });
  }
  void refine_fronts(std::span<const FrontRefinement> list, Counters& counters) override {
    const std::vector<std::uint32_t> changed = advance_fronts(list);
    if (image_.empty()) return;
    for_pixel_list(changed, scene_.width(), counters, [&](int x, int y, Counters& c) { render_pixel(x, y, c); });
  }
  void refine_segments(std::span<const SegmentRefinement> list, Counters& counters) override {
    std::vector<KeySpan> spans;
    std::vector<std::size_t> starts;
    const std::vector<std::uint32_t> changed = advance_segments(list, spans, starts);
    if (image_.empty()) return;
    for_pixel_list(changed, scene_.width(), counters, [&](int x, int y, Counters& c) { render_pixel(x, y, c); });
  }
  std::vector<glm::vec4> image() const override { return image_; }
  Bytes bytes() const override { return {{{"image", image_.capacity() * sizeof(glm::vec4)}}, {}}; }
  std::unique_ptr<Renderer> clone() const override { return std::make_unique<ExactRenderer>(*this); }

 private:
  // Samples go straight into the compositor, with the log1p(-O) the walk
  // computes anyway.
  void render_pixel(int x, int y, Counters& c) {
    ExactCompositor comp;
    scene_.walk_composite(state_, x, y, comp, c);
    ++c.pixels;
    image_[static_cast<std::size_t>(y) * scene_.width() + x] = glm::vec4(comp.rgba());
  }

  std::vector<glm::vec4> image_;
};

}  // namespace

std::unique_ptr<Renderer> make_exact_renderer(const Scene& scene, const SceneState& state) {
  return std::make_unique<ExactRenderer>(scene, state);
}

}  // namespace vplane::engine
