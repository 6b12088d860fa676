// The splatting renderers (engine/splat.h):
//
//   splat-exact  the footprints of every ray point composited front to back
//                in double; every change splats again from scratch;
//   splat-vp     the same footprints filling a virtual plane of zoom x zoom
//                nets of K / zoom cells per pixel; edits and refinements
//                change the cells of the selected samples only, and a ray
//                point whose cells were freed is continued from where its
//                splatting stopped.
//
// Both keep their ray points at `zoom` times the scene's resolution, and
// give images at any zoom dividing it by averaging (a compression frame of
// K / zoom' cells on the plane).
#include <algorithm>
#include <cmath>
#include <memory>
#include <optional>
#include <stdexcept>
#include <string>

#include "engine/compositor.h"
#include "engine/renderer.h"

namespace vplane::engine {

namespace {

// Averages f x f blocks of a w x h image (in double).
std::vector<glm::vec4> box_down(const std::vector<glm::vec4>& img, int w, int h, int f) {
  if (f == 1) return img;
  const int ow = w / f, oh = h / f;
  std::vector<glm::vec4> out(static_cast<std::size_t>(ow) * oh);
  const double n = double(f) * f;
  for (int y = 0; y < oh; ++y)
    for (int x = 0; x < ow; ++x) {
      glm::dvec4 s(0.0);
      for (int j = 0; j < f; ++j)
        for (int i = 0; i < f; ++i) s += glm::dvec4(img[static_cast<std::size_t>(y * f + j) * w + x * f + i]);
      out[static_cast<std::size_t>(y) * ow + x] = glm::vec4(s / n);
    }
  return out;
}

// What both share: the splatter, the zoomed grid and its images.
class SplatBase : public Renderer {
 public:
  int max_zoom() const override { return splat_->zoom(); }
  std::vector<glm::vec4> image() const override { return image_at(1); }
  std::vector<glm::vec4> image_at(int zoom) const override {
    if (zoom < 1 || splat_->zoom() % zoom != 0)
      throw std::invalid_argument(std::string(method_name(method())) + ": zoom " + std::to_string(zoom) +
                                  " does not divide the splatting zoom " + std::to_string(splat_->zoom()));
    const std::vector<glm::vec4> fine = points();
    if (fine.empty()) return {};
    return box_down(fine, splat_->width(), splat_->height(), splat_->zoom() / zoom);
  }

 protected:
  SplatBase(const Scene& scene, const SceneState& state, std::shared_ptr<const Splatter> splat)
      : Renderer(scene, state), splat_(std::move(splat)) {}
  SplatBase(const SplatBase&) = default;

  // The image of the ray points (width() x height() of the splatter).
  virtual std::vector<glm::vec4> points() const = 0;
  std::size_t index(int x, int y) const { return static_cast<std::size_t>(y) * splat_->width() + x; }
  // f(x, y) for the ray points of pixel (px, py).
  template <class F>
  void for_points(int px, int py, F&& f) const {
    const int z = splat_->zoom();
    for (int y = py * z; y < (py + 1) * z; ++y)
      for (int x = px * z; x < (px + 1) * z; ++x) f(x, y);
  }
  // Every ray point of the pixels of a region.
  template <class F>
  void for_region(const Region& g, Counters& counters, F&& f) const {
    const int z = splat_->zoom(), w = scene_.width();
    for_pixels(g.x0 * z, g.y0 * z, g.x1 * z, g.y1 * z, counters, [&](int x, int y, Counters& c) {
      if (g.contains(x / z, y / z, w)) f(x, y, c);
    });
  }

  std::shared_ptr<const Splatter> splat_;
};

class SplatExactRenderer final : public SplatBase {
 public:
  SplatExactRenderer(const Scene& scene, const SceneState& state, std::shared_ptr<const Splatter> splat)
      : SplatBase(scene, state, std::move(splat)) {}

  Method method() const override { return Method::splat_exact; }

