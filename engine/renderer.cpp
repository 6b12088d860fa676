#include "engine/renderer.h"

#include <algorithm>
#include <cmath>
#include <sstream>
#include <stdexcept>

namespace vplane::engine {

// Defined next to each renderer.
std::unique_ptr<Renderer> make_exact_renderer(const Scene&, const SceneState&);
std::unique_ptr<Renderer> make_vp_renderer(const Scene&, const SceneState&, const PlaneConfig&, VpRays rays);
std::unique_ptr<Renderer> make_sb_renderer(const Scene&, const SceneState&, bool array, Keep keep);
std::unique_ptr<Renderer> make_splat_renderer(Method, const Scene&, const SceneState&, const RendererOptions&);

std::string_view method_name(Method m) {
  switch (m) {
    case Method::exact: return "exact";
    case Method::vp: return "vp";
    case Method::sb: return "sb";
    case Method::sb_array: return "sb-array";
    case Method::splat_exact: return "splat-exact";
    case Method::splat_vp: return "splat-vp";
  }
  return "?";
}

std::optional<Method> method_from_name(std::string_view s) {
  for (Method m : {Method::exact, Method::vp, Method::sb, Method::sb_array, Method::splat_exact, Method::splat_vp})
    if (method_name(m) == s) return m;
  return std::nullopt;
}

std::vector<std::string_view> method_names() { return {"exact", "vp", "sb", "sb-array", "splat-exact", "splat-vp"}; }

std::vector<glm::vec4> Renderer::image_at(int zoom) const {
  if (zoom != 1)
    throw std::invalid_argument(std::string(method_name(method())) + ": no image at zoom " + std::to_string(zoom) +
                                " (only splat-vp and splat-exact give larger images)");
  return image();
}

std::size_t Bytes::total() const {
  std::size_t t = 0;
  for (const auto& [name, b] : parts) t += b;
  return t;
}

std::size_t Bytes::part(const std::string& name) const {
  for (const auto& [n, b] : parts)
    if (n == name) return b;
  for (const auto& [n, b] : info)
    if (n == name) return b;
  return 0;
}

std::string Bytes::describe() const {
  std::ostringstream s;
  for (std::size_t i = 0; i < parts.size(); ++i) s << (i ? ", " : "") << parts[i].first << " " << parts[i].second;
  if (!info.empty()) {
    s << " (";
    for (std::size_t i = 0; i < info.size(); ++i) s << (i ? ", " : "") << info[i].first << " " << info[i].second;
    s << ")";
  }
  return s.str();
}

namespace {

void check_region(const Region& g, const Scene& scene, const char* what) {
  if (g.x0 < 0 || g.y0 < 0 || g.x1 > scene.width() || g.y1 > scene.height() || g.x0 >= g.x1 || g.y0 >= g.y1)
    throw std::invalid_argument(std::string(what) + ": the region must be a non-empty rectangle inside the " +
                                std::to_string(scene.width()) + "x" + std::to_string(scene.height()) + " image");
  if (g.mask && g.mask->size() != static_cast<std::size_t>(scene.width()) * scene.height())
    throw std::invalid_argument(std::string(what) + ": the mask must have one entry per pixel");
}

}  // namespace

void Renderer::check(const OpacityEdit& e) const {
  check_region(e.region, scene_, "edit");
  if (!(e.factor >= 0.0) || !std::isfinite(e.factor))
    throw std::invalid_argument("edit: the opacity factor must be finite and >= 0");
  if (e.key_lo >= e.key_hi) throw std::invalid_argument("edit: the depth range is empty");
}

void Renderer::check(const Refinement& r) const {
  check_region(r.region, scene_, "refine");
  if (r.level < 0 || r.level >= scene_.levels()) throw std::invalid_argument("refine: no such level");
  if (scene_.factor(r.level) >= scene_.factor(state_.base))
    throw std::invalid_argument("refine: the target level is not finer than the level the image started from");
  if (r.key_lo >= r.key_hi) throw std::invalid_argument("refine: the depth range is empty");
}

std::vector<std::uint32_t> Renderer::lower_pixel_levels(std::span<const std::uint32_t> pixels, int level) {
  if (level < 0 || level >= scene_.levels()) throw std::invalid_argument("refine: no such level");
  const std::size_t n = static_cast<std::size_t>(scene_.width()) * scene_.height();
  for (std::uint32_t p : pixels)
    if (p >= n) throw std::invalid_argument("refine: pixel index " + std::to_string(p) + " outside the image");
  if (state_.pixel_levels.empty()) state_.pixel_levels.assign(n, static_cast<std::uint8_t>(state_.base));
  std::vector<std::uint32_t> changed;
  changed.reserve(pixels.size());
  for (std::uint32_t p : pixels)
    if (scene_.factor(level) < scene_.factor(state_.pixel_levels[p])) {
      state_.pixel_levels[p] = static_cast<std::uint8_t>(level);
      changed.push_back(p);
    }
  return changed;
}

void Renderer::refine_fronts(std::span<const FrontRefinement>, Counters&) {
  throw std::logic_error(std::string("refine: ") + std::string(method_name(method())) + " does not refine ray fronts");
}

std::vector<std::uint32_t> Renderer::advance_fronts(std::span<const FrontRefinement> list) {
  const std::size_t n = static_cast<std::size_t>(scene_.width()) * scene_.height();
  const auto f_max = static_cast<std::uint32_t>(scene_.factor(scene_.levels() - 1));
  for (const FrontRefinement& q : list) {
    if (q.pixel >= n) throw std::invalid_argument("refine: pixel index " + std::to_string(q.pixel) + " outside the image");
    if (q.until % f_max != 0)
      throw std::invalid_argument("refine: a ray front must be a multiple of " + std::to_string(f_max) + ", not " +
                                  std::to_string(q.until));
  }
  if (state_.fine_until.empty()) state_.fine_until.assign(n, 0);
  std::vector<std::uint32_t> changed;
  changed.reserve(list.size());
  for (const FrontRefinement& q : list)
    if (q.until > state_.fine_until[q.pixel]) {
      state_.fine_until[q.pixel] = q.until;
      changed.push_back(q.pixel);
    }
  std::sort(changed.begin(), changed.end());
  changed.erase(std::unique(changed.begin(), changed.end()), changed.end());
  return changed;
}

void Renderer::refine_segments(std::span<const SegmentRefinement>, Counters&) {
  throw std::logic_error(std::string("refine: ") + std::string(method_name(method())) + " does not refine segments");
}

std::vector<std::uint32_t> Renderer::advance_segments(std::span<const SegmentRefinement> list, std::vector<KeySpan>& spans,
                                                      std::vector<std::size_t>& starts) {
  const int w = scene_.width();
  const std::size_t n = static_cast<std::size_t>(w) * scene_.height();
  const auto f_max = static_cast<std::uint32_t>(scene_.factor(scene_.levels() - 1));
  const int words = scene_.segment_words();
  for (const SegmentRefinement& q : list) {
    if (q.pixel >= n) throw std::invalid_argument("refine: pixel index " + std::to_string(q.pixel) + " outside the image");
    if (q.lo % f_max != 0 || q.hi % f_max != 0 || q.lo >= q.hi)
      throw std::invalid_argument("refine: a segment span must be [lo, hi) with lo < hi, both multiples of " +
                                  std::to_string(f_max) + ", not [" + std::to_string(q.lo) + ", " + std::to_string(q.hi) + ")");
    // Checked before anything changes: a refused list leaves the state as it was.
    const std::uint32_t base = state_.fine_bits.empty() ? scene_.first_key(static_cast<int>(q.pixel % static_cast<std::uint32_t>(w)),
                                                                           static_cast<int>(q.pixel / static_cast<std::uint32_t>(w)))
                                                        : state_.fine_base[q.pixel];
    if (q.hi > std::uint64_t(base) + std::uint64_t(64) * words * f_max)
      throw std::invalid_argument("refine: key " + std::to_string(q.hi) + " lies past pixel " + std::to_string(q.pixel) +
                                  "'s ray");
  }
  if (state_.fine_bits.empty() && !list.empty()) {
    state_.fine_words = words;
    state_.fine_base.resize(n);
    for (int y = 0; y < scene_.height(); ++y)
      for (int x = 0; x < w; ++x) state_.fine_base[static_cast<std::size_t>(y) * w + x] = scene_.first_key(x, y);
    state_.fine_bits.assign(n * static_cast<std::size_t>(words), 0);
  }
  const auto before = [](const SegmentRefinement& a, const SegmentRefinement& b) {
    return a.pixel < b.pixel || (a.pixel == b.pixel && a.lo < b.lo);
  };
  thread_local std::vector<SegmentRefinement> copy;
  std::span<const SegmentRefinement> sorted = list;
  if (!std::is_sorted(list.begin(), list.end(), before)) {
    copy.assign(list.begin(), list.end());
    std::sort(copy.begin(), copy.end(), before);
    sorted = copy;
  }
  std::vector<std::uint32_t> changed;
  spans.clear();
  starts.clear();
  for (const SegmentRefinement& q : sorted) {
    const std::uint32_t base = state_.fine_base[q.pixel];
    const std::uint32_t front = state_.fine_until.empty() ? 0 : state_.fine_until[q.pixel];
    std::uint64_t* bits = state_.fine_bits.data() + q.pixel * static_cast<std::size_t>(words);
    for (std::uint32_t k = std::max({q.lo, base, front}); k < q.hi; k += f_max) {
      const std::uint32_t b = (k - base) / f_max;
      if (bits[b >> 6] >> (b & 63) & 1) continue;
      bits[b >> 6] |= std::uint64_t(1) << (b & 63);
      if (changed.empty() || changed.back() != q.pixel) {
        changed.push_back(q.pixel);
        starts.push_back(spans.size());
      }
      if (spans.size() > starts.back() && spans.back().hi == k)
        spans.back().hi = k + f_max;
      else
        spans.push_back({k, k + f_max});
    }
  }
  starts.push_back(spans.size());
  return changed;
}

Refinement Renderer::whole(int level) const {
  Refinement r;
  r.region = {0, 0, scene_.width(), scene_.height(), nullptr};
  r.level = level;
  return r;
}

std::string_view vp_rays_name(VpRays r) {
  return r == VpRays::full ? "full" : r == VpRays::threshold ? "threshold" : "keep";
}

Bytes plane_bytes(const VirtualPlane* plane, const std::vector<RayEnd>& ends) {
  Bytes b;
  if (plane) {
    const PlaneBytes pb = plane->bytes();
    // "spare": held but not in use (capacity, blocks left behind by growth
    // or drops, chunk ends): part of what the plane costs.
    b.parts = {{"cells", pb.cells}, {"samples", pb.samples}, {"index", pb.index}, {"spare", pb.spare}, {"image", pb.image}};
  }
  b.parts.emplace_back("ray ends", ends.capacity() * sizeof(RayEnd));
  return b;
}

void refined_segments(const Scene& scene, const SceneState& before, const Refinement& r, int x, int y,
                      std::uint32_t end, std::vector<KeySpan>& out) {
  out.clear();
  if (!r.region.contains(x, y, scene.width())) return;
  const std::uint32_t f_max = static_cast<std::uint32_t>(scene.factor(scene.levels() - 1));
  const std::uint32_t hi = std::min(r.key_hi, end);
  const int fr = scene.factor(r.level);
  // A pixel no earlier refinement covers has its own level along its ray,
  // level 0 in front of its front and in the segments refined out of order
  // (fine_bits): the coarse segments are its level's others, from the first
  // at or past key_lo to the one holding hi - 1, adjacent ones merged.
  if (std::none_of(before.refinements.begin(), before.refinements.end(),
                   [&](const Refinement& e) { return e.region.contains(x, y, scene.width()); })) {
    const auto f = static_cast<std::uint32_t>(scene.factor(scene.pixel_level(before, x, y)));
    if (f <= static_cast<std::uint32_t>(fr) || r.key_lo >= hi) return;
    const std::uint32_t lo = std::max((r.key_lo + f - 1) / f * f, scene.fine_until(before, x, y));
    if (!scene.fine_bits(before, x, y)) {
      // No segment refined out of order: one span (O(1), as a Table I
      // refinement at scale 4 takes it for 100,000 pixels).
      if (lo < hi) out.push_back({lo, static_cast<std::uint32_t>((std::uint64_t(hi) + f - 1) / f * f)});
      return;
    }
    for (std::uint32_t j = lo; j < hi; j += f)
      if (!scene.fine_at(before, x, y, j)) {
        if (!out.empty() && out.back().hi == j)
          out.back().hi = j + f;
        else
          out.push_back({j, j + f});
      }
    return;
  }
  for (std::uint32_t j = r.key_lo - r.key_lo % f_max; j < hi;) {
    const Scene::Segment seg = scene.segment(before, x, y, j);
    const int f = scene.factor(seg.level);
    if (j >= r.key_lo && f > fr) {
      if (!out.empty() && out.back().hi == j)
        out.back().hi = j + static_cast<std::uint32_t>(f);
      else
        out.push_back({j, j + static_cast<std::uint32_t>(f)});
    }
    j += static_cast<std::uint32_t>(f);
  }
}

void refined_spans(const Scene& scene, const SceneState& before, std::span<const KeySpan> spans, int x, int y,
                   std::uint32_t end, std::vector<KeySpan>& out) {
  thread_local std::vector<KeySpan> one;
  out.clear();
  Refinement r;
  r.region = {0, 0, scene.width(), scene.height(), nullptr};
  r.level = 0;
  for (const KeySpan& k : spans) {
    r.key_lo = k.lo;
    r.key_hi = k.hi;
    refined_segments(scene, before, r, x, y, end, one);
    for (const KeySpan& o : one)
      if (!out.empty() && out.back().hi == o.lo)
        out.back().hi = o.hi;
      else
        out.push_back(o);
  }
}

std::unique_ptr<Renderer> make_renderer(Method m, const Scene& scene, const SceneState& state,
                                        const RendererOptions& options) {
  if (state.base < 0 || state.base >= scene.levels()) throw std::invalid_argument("renderer: no such base level");
  switch (m) {
    case Method::exact: return make_exact_renderer(scene, state);
    case Method::vp: return make_vp_renderer(scene, state, options.plane, options.vp_rays);
    case Method::sb: return make_sb_renderer(scene, state, false, options.sb_samples);
    case Method::sb_array: return make_sb_renderer(scene, state, true, options.sb_samples);
    case Method::splat_exact:
    case Method::splat_vp: return make_splat_renderer(m, scene, state, options);
  }
  throw std::invalid_argument("renderer: unknown method");
}

}  // namespace vplane::engine
