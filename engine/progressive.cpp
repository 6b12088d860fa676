#include "engine/progressive.h"

#include <algorithm>
#include <array>
#include <bit>
#include <chrono>
#include <cmath>
#include <numeric>
#include <stdexcept>

#include <glm/common.hpp>
#include <glm/geometric.hpp>

#include <tbb/blocked_range.h>
#include <tbb/parallel_for.h>

namespace vplane::engine {

namespace {

using Clock = std::chrono::steady_clock;

double seconds(Clock::duration d) { return std::chrono::duration<double>(d).count(); }

bool same(const octree::NodeRef& a, const octree::NodeRef& b) { return a.x == b.x && a.y == b.y && a.z == b.z; }
// A leaf's place in a table of a level's leaves, x fastest.
std::size_t leaf_index(const datasets::Dims& d, const octree::NodeRef& n) {
  return static_cast<std::size_t>((n.z * d.y + n.y) * d.x + n.x);
}

// Shaded colours of a colour range: Blinn-Phong with n.l in [0, 1]
// (Scene::sample), clamped to [0, 1].
void shade(const ShadingOptions& sh, glm::dvec3& lo, glm::dvec3& hi) {
  if (!sh.enabled) return;
  if (sh.ambient < 0.0f || sh.diffuse < 0.0f || sh.specular < 0.0f) {
    lo = glm::dvec3(0.0);
    hi = glm::dvec3(1.0);
    return;
  }
  lo = glm::clamp(lo * double(sh.ambient), 0.0, 1.0);
  hi = glm::clamp(hi * double(sh.ambient + sh.diffuse) + double(sh.specular), 0.0, 1.0);
}

using Leaf = FrontBounder::Leaf;

// Every leaf of a level's octree, classified; `f` fine samples make a
// coarse segment (Leaf::f_lo, f_hi).
std::vector<Leaf> classify_leaves(const Scene& scene, int level, int f) {
  std::vector<Leaf> out;
  const octree::Octree* t = scene.tree(level);
  if (!t) return out;
  const datasets::Dims d = t->nodes(0);
  out.resize(static_cast<std::size_t>(d.x * d.y * d.z));
  const double ratio = scene.opacity_ratio(level);
  const datasets::TransferFunction& tf = scene.tf();
  const ShadingOptions& sh = scene.options().shading;
  tbb::parallel_for(std::int64_t(0), d.z, [&](std::int64_t z) {
    for (std::int64_t y = 0; y < d.y; ++y)
      for (std::int64_t x = 0; x < d.x; ++x) {
        const octree::NodeRef n{0, x, y, z};
        Leaf& l = out[leaf_index(d, n)];
        l.lo = t->sampled_min(n);
        l.hi = t->sampled_max(n);
        l.unknown = t->non_finite(n);
        if (t->transparent(n)) {  // the octree's classification: opacity 0 over the range
          l.constant = true;
          l.a_lo = l.a_hi = l.f_lo = l.f_hi = 0.0;
          l.c_lo = l.c_hi = glm::dvec3(0.0);
          continue;
        }
        datasets::TransferFunction::Range r;
        if (l.unknown)
          r = tf.range(std::numeric_limits<float>::quiet_NaN(), std::numeric_limits<float>::quiet_NaN());
        else if (l.lo <= l.hi)
          r = tf.range(l.lo, l.hi);  // else no finite voxel: transparent
        l.constant = r.constant;
        l.a_lo = correct_opacity(r.opacity_lo, ratio);
        l.a_hi = correct_opacity(r.opacity_hi, ratio);
        l.c_lo = glm::dvec3(r.colour_lo);
        l.c_hi = glm::dvec3(r.colour_hi);
        shade(sh, l.c_lo, l.c_hi);
        l.f_lo = -std::expm1(double(f) * std::log1p(-std::min(l.a_lo, 1.0 - 1e-16)));
        l.f_hi = l.a_hi >= 1.0 ? 1.0 : -std::expm1(double(f) * std::log1p(-l.a_hi));
      }
  });
  return out;
}

// The union of leaves a run of samples reads.
struct Reach {
  float lo = std::numeric_limits<float>::infinity(), hi = -std::numeric_limits<float>::infinity();
  bool unknown = false, constant = true, any = false;
  double a_lo = 1.0, a_hi = 0.0, f_lo = 1.0, f_hi = 0.0;
  glm::dvec3 c_lo{1.0}, c_hi{0.0};
  void add(const Leaf& l) {
    constant = constant && l.constant && (!any || (a_lo == l.a_lo && a_hi == l.a_hi && c_lo == l.c_lo && c_hi == l.c_hi));
    any = true;
    lo = std::min(lo, l.lo);
    hi = std::max(hi, l.hi);
    unknown = unknown || l.unknown;
    a_lo = std::min(a_lo, l.a_lo);
    a_hi = std::max(a_hi, l.a_hi);
    // The composites are monotone in the opacity: the union's are the
    // extremes of the leaves'.
    f_lo = std::min(f_lo, l.f_lo);
    f_hi = std::max(f_hi, l.f_hi);
    // A colour counts where the opacity can be positive.
    if (l.a_hi > 0.0) {
      c_lo = glm::min(c_lo, l.c_lo);
      c_hi = glm::max(c_hi, l.c_hi);
    }
  }
};

// The leaves the samples at keys [i0, i1] of a ray read: a leaf is a box
// and each axis's leaf index is monotone along a ray, so when both ends lie
// in one leaf every key between does: bisect only where they differ.
void reach(const octree::Octree& t, const std::vector<Leaf>& leaves, const Ray& ray, double step, std::uint32_t i0,
           std::uint32_t i1, const octree::NodeRef& n0, const octree::NodeRef& n1, Reach& r) {
  const datasets::Dims d = t.nodes(0);
  auto at = [&](const octree::NodeRef& n) -> const Leaf& { return leaves[leaf_index(d, n)]; };
  if (same(n0, n1)) {
    r.add(at(n0));
    return;
  }
  if (i1 - i0 <= 1) {
    r.add(at(n0));
    r.add(at(n1));
    return;
  }
  const std::uint32_t m = i0 + (i1 - i0) / 2;
  const octree::NodeRef nm = t.leaf_at(ray.origin + ray.dir * ((double(m) + 0.5) * step));
  reach(t, leaves, ray, step, i0, m, n0, nm, r);
  reach(t, leaves, ray, step, m, i1, nm, n1, r);
}

// What the bound proves homogeneous: both ranges one value, the same, under
// one opacity and colour (the caller checks all f samples lie in the box).
bool homogeneous_ranges(const Reach& rf, const Reach& rc) {
  return !rf.unknown && !rc.unknown && rf.lo == rf.hi && rc.lo == rc.hi && rf.lo == rc.lo && rf.constant;
}

}  // namespace

SegmentKeys keys_in_box(const Ray& ray, double step, std::uint32_t k, std::uint32_t f) {
  std::uint32_t i0 = k, i1 = k + f - 1;
  while (i0 <= i1 && (double(i0) + 0.5) * step < ray.t0) ++i0;
  while (i1 > i0 && (double(i1) + 0.5) * step >= ray.t1) --i1;
  const bool in = i0 <= i1 && (double(i0) + 0.5) * step >= ray.t0 && (double(i1) + 0.5) * step < ray.t1;
  return {i0, i1, in ? i1 - i0 + 1 : 0};
}

FrontBounder::FrontBounder(const Scene& scene, int level)
    : scene_(scene),
      level_(level),
      fine_(classify_leaves(scene, 0, scene.factor(level))),
      coarse_(level == 0 ? std::vector<Leaf>{} : classify_leaves(scene, level, 1)) {}

FrontBound front_bound(const Renderer& renderer, int x, int y, bool skip_homogeneous) {
  const FrontBounder b(renderer.scene(), renderer.scene().pixel_level(renderer.state(), x, y));
  return b.bound(renderer, x, y, skip_homogeneous);
}

SegmentEstimator::SegmentEstimator(const Scene& scene, int cell, int stride) {
  cell = std::clamp(cell, 1, 64);
  stride = std::clamp(stride, 1, cell);
  shift_ = 0;
  while ((1 << (shift_ + 1)) <= cell) ++shift_;
  const int c = 1 << shift_;  // a power of two: a shift per axis in at()
  const datasets::Volume& v = *scene.level(0).volume;
  const datasets::Dims d = v.dims();
  const std::int64_t dim[3] = {d.x, d.y, d.z};
  for (int a = 0; a < 3; ++a) {
    cells_[a] = (dim[a] + c - 1) / c;
    hi_[a] = double(dim[a] - 1);
  }
  const glm::dvec3 sp = v.spacing();
  inv_spacing_ = 1.0 / sp;
  stats_.assign(static_cast<std::size_t>(cells_[0] * cells_[1] * cells_[2]), glm::vec4(0.0f));
  const datasets::TransferFunction& tf = scene.tf();
  const ShadingOptions& sh = scene.options().shading;
  const double ratio = scene.opacity_ratio(0);
  const octree::Octree* tree = scene.tree(0);
  const int leaf = tree ? tree->leaf() : 0;
  const glm::vec3 dir(scene.camera().ray(scene.width() / 2, scene.height() / 2).dir);
  const glm::vec3 inv(inv_spacing_);
  // The headlight's factor and added term by n.l, in 256 steps.
  std::array<float, 257> mul{}, add{};
  for (int i = 0; i <= 256; ++i) {
    const double ndl = i / 256.0;
    mul[static_cast<std::size_t>(i)] = static_cast<float>(sh.ambient + sh.diffuse * ndl);
    add[static_cast<std::size_t>(i)] = static_cast<float>(sh.specular * std::pow(ndl, double(sh.shininess)));
  }
  const float flat = sh.ambient + sh.diffuse;
  const float* data = v.data().data();
  const std::int64_t sx = 1, sy = d.x, sz = d.x * d.y;
  tbb::parallel_for(std::int64_t(0), cells_[2], [&](std::int64_t cz) {
    for (std::int64_t cy = 0; cy < cells_[1]; ++cy)
      for (std::int64_t cx = 0; cx < cells_[0]; ++cx) {
        const std::int64_t x0 = cx * c, y0 = cy * c, z0 = cz * c;
        // A cell inside a leaf the octree finds transparent holds nothing.
        if (tree && leaf % c == 0 && tree->transparent({0, x0 / leaf, y0 / leaf, z0 / leaf})) continue;
        glm::vec4 sum(0.0f);
        int n = 0;
        for (std::int64_t z = z0; z < std::min(z0 + c, d.z); z += stride)
          for (std::int64_t y = y0; y < std::min(y0 + c, d.y); y += stride)
            for (std::int64_t x = x0; x < std::min(x0 + c, d.x); x += stride) {
              ++n;
              const std::int64_t i = z * sz + y * sy + x;
              const float value = data[i];
              if (!std::isfinite(value)) continue;
              const datasets::TransferFunction::Sample s = tf.lookup(value);
              if (!(s.opacity > 0.0f)) continue;
              const float a = static_cast<float>(correct_opacity(s.opacity, ratio));
              glm::vec3 col = s.colour;
              if (sh.enabled) {
                // Central differences of the voxels, one-sided at the faces.
                const std::int64_t xm = x > 0 ? sx : 0, xp = x + 1 < d.x ? sx : 0;
                const std::int64_t ym = y > 0 ? sy : 0, yp = y + 1 < d.y ? sy : 0;
                const std::int64_t zm = z > 0 ? sz : 0, zp = z + 1 < d.z ? sz : 0;
                const glm::vec3 g((data[i + xp] - data[i - xm]) * inv.x, (data[i + yp] - data[i - ym]) * inv.y,
                                  (data[i + zp] - data[i - zm]) * inv.z);
                const float len = glm::length(g);
                if (len > 1e-6f && std::isfinite(len)) {
                  const float ndl = std::min(1.0f, std::abs(glm::dot(g, dir)) / len);
                  const auto k = static_cast<std::size_t>(ndl * 256.0f + 0.5f);
                  col = col * mul[k] + glm::vec3(add[k]);
                } else {
                  col = col * flat;
                }
                col = glm::clamp(col, glm::vec3(0.0f), glm::vec3(1.0f));
              }
              sum += glm::vec4(a * col, a);
            }
        if (n) stats_[static_cast<std::size_t>((cz * cells_[1] + cy) * cells_[0] + cx)] = sum / float(n);
      }
  });
}

FrontBound FrontBounder::bound(const Renderer& renderer, int x, int y, bool skip_homogeneous) const {
  FrontBound fb;
  const Scene& scene = scene_;
  const SceneState& st = renderer.state();
  const Ray ray = scene.camera().ray(x, y);
  const std::uint32_t front = scene.fine_until(st, x, y);
  if (!ray.hits()) return fb;  // both images are empty there
  // Both images stop their rays early; the renderer rounds.
  const double slack = 2.0 * scene.options().termination + renderer.rounding_bound(x, y);
  const int level = scene.pixel_level(st, x, y);
  const octree::Octree* fine = scene.tree(0);
  const octree::Octree* coarse = scene.tree(level);
  if (level == 0 || level != level_ || !fine || !coarse) {
    // Level 0 is the reference's own sampling; at another level than the
    // bounder's, or without octrees, nothing is bounded.
    fb.refinable = level == 0 ? 0.0 : 1.0;
    fb.bound = slack + fb.refinable;
    return fb;
  }
  const auto f = static_cast<std::uint32_t>(scene.factor(level));
  const double step = scene.step_world();
  const bool edited = !st.edits.empty();
  const datasets::Dims dc = coarse->nodes(0);
  // The most transmittance the fine ray can have in front of segment k.
  double t = renderer.transmittance_before(x, y, front);
  const double t_front = t;
  double sum = 0.0;
  const double first = std::max(0.0, std::floor(ray.t0 / step));
  std::uint32_t k = std::max(front, static_cast<std::uint32_t>(first) / f * f);
  bool behind = false;  // the walk stopped before the ray's end
  // Empty space: a segment whose fine samples and coarse sample all lie
  // where the octrees of level 0 and of the level are transparent adds
  // nothing; the walk jumps over such runs of segments.
  octree::Octree::RayCursor cur_f(*fine, ray.origin, ray.dir), cur_c(*coarse, ray.origin, ray.dir);
  octree::Octree::RayCursor::Span sf{-1.0, -1.0}, sc{-1.0, -1.0};
  // Segments refined out of order behind the front (SceneState::fine_bits).
  const bool bits = !st.fine_bits.empty();
  for (;; k += f) {
    if (double(k) * step >= ray.t1) break;
    if (t < 1e-4) {
      behind = true;
      break;
    }
    const double tc = (double(k) + 0.5 * f) * step;  // the coarse sample
    {
      const double first_t = std::max(ray.t0, (double(k) + 0.5) * step);
      const double last_t = (double(k + f) - 0.5) * step;
      // Spans that end at the first leaf face past this segment: the walk
      // may stop at any segment, and a span to the end of the matter cost
      // a step per leaf all the way (a sixth of a schedule's instructions).
      if (first_t >= sf.b) sf = cur_f.next(first_t, last_t);
      if (tc >= sc.b) sc = cur_c.next(tc, tc);
      // Both next visible spans start past this segment's samples: jump to
      // the segment holding the nearer start.
      if (sf.a > last_t && sc.a > tc) {
        const double a = std::min(sf.a, sc.a);
        if (!std::isfinite(a) || a >= ray.t1) break;
        const auto to = static_cast<std::uint32_t>(std::floor(a / step)) / f * f;
        if (to > k) {
          k = to - f;  // the loop's increment lands on it
          continue;
        }
      }
    }
    // The keys of the segment inside the ray's box, and what they read.
    const auto [i0, i1, n_in] = keys_in_box(ray, step, k, f);
    Reach rf, rc;
    if (n_in > 0)
      reach(*fine, fine_, ray, step, i0, i1, fine->leaf_at(ray.origin + ray.dir * ((double(i0) + 0.5) * step)),
            fine->leaf_at(ray.origin + ray.dir * ((double(i1) + 0.5) * step)), rf);
    const bool coarse_in = tc >= ray.t0 && tc < ray.t1;
    if (coarse_in) {
      const octree::NodeRef n = coarse->leaf_at(ray.origin + ray.dir * tc);
      rc.add(coarse_[leaf_index(dc, n)]);
    }
    // Opacities: each fine sample's, then the segment's composite of n_in.
    double af_lo = rf.any ? rf.a_lo : 0.0, af_hi = rf.any ? rf.a_hi : 0.0;
    double ac_lo = rc.any ? rc.a_lo : 0.0, ac_hi = rc.any ? rc.a_hi : 0.0;
    if (edited) af_lo = ac_lo = 0.0, af_hi = ac_hi = 1.0;  // an edit may scale any of them
    if (n_in == f && rf.any && !edited) {
      af_lo = rf.f_lo;  // the leaves' composites of f samples
      af_hi = rf.f_hi;
    } else {
      af_lo = -std::expm1(double(n_in) * std::log1p(-std::min(af_lo, 1.0 - 1e-16)));
      af_hi = af_hi >= 1.0 ? 1.0 : -std::expm1(double(n_in) * std::log1p(-af_hi));
    }
    if (bits && scene.fine_at(st, x, y, k)) {
      // Already at level 0: it adds no error.
      t *= 1.0 - af_lo;
      continue;
    }
    const glm::dvec3 cf_lo = rf.any ? rf.c_lo : glm::dvec3(0.0), cf_hi = rf.any ? rf.c_hi : glm::dvec3(0.0);
    const glm::dvec3 cc_lo = rc.any ? rc.c_lo : glm::dvec3(0.0), cc_hi = rc.any ? rc.c_hi : glm::dvec3(0.0);
    double dcol = 0.0;
    for (int ch = 0; ch < 3; ++ch)
      dcol = std::max({dcol, std::max(cf_hi[ch], 0.0) * af_hi - std::max(cc_lo[ch], 0.0) * ac_lo,
                       std::max(cc_hi[ch], 0.0) * ac_hi - std::max(cf_lo[ch], 0.0) * af_lo});
    const double da = std::max({0.0, af_hi - ac_lo, ac_hi - af_lo});
    double e = t * (dcol + da);
    double e_sel = e;
    const bool homogeneous = skip_homogeneous && !edited && n_in == f && coarse_in && homogeneous_ranges(rf, rc);
    if (homogeneous) {
      // One value everywhere: the same class, colour and (no gradient)
      // shading; the fine samples composite to the coarse one up to the
      // float rounding of f opacities.
      ++fb.homogeneous;
      e = t * 4.0 * f * 0x1p-24;
      e_sel = 0.0;
    }
    sum += e;
    fb.largest = std::max(fb.largest, e_sel);
    t *= 1.0 - af_lo;
    // The other bound is the smaller from here on, and a segment needs
    // refining: nothing further changes the result.
    if (sum >= t_front && fb.largest > 0.0) break;
  }
  // Whatever lies behind the walk changes the pixel by at most t per channel.
  if (behind) sum += 2.0 * t, fb.largest = std::max(fb.largest, 2.0 * t);
  fb.refinable = std::min({sum, t_front, 1.0});
  fb.bound = fb.refinable + slack;
  return fb;
}

// Segments behind an estimated transmittance this low get no estimate
// (their error is at most this much); the bound's rounds take them.
constexpr double estimate_floor = 1e-3;

FrontBounder::Start FrontBounder::start(const Renderer& renderer, int x, int y, const SegmentEstimator& est) const {
  const Scene& scene = scene_;
  const SceneState& st = renderer.state();
  Start s;
  s.ray = scene.camera().ray(x, y);
  if (!s.ray.hits()) return s;
  const int level = scene.pixel_level(st, x, y);
  if (level == 0 || level != level_ || !scene.tree(0) || !scene.tree(level)) return s;
  s.f = static_cast<std::uint32_t>(scene.factor(level));
  const double step = scene.step_world();
  const std::uint32_t front = scene.fine_until(st, x, y);
  // The estimated fine transmittance in front of each segment, from the
  // structure's own at the front.
  s.t = renderer.transmittance_before(x, y, front);
  s.cells = est.ray_cells(s.ray.origin, s.ray.dir, step);
  const double first = std::max(0.0, std::floor(s.ray.t0 / step));
  s.k0 = std::max(front, static_cast<std::uint32_t>(first) / s.f * s.f);
  s.ok = true;
  return s;
}

bool FrontBounder::shares(const Start& a, const Start& b, const SegmentEstimator& est) const {
  // The walk reads the ray's direction and extent (keys_in_box, the
  // octree's spans), its start and the cells; the origin only through the
  // cells and the spans, and cells nest in the level-0 leaves where the
  // walk jumps (walk_cells), so one column of cells is one of leaves.
  return a.ok && b.ok && a.ray.dir == b.ray.dir && a.ray.t0 == b.ray.t0 && a.ray.t1 == b.ray.t1 && a.k0 == b.k0 &&
         a.f == b.f && a.t == b.t && est.same_cells(a.cells, b.cells);
}

void FrontBounder::walk_cells(const Start& s, std::span<const std::uint32_t> stored, const SegmentEstimator& est,
                              std::vector<Visit>& out) const {
  out.clear();
  const octree::Octree* fine = scene_.tree(0);
  const Ray& ray = s.ray;
  const std::uint32_t f = s.f;
  const double step = scene_.step_world();
  double t = s.t;
  std::size_t ci = 0;
  // Empty space: where the level-0 octree is transparent the cells hold
  // nothing (when cells nest in leaves, as the estimator's means assume),
  // and a segment there without a stored sample has nothing to change; the
  // walk jumps to the next visible span or stored sample.
  const bool jumps = fine->leaf() % est.cell_side() == 0;
  octree::Octree::RayCursor cur(*fine, ray.origin, ray.dir);
  octree::Octree::RayCursor::Span sf{-1.0, -1.0};
  for (std::uint32_t k = s.k0; double(k) * step < ray.t1 && t >= estimate_floor; k += f) {
    while (ci < stored.size() && stored[ci] < k) ++ci;
    if (jumps) {
      const double first_t = std::max(ray.t0, (double(k) + 0.5) * step);
      const double last_t = (double(k + f) - 0.5) * step;
      if (first_t >= sf.b) sf = cur.next(first_t, last_t);
      if (sf.a > last_t && (ci == stored.size() || stored[ci] >= k + f)) {
        std::uint32_t to = ci < stored.size() ? stored[ci] / f * f : UINT32_MAX;
        if (std::isfinite(sf.a) && sf.a < ray.t1)
          to = std::min(to, static_cast<std::uint32_t>(std::min(std::floor(sf.a / step), double(UINT32_MAX - f))) / f * f);
        if (to == UINT32_MAX) break;  // nothing visible nor stored behind
        if (to > k) {
          k = to - f;  // the loop's increment lands on it
          continue;
        }
      }
    }
    const auto [i0, i1, n_in] = keys_in_box(ray, step, k, f);
    int visible = 0;
    const glm::dvec4 expect = n_in > 0 ? glm::dvec4(est.composite(s.cells, i0, i1, visible)) : glm::dvec4(0.0);
    out.push_back({k, i0, i1, n_in, visible, expect, t});
    t *= 1.0 - expect.a;
  }
}

void FrontBounder::score(const Renderer& renderer, int x, int y, const Start& s, std::span<const Visit> visits,
                         std::span<const Renderer::Contribution> cs, bool skip_homogeneous,
                         std::vector<SegmentEstimate>& out) const {
  const Scene& scene = scene_;
  const SceneState& st = renderer.state();
  const octree::Octree* fine = scene.tree(0);
  const octree::Octree* coarse = scene.tree(level_);
  const datasets::Dims dc = coarse->nodes(0), df = fine->nodes(0);
  const Ray& ray = s.ray;
  const std::uint32_t f = s.f;
  const double step = scene.step_world();
  const bool edited = !st.edits.empty();
  const bool bits = !st.fine_bits.empty();
  std::size_t ci = 0;
  for (const Visit& v : visits) {
    const std::uint32_t k = v.k;
    while (ci < cs.size() && cs[ci].key < k) ++ci;
    if (bits && scene.fine_at(st, x, y, k)) continue;  // already at level 0
    // Against the stored coarse sample (none: transparent there). Where
    // this pixel's own walk would have jumped (a walk shared with pixels
    // that store samples there), the cells are empty and it stores none:
    // e = 0, as if jumped.
    glm::dvec4 stored(0.0);
    if (ci < cs.size() && cs[ci].key == k) {
      const double a = cs[ci].opacity;
      stored = glm::dvec4(a * cs[ci].rgb[0] / 255.0, a * cs[ci].rgb[1] / 255.0, a * cs[ci].rgb[2] / 255.0, a);
    }
    const glm::dvec4 diff = glm::abs(v.expect - stored);
    const double e = v.t_here * std::max({diff.r, diff.g, diff.b, diff.a});
    if (!(e > 1e-6)) continue;
    // Never a segment the bound proves homogeneous (FrontBound), on this
    // pixel's own ray.
    const double tc = (double(k) + 0.5 * f) * step;
    const bool coarse_in = tc >= ray.t0 && tc < ray.t1;
    if (skip_homogeneous && !edited && v.n_in == f && coarse_in) {
      // A homogeneous segment reads one value in every leaf: a first leaf
      // of a range settles most of them.
      const octree::NodeRef n0 = fine->leaf_at(ray.origin + ray.dir * ((double(v.i0) + 0.5) * step));
      const Leaf& l0 = fine_[leaf_index(df, n0)];
      if (!l0.unknown && l0.lo == l0.hi && l0.constant) {
        Reach rf, rc;
        reach(*fine, fine_, ray, step, v.i0, v.i1, n0, fine->leaf_at(ray.origin + ray.dir * ((double(v.i1) + 0.5) * step)), rf);
        rc.add(coarse_[leaf_index(dc, coarse->leaf_at(ray.origin + ray.dir * tc))]);
        if (homogeneous_ranges(rf, rc)) continue;
      }
    }
    out.push_back({k, static_cast<float>(e), static_cast<float>(std::max(1, v.visible))});
  }
}

void FrontBounder::estimates(const Renderer& renderer, int x, int y, bool skip_homogeneous, const SegmentEstimator& est,
                             std::vector<SegmentEstimate>& out) const {
  // A group of one: its own walk.
  thread_local std::vector<std::vector<SegmentEstimate>> outs;
  const auto p = static_cast<std::uint32_t>(y * scene_.width() + x);
  estimates(renderer, std::span<const std::uint32_t>(&p, 1), skip_homogeneous, est, outs);
  out.insert(out.end(), outs[0].begin(), outs[0].end());
}

std::size_t FrontBounder::estimates(const Renderer& renderer, std::span<const std::uint32_t> pixels,
                                    bool skip_homogeneous, const SegmentEstimator& est,
                                    std::vector<std::vector<SegmentEstimate>>& outs) const {
  const auto w = static_cast<std::uint32_t>(scene_.width());
  const std::size_t n = pixels.size();
  outs.resize(n);
  for (auto& o : outs) o.clear();
  thread_local std::vector<Start> starts;
  thread_local std::vector<std::vector<Renderer::Contribution>> cs;
  thread_local std::vector<std::uint32_t> keys, group;
  thread_local std::vector<Visit> visits;
  thread_local std::vector<char> done;
  starts.resize(n);
  if (cs.size() < n) cs.resize(n);
  done.assign(n, 0);
  for (std::size_t i = 0; i < n; ++i) {
    const int x = static_cast<int>(pixels[i] % w), y = static_cast<int>(pixels[i] / w);
    starts[i] = start(renderer, x, y, est);
    if (!starts[i].ok) {
      done[i] = 1;
      continue;
    }
    if (!renderer.contributions(x, y, cs[i])) cs[i].clear();
  }
  // Each pixel not yet done leads a group of those after it that share its
  // walk: one walk over the union of their stored keys.
  std::size_t walks = 0;
  for (std::size_t i = 0; i < n; ++i) {
    if (done[i]) continue;
    group.clear();
    for (std::size_t j = i; j < n; ++j)
      if (!done[j] && (j == i || shares(starts[i], starts[j], est))) {
        group.push_back(static_cast<std::uint32_t>(j));
        done[j] = 1;
      }
    keys.clear();
    for (std::uint32_t j : group)
      for (const auto& c : cs[j]) keys.push_back(c.key);
    if (group.size() > 1) {
      std::sort(keys.begin(), keys.end());
      keys.erase(std::unique(keys.begin(), keys.end()), keys.end());
    }
    walk_cells(starts[i], keys, est, visits);
    ++walks;
    for (std::uint32_t j : group)
      score(renderer, static_cast<int>(pixels[j] % w), static_cast<int>(pixels[j] / w), starts[j], visits, cs[j],
            skip_homogeneous, outs[j]);
  }
  return walks;
}

std::uint32_t FrontBounder::until(const Renderer& renderer, int x, int y, const FrontBound& fb, double tau) const {
  const Scene& scene = scene_;
  const std::uint32_t front = scene.fine_until(renderer.state(), x, y);
  const Ray ray = scene.camera().ray(x, y);
  if (!ray.hits() || !(fb.largest > 0.0)) return front;
  const auto f = static_cast<std::uint32_t>(scene.factor(scene.pixel_level(renderer.state(), x, y)));
  const double step = scene.step_world();
  const auto end = static_cast<std::uint32_t>(std::min(std::ceil(ray.t1 / step / f) * f, double(UINT32_MAX - f)));
  if (front >= end) return front;
  if (tau <= 0.0) return end;
  if (fb.refinable < tau) return front;
  const std::uint32_t to = renderer.key_below(x, y, front, 0.25 * tau);
  return std::min(end, std::max(front + f, to == UINT32_MAX ? end : (to + f - 1) / f * f));
}

double pixel_estimate(const Renderer& renderer, int x, int y, std::vector<Renderer::Contribution>& cs) {
  const Scene& scene = renderer.scene();
  const int level = scene.pixel_level(renderer.state(), x, y);
  if (level == 0 || !renderer.contributions(x, y, cs)) return 0.0;
  const octree::Octree* tree = scene.tree(0);
  const Ray ray = scene.camera().ray(x, y);
  double e = 0.0, shown = 0.0;
  for (const Renderer::Contribution& c : cs) {
    if (c.weight == 0.0f) continue;  // a sample that shows nothing (no octree look-up)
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
  double bound_now = std::numeric_limits<double>::quiet_NaN();
  // The segment order by estimates bounds every pixel only after its
  // estimate phase: until then its points log no bound.
  bool bounds_logged = !(options.schedule == Schedule::segments && options.estimate_first);

  // One point of the log; true when a stop condition holds.
  auto point = [&](bool pass_end) {
    AnytimePoint p;
    p.bound = bounds_logged ? bound_now : std::numeric_limits<double>::quiet_NaN();
    p.elapsed_s = seconds(work);
    p.samples = res.counters.samples;
    if (hooks.error) p.rmse = hooks.error(renderer);
    p.level = level;
    p.refined = refined;
    p.pass_end = pass_end;
    res.log.push_back(p);
    if (hooks.point) hooks.point(renderer, p);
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

  if (options.schedule == Schedule::segments) {
    // Ray fronts to level 0, the pixels with the largest error bound first
    // (FrontBounder): rounds with a threshold tau that falls 4-fold, each taking
    // every pixel whose bound is at least tau, in batches (the first round
    // in tiles ordered by the error estimate, below); the region of
    // interest first, whole. Pixels whose bound changed are bounded again
    // after each batch.
    t0 = Clock::now();
    const auto n = static_cast<std::size_t>(w) * h;
    const auto f_max = static_cast<std::uint32_t>(scene.factor(scene.levels() - 1));
    std::vector<FrontBound> fb(n);
    const FrontBounder bounder(scene, top);
    std::vector<std::uint32_t> covered;
    for (int y = 0; y < h; ++y)
      for (int x = 0; x < w; ++x)
        if (scene.covers(x, y)) covered.push_back(static_cast<std::uint32_t>(y * w + x));
    double sum_sq = 0.0;
    auto bound = [&](std::span<const std::uint32_t> pixels) {
      for (std::uint32_t p : pixels) sum_sq -= fb[p].bound * fb[p].bound;
      tbb::parallel_for(tbb::blocked_range<std::size_t>(0, pixels.size(), 64), [&](const tbb::blocked_range<std::size_t>& r) {
        for (std::size_t i = r.begin(); i < r.end(); ++i) {
          const std::uint32_t p = pixels[i];
          fb[p] = bounder.bound(renderer, static_cast<int>(p % static_cast<std::uint32_t>(w)),
                                static_cast<int>(p / static_cast<std::uint32_t>(w)), options.skip_homogeneous);
        }
      });
      for (std::uint32_t p : pixels) sum_sq += fb[p].bound * fb[p].bound;
      bound_now = std::sqrt(std::max(0.0, sum_sq) / double(n));
    };
    auto count_homogeneous = [&] {
      std::uint64_t homogeneous = 0;
      for (std::uint32_t p : covered) homogeneous += fb[p].homogeneous;
      res.homogeneous = homogeneous;
    };
    std::vector<std::uint32_t> roi_pixels;
    if (options.roi)
      for (std::uint32_t p : covered)
        if (options.roi->contains(static_cast<int>(p % static_cast<std::uint32_t>(w)),
                                  static_cast<int>(p / static_cast<std::uint32_t>(w)), w))
          roi_pixels.push_back(p);
    // With estimate_first, every pixel is bounded after the estimate phase
    // (the region of interest's at once).
    if (!options.estimate_first) {
      bound(covered);
      count_homogeneous();
    } else {
      bound(roi_pixels);
    }
    const Clock::duration b0 = Clock::now() - t0;
    work += b0;
    res.estimate_s += seconds(b0);
    const std::size_t batch_size = std::max<std::size_t>(
        1, (covered.size() + static_cast<std::size_t>(options.batches) - 1) / static_cast<std::size_t>(options.batches));
    std::vector<std::uint32_t> selected, batch;
    std::vector<Renderer::FrontRefinement> list;
    // Takes `pixels` through their segments with e >= tau, in the order
    // given; true on a stop. A round's pixels are within a factor 4 of each
    // other's bound, so they are not sorted by it (sorting 400,000 of them
    // cost 30 ms a round at scale 4, as much as refining a batch).
    auto take = [&](std::vector<std::uint32_t>& pixels, double tau) {
      for (std::size_t at = 0; at < pixels.size(); at += batch_size) {
        t0 = Clock::now();
        batch.assign(pixels.begin() + static_cast<std::ptrdiff_t>(at),
                     pixels.begin() + static_cast<std::ptrdiff_t>(std::min(pixels.size(), at + batch_size)));
        list.clear();
        for (std::uint32_t p : batch) {
          const int x = static_cast<int>(p % static_cast<std::uint32_t>(w)), y = static_cast<int>(p / static_cast<std::uint32_t>(w));
          const std::uint32_t until = (bounder.until(renderer, x, y, fb[p], tau) + f_max - 1) / f_max * f_max;
          const std::uint32_t was = scene.fine_until(renderer.state(), x, y);
          if (until <= was) continue;
          list.push_back({p, until});
          // The coarse segments it takes (not those refined out of order).
          const auto f = static_cast<std::uint32_t>(scene.factor(scene.pixel_level(renderer.state(), x, y)));
          for (std::uint32_t k = was; k < until; k += f) res.segments_refined += !scene.fine_at(renderer.state(), x, y, k);
        }
        const Clock::duration sel = Clock::now() - t0;
        t0 = Clock::now();
        renderer.refine_fronts(list, res.counters);
        const Clock::duration ref = Clock::now() - t0;
        t0 = Clock::now();
        bound(batch);
        const Clock::duration sel2 = Clock::now() - t0;
        work += sel + ref + sel2;
        res.estimate_s += seconds(sel + sel2);
        refined += list.size();
        if (point(false)) return true;
      }
      return false;
    };
    if (options.roi) {
      selected.clear();
      for (std::uint32_t p : roi_pixels)
        if (fb[p].largest > 0.0) selected.push_back(p);
      if (take(selected, 0.0)) return res;
    }
    if (options.estimate_first) {
      // Single segments out of order, by estimated error per fine sample
      // (SegmentEstimator), largest first, in batches of about 1/batches
      // of the estimated fine samples. Estimates are made once, after the
      // region of interest (its fronts are at the rays' ends: it has none)
      // and before any of them is refined; what they leave, the bound's
      // rounds below take. The phase's points log no bound.
      t0 = Clock::now();
      struct Candidate {
        std::uint32_t pixel, key;
        float error, cost;
      };
      // Bands of one cell's rows, in groups of one cell's columns, each
      // group's pixels sharing the walk of the estimator's cells where
      // their rays allow (FrontBounder::estimates); a band's candidates by
      // row, a row's by column, so that the bands in order give them in
      // pixel order.
      const SegmentEstimator est(scene);
      const int side = est.cell_side();
      std::vector<std::vector<Candidate>> chunks(static_cast<std::size_t>((h + side - 1) / side));
      tbb::parallel_for(std::size_t(0), chunks.size(), [&](std::size_t band) {
        const int y0 = static_cast<int>(band) * side, y1 = std::min(h, y0 + side);
        std::vector<std::vector<Candidate>> rows(static_cast<std::size_t>(y1 - y0));
        std::vector<std::uint32_t> group;
        std::vector<std::vector<SegmentEstimate>> outs;
        for (int x0 = 0; x0 < w; x0 += side) {
          group.clear();
          for (int y = y0; y < y1; ++y)
            for (int x = x0; x < std::min(w, x0 + side); ++x)
              if (scene.covers(x, y)) group.push_back(static_cast<std::uint32_t>(y * w + x));
          if (group.empty()) continue;
          bounder.estimates(renderer, group, options.skip_homogeneous, est, outs);
          for (std::size_t i = 0; i < group.size(); ++i) {
            auto& row = rows[static_cast<std::size_t>(static_cast<int>(group[i] / static_cast<std::uint32_t>(w)) - y0)];
            for (const SegmentEstimate& e : outs[i]) row.push_back({group[i], e.key, e.error, e.cost});
          }
        }
        for (auto& row : rows) chunks[band].insert(chunks[band].end(), row.begin(), row.end());
      });
      // Buckets of an octave of error per sample: an order as good as a
      // sort for batches this size, in O(candidates) (at scale 4 there are
      // millions).
      constexpr int n_buckets = 48;
      // Candidates stay grouped by pixel, in pixel order (the walks made
      // them so); `order` lists them by bucket (a counting sort, stable).
      std::vector<Candidate> cand;
      {
        std::size_t total = 0;
        for (const auto& ch : chunks) total += ch.size();
        cand.reserve(total);
        for (const auto& ch : chunks) cand.insert(cand.end(), ch.begin(), ch.end());
        chunks = {};
      }
      std::vector<std::uint8_t> bucket_of(cand.size());
      std::vector<std::uint32_t> pixel_end(cand.size());  // the end of each candidate's pixel run
      std::array<std::size_t, n_buckets + 1> first{};
      double total_cost = 0.0;
      for (std::size_t i = 0; i < cand.size(); ++i) {
        int e = 0;
        std::frexp(double(cand[i].error) / cand[i].cost, &e);  // q in [2^(e-1), 2^e)
        const int b = std::clamp(-e, 0, n_buckets - 1);
        bucket_of[i] = static_cast<std::uint8_t>(b);
        ++first[static_cast<std::size_t>(b) + 1];
        total_cost += cand[i].cost;
      }
      std::vector<std::uint32_t> pixel_begin(cand.size());
      for (std::size_t i = cand.size(); i-- > 0;)
        pixel_end[i] = i + 1 < cand.size() && cand[i + 1].pixel == cand[i].pixel ? pixel_end[i + 1]
                                                                                   : static_cast<std::uint32_t>(i + 1);
      for (std::size_t i = 0; i < cand.size(); ++i)
        pixel_begin[i] = i > 0 && cand[i - 1].pixel == cand[i].pixel ? pixel_begin[i - 1] : static_cast<std::uint32_t>(i);
      for (int b = 0; b < n_buckets; ++b) first[static_cast<std::size_t>(b) + 1] += first[static_cast<std::size_t>(b)];
      std::vector<std::uint32_t> order(cand.size());
      {
        std::array<std::size_t, n_buckets + 1> at = first;
        for (std::size_t i = 0; i < cand.size(); ++i) order[at[bucket_of[i]]++] = static_cast<std::uint32_t>(i);
      }
      const Clock::duration e0 = Clock::now() - t0;
      work += e0;
      res.estimate_s += seconds(e0);
      const double batch_cost = total_cost / options.batches;
      std::vector<std::uint32_t> batch_cands;  // candidate indices
      std::vector<std::uint64_t> in_batch((cand.size() + 63) / 64, 0);
      std::vector<Renderer::SegmentRefinement> segs;
      std::vector<std::uint32_t> touched;
      double cost = 0.0;
      auto flush = [&]() {
        if (batch_cands.empty()) return false;
        t0 = Clock::now();
        // Candidates lie in pixel order, a pixel's in key order: their
        // indices in order give refine_segments its list in order, read
        // off a bitmap of the candidates (a sort of the batch's 200,000
        // indices took a core for 10 ms a batch at scale 4).
        std::size_t w_lo = in_batch.size(), w_hi = 0;  // the words the batch sets
        for (std::uint32_t k : batch_cands) {
          in_batch[k >> 6] |= std::uint64_t(1) << (k & 63);
          w_lo = std::min<std::size_t>(w_lo, k >> 6);
          w_hi = std::max<std::size_t>(w_hi, (k >> 6) + 1);
        }
        batch_cands.clear();
        for (std::size_t wd = w_lo; wd < w_hi; ++wd) {
          for (std::uint64_t word = in_batch[wd]; word; word &= word - 1)
            batch_cands.push_back(static_cast<std::uint32_t>(wd * 64 + static_cast<std::size_t>(std::countr_zero(word))));
          in_batch[wd] = 0;
        }
        segs.clear();
        touched.clear();
        for (std::uint32_t k : batch_cands) {
          const Candidate& c = cand[k];
          const std::uint32_t lo = c.key / f_max * f_max;
          // Candidates of one block of f_max keys (levels finer than the
          // coarsest) are one request.
          if (!segs.empty() && segs.back().pixel == c.pixel && segs.back().lo == lo) continue;
          segs.push_back({c.pixel, lo, lo + f_max});
          if (touched.empty() || touched.back() != c.pixel) touched.push_back(c.pixel);
        }
        const Clock::duration prep = Clock::now() - t0;
        t0 = Clock::now();
        renderer.refine_segments(segs, res.counters);
        const Clock::duration ref = Clock::now() - t0;
        work += prep + ref;
        res.estimate_s += seconds(prep);
        res.segments_estimated += segs.size();
        refined += touched.size();
        batch_cands.clear();
        cost = 0.0;
        return point(false);
      };
      // A pixel that comes up takes its candidates of the next bucket too
      // (an octave lower): a refinement of one pixel has a cost of its own
      // (its walk, its plane's pass), so fewer and larger ones (scale 1:
      // 45,000 pixel refinements instead of 60,000, the same samples to
      // each error level).
      constexpr int group = 1;
      std::vector<std::uint8_t> taken(cand.size(), 0);
      for (std::uint32_t i : order) {
        if (taken[i]) continue;
        const int b = bucket_of[i];
        for (std::size_t k = pixel_begin[i]; k < pixel_end[i]; ++k) {
          if (taken[k] || bucket_of[k] > b + group) continue;
          taken[k] = 1;
          batch_cands.push_back(static_cast<std::uint32_t>(k));
          cost += cand[k].cost;
        }
        if (cost >= batch_cost && flush()) return res;
      }
      if (flush()) return res;
      // The bounds for the rounds below (every pixel has changed), logged
      // from here on.
      t0 = Clock::now();
      bound(covered);
      count_homogeneous();
      bounds_logged = true;
      const Clock::duration b1 = Clock::now() - t0;
      work += b1;
      res.estimate_s += seconds(b1);
    }
    double tau = 0.0;
    for (std::uint32_t p : covered) tau = std::max(tau, fb[p].refinable);
    constexpr double tau_min = 1e-4;  // then every segment with e > 0 (the termination's order)
    bool first_round = true;
    while (tau > 0.0) {
      tau = tau < tau_min ? 0.0 : tau / 4.0;
      selected.clear();
      for (std::uint32_t p : covered)
        if (fb[p].largest > 0.0 && fb[p].refinable >= tau) selected.push_back(p);
      // The first round takes nearly every pixel (their bounds are alike,
      // about 1, and say little about which are wrong). It goes tile by
      // tile (16 x 16 pixels), the tiles in the order of their pixels'
      // mean error estimate (pixel_estimate), largest first, and a tile's
      // pixels in memory order, which keeps neighbouring rays' bricks in
      // cache. The image's error then falls early: at scale 1
      // half the first image's rmse after about 640,000 samples instead of
      // 850,000 (pixels in memory order). Later rounds are small and go in
      // memory order.
      if (first_round) {
        first_round = false;
        t0 = Clock::now();
        constexpr int tile = 16;
        const int tw = (w + tile - 1) / tile;
        const auto uw = static_cast<std::uint32_t>(w);
        const auto tile_of = [&](std::uint32_t p) { return static_cast<std::size_t>(p / uw / tile) * tw + p % uw / tile; };
        // One pixel in 4 x 4 speaks for its neighbours (the estimate only
        // ranks tiles; all of them cost 0.2 s at scale 4).
        std::vector<std::uint32_t> probes;
        for (std::uint32_t p : selected)
          if (p % uw % 4 == 0 && p / uw % 4 == 0) probes.push_back(p);
        std::vector<double> est(probes.size());
        tbb::parallel_for(tbb::blocked_range<std::size_t>(0, probes.size(), 64), [&](const tbb::blocked_range<std::size_t>& r) {
          std::vector<Renderer::Contribution> cs;
          for (std::size_t i = r.begin(); i < r.end(); ++i)
            est[i] = pixel_estimate(renderer, static_cast<int>(probes[i] % uw), static_cast<int>(probes[i] / uw), cs);
        });
        // The mean over a tile's probes, so that a part tile at the right or
        // bottom edge is not ranked low for its size.
        std::vector<double> tile_sum(static_cast<std::size_t>(tw) * ((h + tile - 1) / tile), 0.0);
        std::vector<std::uint32_t> tile_n(tile_sum.size(), 0);
        for (std::size_t i = 0; i < probes.size(); ++i) {
          tile_sum[tile_of(probes[i])] += est[i];
          ++tile_n[tile_of(probes[i])];
        }
        for (std::size_t t = 0; t < tile_sum.size(); ++t)
          if (tile_n[t]) tile_sum[t] /= tile_n[t];
        // Ties go in tile order; a tile's pixels keep memory order (stable).
        std::stable_sort(selected.begin(), selected.end(), [&](std::uint32_t l, std::uint32_t r) {
          const std::size_t a = tile_of(l), b = tile_of(r);
          if (a == b) return false;
          return tile_sum[a] > tile_sum[b] || (tile_sum[a] == tile_sum[b] && a < b);
        });
        const Clock::duration o = Clock::now() - t0;
        work += o;
        res.estimate_s += seconds(o);
      }
      if (take(selected, tau)) return res;
      if (tau == 0.0) break;
    }
    reached(0);
    res.stopped_by = "level 0";
    point(true);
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