  void render(Counters& counters) override {
    splat_->prepare(state_);
    image_.assign(static_cast<std::size_t>(splat_->width()) * splat_->height(), glm::vec4(0.0f));
    for_pixels(0, 0, splat_->width(), splat_->height(), counters, [&](int x, int y, Counters& c) { point(x, y, c); });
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
  void refine_pixels(std::span<const std::uint32_t> pixels, int level, Counters& counters) override {
    const std::vector<std::uint32_t> changed = lower_pixel_levels(pixels, level);
    if (image_.empty()) return;
    splat_->prepare(level);
    for_pixel_list(changed, scene_.width(), counters, [&](int px, int py, Counters& c) {
      for_points(px, py, [&](int x, int y) { point(x, y, c); });
    });
  }
  Bytes bytes() const override {
    return {{{"image", image_.capacity() * sizeof(glm::vec4)}, {"voxels", splat_->bytes()}}, {}};
  }
  std::unique_ptr<Renderer> clone() const override { return std::make_unique<SplatExactRenderer>(*this); }

 private:
  std::vector<glm::vec4> points() const override { return image_; }
  void point(int x, int y, Counters& c) {
    thread_local std::vector<Sample> s;
    s.clear();
    splat_->gather(state_, x, y, 0, UINT32_MAX, 0.0, true, s, c);
    ++c.pixels;
    image_[index(x, y)] = glm::vec4(composite(s));
  }

  std::vector<glm::vec4> image_;
};

class SplatVpRenderer final : public SplatBase {
 public:
  SplatVpRenderer(const Scene& scene, const SceneState& state, const PlaneConfig& plane,
                  std::shared_ptr<const Splatter> splat)
      : SplatBase(scene, state, std::move(splat)), config_(plane) {
    const int z = splat_->zoom();
    if (plane.rate % z != 0 || plane.rate / z < 2)
      throw std::invalid_argument("splat-vp: the zoom (" + std::to_string(z) + ") must divide the rate K (" +
                                  std::to_string(plane.rate) + ") and leave nets of at least 2 x 2 cells");
    config_.width = splat_->width();
    config_.height = splat_->height();
    config_.rate = plane.rate / z;
  }

  Method method() const override { return Method::splat_vp; }

  void render(Counters& counters) override {
    splat_->prepare(state_);
    plane_.emplace(config_);
    ends_.assign(static_cast<std::size_t>(config_.width) * config_.height, RayEnd{});
    for_pixels(0, 0, config_.width, config_.height, counters, [&](int x, int y, Counters& c) {
      thread_local std::vector<Sample> s;
      s.clear();
      ends_[index(x, y)] = splat_->gather(state_, x, y, 0, UINT32_MAX, 0.0, true, s, c);
      if (!s.empty()) c.cells_written += plane_->fill(x, y, s);
    });
  }

  void edit(const OpacityEdit& e, Counters& counters) override {
    check(e);
    if (ends_.empty()) throw std::logic_error("renderer: edit or refine before render");
    state_.edits.push_back(e);
    const int w = scene_.width(), z = splat_->zoom();
    for_region(e.region, counters, [&](int x, int y, Counters& c) {
      thread_local std::vector<std::pair<std::size_t, double>> changes;
      changes.clear();
      const Ray ray = splat_->ray(x, y);
      const auto recs = plane_->samples(x, y);
      for (std::size_t j = 0; j < recs.size(); ++j) {
        const SampleRecord& r = recs[j];
        if (!e.selects(x / z, y / z, w, r.class_id, splat_->key(ray, splat_->decode(r.id)))) continue;
        const double o = std::min(1.0, e.factor * double(r.opacity));
        if (static_cast<float>(o) != r.opacity) changes.emplace_back(j, o);
      }
      if (changes.empty()) return;
      c.cells_written += plane_->set_opacities_at(x, y, changes).cells_written;
      ++c.pixels;
      continue_point(x, y, c);
    });
  }

  void refine(const Refinement& r, Counters& counters) override {
    check(r);
    if (ends_.empty()) throw std::logic_error("renderer: edit or refine before render");
    splat_->prepare(r.level);
    refine_region(r, counters, [&](int px, int py, const SceneState&, const Refinement& rr, Counters& c) {
      if (!rr.region.contains(px, py, scene_.width())) return;
      for_points(px, py, [&](int x, int y) { refine_point(x, y, rr.key_lo, rr.key_hi, c); });
    });
  }

  void refine_pixels(std::span<const std::uint32_t> pixels, int level, Counters& counters) override {
    if (ends_.empty()) throw std::logic_error("renderer: edit or refine before render");
    if (level >= 0 && level < scene_.levels()) splat_->prepare(level);
    refine_listed(pixels, level, counters, [&](int px, int py, const SceneState&, const Refinement&, Counters& c) {
      for_points(px, py, [&](int x, int y) { refine_point(x, y, 0, UINT32_MAX, c); });
    });
  }

  Bytes bytes() const override {
    Bytes b = plane_bytes(plane_ ? &*plane_ : nullptr, ends_);
    b.parts.emplace_back("voxels", splat_->bytes());
    return b;
  }

  std::unique_ptr<Renderer> clone() const override {
    std::unique_ptr<SplatVpRenderer> c(new SplatVpRenderer(scene_, state_, config_, splat_, 0));
    if (plane_) c->plane_.emplace(plane_->clone());
    c->ends_ = ends_;
    return c;
  }

  std::string validate() const override { return plane_ ? plane_->validate() : std::string(); }

 private:
  SplatVpRenderer(const Scene& scene, const SceneState& state, const PlaneConfig& config,
                  std::shared_ptr<const Splatter> splat, int)
      : SplatBase(scene, state, std::move(splat)), config_(config) {}

  // Continues point (x, y)'s splatting with the current state.
  auto walker(int x, int y, Counters& c) {
    return [this, x, y, &c](std::uint32_t from, double t, std::vector<Sample>& out) {
      return splat_->gather(state_, x, y, from, UINT32_MAX, std::log(t), true, out, c);
    };
  }
  std::vector<glm::vec4> points() const override { return plane_ ? plane_->image() : std::vector<glm::vec4>{}; }

  // A refinement of depth keys [key_lo, key_hi) at one ray point: the
  // samples the new state gives in the slices those keys can reach (up to
  // where the point's splatting stopped), against the samples the plane
  // holds there. A held sample that is no longer given was refined: the
  // samples of its subtree replace it (the plane's refine). A sample whose
  // ancestor the plane never held (its footprint or opacity was 0 there)
  // is inserted.
  void refine_point(int x, int y, std::uint32_t key_lo, std::uint32_t key_hi, Counters& c) {
    thread_local std::vector<Sample> fine, added;
    thread_local std::vector<Replacement> reps;
    const RayEnd end = ends_[index(x, y)];
    const auto [lo, range_hi] = splat_->id_range(splat_->ray(x, y), key_lo, key_hi);
    const std::uint32_t hi = std::min(range_hi, end.next);
    if (lo >= hi) return;
    fine.clear();
    splat_->gather(state_, x, y, lo, hi, 0.0, false, fine, c);
    reps.clear();
    added.clear();
    std::size_t f = 0;
    const auto recs = plane_->samples(x, y);
    const auto first = std::lower_bound(recs.begin(), recs.end(), lo,
                                        [](const SampleRecord& r, std::uint32_t v) { return r.id < v; });
    for (auto it = first; it != recs.end() && it->id < hi; ++it) {
      const SampleRecord& rec = *it;
      while (f < fine.size() && fine[f].id < rec.id) added.push_back(fine[f++]);
      if (f < fine.size() && fine[f].id == rec.id) {
        ++f;
        continue;
      }
      const Splatter::Voxel v = splat_->decode(rec.id);
      const std::size_t f0 = f;
      while (f < fine.size() && fine[f].id < rec.id + v.span) ++f;
      reps.push_back({rec.id, std::span<const Sample>(fine.data() + f0, f - f0)});
    }
    added.insert(added.end(), fine.begin() + static_cast<std::ptrdiff_t>(f), fine.end());
    apply_refinement(*plane_, x, y, reps, added, ends_[index(x, y)], std::exp(scene_.stop_log_t()), c, walker(x, y, c));
  }

  void continue_point(int x, int y, Counters& c) {
    continue_reopened(*plane_, ends_[index(x, y)], x, y, std::exp(scene_.stop_log_t()), c, walker(x, y, c));
  }

  PlaneConfig config_;  // the plane: the zoomed grid, nets of K / zoom cells
  std::optional<VirtualPlane> plane_;
  std::vector<RayEnd> ends_;
};

}  // namespace

std::unique_ptr<Renderer> make_splat_renderer(Method m, const Scene& scene, const SceneState& state,
                                              const RendererOptions& options) {
  auto splat = std::make_shared<const Splatter>(scene, state.base, options.splat);
  if (m == Method::splat_exact) return std::make_unique<SplatExactRenderer>(scene, state, std::move(splat));
  return std::make_unique<SplatVpRenderer>(scene, state, options.plane, std::move(splat));
}

}  // namespace vplane::engine
