#include "engine/splat.h"

#include <algorithm>
#include <atomic>
#include <cmath>
#include <limits>
#include <stdexcept>
#include <string>

#include <glm/geometric.hpp>
#include <tbb/blocked_range.h>
#include <tbb/parallel_for.h>
#include <tbb/task_arena.h>

#include "datasets/memory_limit.h"

namespace vplane::engine {

namespace {

constexpr int table_size = 1024;
constexpr std::size_t max_levels = 17;  // Scene's limit
// Any descendant's centre lies inside its ancestor voxel (less than half a
// voxel from its centre on each axis), and its support is no larger than
// the ancestor's: a ray farther than radius + sqrt(3)/2 from an ancestor
// meets no descendant's footprint.
constexpr double descendant_reach = 0.8660254037844387;

std::string level_name(const Scene& s, int l) { return "level " + std::to_string(l) + " (" + s.level(l).name + ")"; }

}  // namespace

// One gather: the ray, the pixel it belongs to, and where the samples go.
struct Splatter::Walk {
  const SceneState* state;
  Ray ray;
  int bx, by;       // pixel, for the state's regions
  int pixel_level;  // the level the state starts this pixel at
  std::uint32_t from, hi;
  double log_t;
  bool terminate;
  bool stopped = false;  // terminated
  std::uint32_t next = 0;
  std::vector<Sample>* out;
  Counters* counters;
  // Per level, what every voxel of the walk shares: the ray's direction in
  // the level's voxel units, its squared length, and the footprint's
  // divisor (the ray's length through one voxel over the finest step and
  // the transfer function's unit distance).
  std::array<glm::dvec3, max_levels> e;
  std::array<double, max_levels> ee, per_voxel;
};

Splatter::Splatter(const Scene& scene, int base, const SplatOptions& o) : scene_(scene), base_(base), options_(o) {
  if (base < 0 || base >= scene.levels() || static_cast<std::size_t>(base) >= max_levels)
    throw std::invalid_argument("splatting: no such base level");
  if (o.zoom < 1 || o.zoom > 16) throw std::invalid_argument("splatting: zoom must be in 1..16");
  if (!(o.sigma > 0.05 && o.sigma < 8.0)) throw std::invalid_argument("splatting: sigma must be in (0.05, 8) voxels");
  if (!(o.radius >= 0.5 && o.radius <= 4.0 * o.sigma + 1e-9 && o.radius < 16.0))
    throw std::invalid_argument("splatting: the radius must be at least 0.5 voxels and at most 4 sigma");
  if (static_cast<std::int64_t>(scene.width()) * o.zoom > 65535 || static_cast<std::int64_t>(scene.height()) * o.zoom > 65535)
    throw std::invalid_argument("splatting: the zoomed image would pass 65535 pixels per side");

  // Slicing axis: ortho, the axis most along the view; perspective, of the
  // axes along which the eye is outside the box, the one most along the
  // view (every ray then crosses its slices in one order).
  const Camera& cam = scene.camera();
  const glm::dvec3 d = cam.direction(), box = cam.box();
  double best = -1.0;
  for (int a = 0; a < 3; ++a) {
    bool ok = true, asc = d[a] > 0.0;
    if (cam.kind() == CameraKind::perspective) {
      const double e = cam.origin()[a];
      ok = e < 0.0 || e > box[a];
      asc = e < 0.0;
    }
    if (ok && std::abs(d[a]) > best) best = std::abs(d[a]), axis_ = a, ascending_ = asc;
  }
  if (best < 0.0)
    throw std::invalid_argument("splatting: the eye is inside the volume's box; no slice order is front to back for every ray");

  // Levels 0 .. base, each a whole number of the finer level's voxels per
  // axis.
  for (int l = 0; l <= base; ++l) {
    auto lv = std::make_unique<Level>();
    const auto& v = *scene.level(l).volume;
    lv->dims = {v.dims().x, v.dims().y, v.dims().z};
    lv->h = v.spacing();
    if (l > 0) {
      const Level& f = *levels_.back();
      lv->children = 1;
      for (int a = 0; a < 3; ++a) {
        const double r = lv->h[a] / f.h[a];
        const auto ri = static_cast<std::int64_t>(std::llround(r));
        if (ri < 1 || std::abs(r - double(ri)) > 1e-6 * r || f.dims[a] > ri * lv->dims[a])
          throw std::invalid_argument("splatting: the voxels of " + level_name(scene, l) + " are not whole blocks of " +
                                      level_name(scene, l - 1) + "'s");
        lv->ratio[a] = ri;
        lv->children *= static_cast<std::uint64_t>(ri);
      }
      lv->subtree = 1 + lv->children * f.subtree;
    }
    levels_.push_back(std::move(lv));
  }
  const Level& B = *levels_.back();
  const double ids = double(B.dims[0]) * double(B.dims[1]) * double(B.dims[2]) * double(B.subtree);
  if (!(ids < double(INT32_MAX)))
    throw std::invalid_argument("splatting: " + std::to_string(static_cast<long long>(ids)) +
                                " voxel ids from the base level down pass 2^31 - 1");

  // Westover's footprint table: the line integral of the 3D Gaussian,
  // exp(-d^2 / 2 sigma^2) / (2 pi sigma^2), renormalised over the disc of
  // the support radius so that it integrates to 1.
  const double s2 = o.sigma * o.sigma, r2 = o.radius * o.radius;
  const double z = 2.0 * M_PI * s2 * -std::expm1(-r2 / (2.0 * s2));
  table_.resize(table_size + 1);
  for (int i = 0; i <= table_size; ++i) {
    const double q = r2 * i / table_size;
    table_[static_cast<std::size_t>(i)] = static_cast<float>(std::exp(-q / (2.0 * s2)) / z);
  }
}

const Splatter::Shaded* Splatter::shaded(int level) const {
  const Level& lv = *levels_[static_cast<std::size_t>(level)];
  std::call_once(lv.once, [&] {
    const auto& n = lv.dims;
    const std::size_t count = static_cast<std::size_t>(n[0] * n[1] * n[2]);
    datasets::check_allocation(double(count) * sizeof(Shaded), "splatting",
                               "the classified voxels of " + level_name(scene_, level));
    lv.shaded.reset(new Shaded[count]);
    const datasets::Volume& vol = *scene_.level(level).volume;
    // Every voxel is classified here (one transfer-function lookup at its
    // centre, what the slice boxes need); its shading waits for the first
    // footprint that needs it (Splatter::colour).
    tbb::this_task_arena::isolate([&] {
      tbb::parallel_for(tbb::blocked_range<std::int64_t>(0, n[2]), [&](const tbb::blocked_range<std::int64_t>& r) {
        for (std::int64_t z = r.begin(); z < r.end(); ++z)
          for (std::int64_t y = 0; y < n[1]; ++y)
            for (std::int64_t x = 0; x < n[0]; ++x) {
              Shaded& out = lv.shaded[static_cast<std::size_t>((z * n[1] + y) * n[0] + x)];
              const auto c = scene_.tf().lookup(vol.at(x, y, z));  // the value at its centre
              const bool visible = c.class_id >= 0 && c.opacity > 0.0f;
              out.opacity = visible ? c.opacity : 0.0f;
              out.class_id = visible ? static_cast<std::uint8_t>(c.class_id) : 0;
              out.state.store(0, std::memory_order_relaxed);
            }
      });
    });
    // Per base slice, the in-slice box (in base voxels) of the base
    // voxels with a visible voxel of this level inside.
    const int ax = axis_, bx = (ax + 1) % 3, cx = (ax + 2) % 3;
    std::array<std::int64_t, 3> up{1, 1, 1};  // this level's voxels per base voxel, per axis
    for (int l = level + 1; l <= base_; ++l)
      for (int k = 0; k < 3; ++k) up[k] *= levels_[static_cast<std::size_t>(l)]->ratio[k];
    const Level& B = *levels_.back();
    auto& boxes = lv.slice_box;
    boxes.assign(static_cast<std::size_t>(B.dims[ax]), {INT64_MAX, INT64_MIN, INT64_MAX, INT64_MIN});
    std::array<std::int64_t, 3> i{};
    for (i[2] = 0; i[2] < n[2]; ++i[2])
      for (i[1] = 0; i[1] < n[1]; ++i[1])
        for (i[0] = 0; i[0] < n[0]; ++i[0]) {
          if (!(lv.shaded[static_cast<std::size_t>((i[2] * n[1] + i[1]) * n[0] + i[0])].opacity > 0.0f)) continue;
          const std::int64_t ia = i[ax] / up[ax], ib = i[bx] / up[bx], ic = i[cx] / up[cx];
          auto& bb = boxes[static_cast<std::size_t>(ascending_ ? ia : B.dims[ax] - 1 - ia)];
          bb[0] = std::min(bb[0], ib), bb[1] = std::max(bb[1], ib);
          bb[2] = std::min(bb[2], ic), bb[3] = std::max(bb[3], ic);
        }
  });
  return lv.shaded.get();
}

glm::dvec3 Splatter::centre(int level, const std::array<std::int64_t, 3>& i) const {
  return (glm::dvec3(static_cast<double>(i[0]), static_cast<double>(i[1]), static_cast<double>(i[2])) + 0.5) *
         levels_[static_cast<std::size_t>(level)]->h;
}

glm::vec3 Splatter::colour(int level, const std::array<std::int64_t, 3>& i, Shaded& v) const {
  if (v.state.load(std::memory_order_acquire) == 1) return v.colour;
  // Shaded at its centre as a ray sample there is, lit along the view
  // (towards the eye for a perspective camera). A thread that loses the
  // race to store it uses its own copy (the same numbers).
  const Camera& cam = scene_.camera();
  const glm::dvec3 p = centre(level, i);
  const glm::dvec3 dir = cam.kind() == CameraKind::perspective ? glm::normalize(p - cam.origin()) : cam.direction();
  Sample s;
  const glm::vec3 c = scene_.classify(level, p, dir, s) ? s.colour : glm::vec3(0.0f);
  std::uint8_t expected = 0;
  if (v.state.compare_exchange_strong(expected, 2, std::memory_order_acq_rel)) {
    v.colour = c;
    v.state.store(1, std::memory_order_release);
  }
  return c;
}

void Splatter::prepare(const SceneState& state) const {
  for (int l = 0; l <= base_; ++l) {
    bool used = l == base_;
    for (const Refinement& r : state.refinements) used = used || r.level == l;
    for (std::uint8_t p : state.pixel_levels) used = used || p == l;
    if (used) shaded(l);
  }
}

void Splatter::prepare(int level) const {
  if (level >= 0 && level <= base_) shaded(level);
}

Ray Splatter::ray(int x, int y) const {
  const double z = options_.zoom;
  return scene_.camera().ray_at((x + 0.5) / z, (y + 0.5) / z);
}

double Splatter::footprint(double d2) const {
  const double r2 = options_.radius * options_.radius;
  if (!(d2 < r2)) return 0.0;
  const double u = std::max(d2, 0.0) / r2 * table_size;
  const auto i = static_cast<std::size_t>(u);
  const double f = u - double(i);
  return table_[i] + f * (table_[i + 1] - table_[i]);
}

double Splatter::distance2(const Walk& w, int level, const std::array<std::int64_t, 3>& i) const {
  // In the voxel's own units (the level's voxel size per axis), the ray is
  // u0 + t e; the squared distance from the centre is that of the closest
  // point.
  const auto l = static_cast<std::size_t>(level);
  const glm::dvec3 u0 = (w.ray.origin - centre(level, i)) / levels_[l]->h;
  const glm::dvec3& e = w.e[l];
  const double t = -glm::dot(u0, e) / w.ee[l];
  const glm::dvec3 p = u0 + t * e;
  return glm::dot(p, p);
}

std::uint32_t Splatter::key(const Ray& ray, const Voxel& v) const {
  const glm::dvec3 c = centre(v.level, v.index);
  const double k = std::floor(glm::dot(c - ray.origin, ray.dir) / scene_.step_world());
  return k <= 0.0 ? 0u : k >= double(INT32_MAX) ? static_cast<std::uint32_t>(INT32_MAX) : static_cast<std::uint32_t>(k);
}

Splatter::Voxel Splatter::decode(std::uint32_t id) const {
  const Level& B = *levels_.back();
  const int a = axis_, b = (a + 1) % 3, c = (a + 2) % 3;
  Voxel v;
  v.id = id;
  v.level = base_;
  std::uint64_t rank = id / B.subtree, off = id % B.subtree;
  const std::uint64_t slice = static_cast<std::uint64_t>(B.dims[b] * B.dims[c]);
  const auto s = static_cast<std::int64_t>(rank / slice);
  const std::uint64_t in = rank % slice;
  v.index[a] = ascending_ ? s : B.dims[a] - 1 - s;
  v.index[c] = static_cast<std::int64_t>(in / static_cast<std::uint64_t>(B.dims[b]));
  v.index[b] = static_cast<std::int64_t>(in % static_cast<std::uint64_t>(B.dims[b]));
  std::uint32_t start = id - static_cast<std::uint32_t>(off);
  while (off > 0) {
    const Level& p = *levels_[static_cast<std::size_t>(v.level)];
    const Level& f = *levels_[static_cast<std::size_t>(v.level - 1)];
    --off;
    const std::uint64_t digit = off / f.subtree;
    start += 1 + static_cast<std::uint32_t>(digit * f.subtree);
    off %= f.subtree;
    const auto& r = p.ratio;
    const auto lb = static_cast<std::int64_t>(digit % static_cast<std::uint64_t>(r[b]));
    const auto lc = static_cast<std::int64_t>(digit / static_cast<std::uint64_t>(r[b]) % static_cast<std::uint64_t>(r[c]));
    const auto la = static_cast<std::int64_t>(digit / static_cast<std::uint64_t>(r[b] * r[c]));
    v.index[a] = v.index[a] * r[a] + (ascending_ ? la : r[a] - 1 - la);
    v.index[b] = v.index[b] * r[b] + lb;
    v.index[c] = v.index[c] * r[c] + lc;
    --v.level;
  }
  v.id = start;
  v.span = static_cast<std::uint32_t>(levels_[static_cast<std::size_t>(v.level)]->subtree);
  return v;
}

RayEnd Splatter::gather(const SceneState& state, int x, int y, std::uint32_t from, std::uint32_t hi, double log_t,
                        bool terminate, std::vector<Sample>& out, Counters& counters) const {
  Walk w;
  w.state = &state;
  w.ray = ray(x, y);
  w.bx = x / options_.zoom;
  w.by = y / options_.zoom;
  w.pixel_level = scene_.pixel_level(state, w.bx, w.by);
  w.from = from;
  w.hi = hi;
  w.log_t = log_t;
  w.terminate = terminate;
  w.out = &out;
  w.counters = &counters;
  for (std::size_t l = 0; l < levels_.size(); ++l) {
    w.e[l] = w.ray.dir / levels_[l]->h;
    w.ee[l] = glm::dot(w.e[l], w.e[l]);
    w.per_voxel[l] = glm::length(w.e[l]) * scene_.camera().voxel() * scene_.tf().unit_distance();
  }
  // The levels this pixel can sample: their slice boxes bound the walk.
  bool refined = scene_.factor(w.pixel_level) < scene_.factor(base_);
  std::uint32_t used = 1u << base_ | 1u << w.pixel_level;
  for (const Refinement& r : state.refinements)
    if (r.region.contains(w.bx, w.by, scene_.width()) && r.level <= base_) refined = true, used |= 1u << r.level;
  for (int l = 0; l <= base_; ++l)
    if (used >> l & 1) shaded(l);

  const Level& B = *levels_.back();
  const int a = axis_, b = (a + 1) % 3, c = (a + 2) % 3;
  const Ray& ray = w.ray;
  const glm::dvec3 e = ray.dir / B.h;
  const double e_a = std::abs(e[a]) / glm::length(e);
  const std::uint64_t slice_ids = static_cast<std::uint64_t>(B.dims[b] * B.dims[c]) * B.subtree;
  if (e_a < 1e-9) return {hi, false};  // the ray runs along the slices
  // In-slice candidates: the ray's distance from a voxel is at least the
  // in-slice offset times |e_a| (both in voxel units).
  const double reach = options_.radius + (refined && base_ > 0 ? descendant_reach : 0.0);
  const double half = reach / e_a;
  for (std::int64_t s = static_cast<std::int64_t>(from / slice_ids); s < B.dims[a]; ++s) {
    const std::uint64_t first = static_cast<std::uint64_t>(s) * slice_ids;
    if (first >= hi) break;
    std::array<std::int64_t, 3> i{};
    i[a] = ascending_ ? s : B.dims[a] - 1 - s;
    const double t = ((double(i[a]) + 0.5) * B.h[a] - ray.origin[a]) / ray.dir[a];
    if (!(t >= 0.0)) continue;
    const glm::dvec3 q = ray.origin + ray.dir * t;
    const double ub = q[b] / B.h[b] - 0.5, uc = q[c] / B.h[c] - 0.5;
    std::int64_t b0 = std::max<std::int64_t>(0, static_cast<std::int64_t>(std::ceil(ub - half)));
    std::int64_t b1 = std::min<std::int64_t>(B.dims[b] - 1, static_cast<std::int64_t>(std::floor(ub + half)));
    std::int64_t c0 = std::max<std::int64_t>(0, static_cast<std::int64_t>(std::ceil(uc - half)));
    std::int64_t c1 = std::min<std::int64_t>(B.dims[c] - 1, static_cast<std::int64_t>(std::floor(uc + half)));
    std::array<std::int64_t, 4> box{INT64_MAX, INT64_MIN, INT64_MAX, INT64_MIN};
    for (int l = 0; l <= base_; ++l)
      if (used >> l & 1) {
        const auto& bb = levels_[static_cast<std::size_t>(l)]->slice_box[static_cast<std::size_t>(s)];
        box = {std::min(box[0], bb[0]), std::max(box[1], bb[1]), std::min(box[2], bb[2]), std::max(box[3], bb[3])};
      }
    b0 = std::max(b0, box[0]), b1 = std::min(b1, box[1]), c0 = std::max(c0, box[2]), c1 = std::min(c1, box[3]);
    if (b0 > b1 || c0 > c1) {
      ++counters.skipped;
      continue;
    }
    for (i[c] = c0; i[c] <= c1; ++i[c])
      for (i[b] = b0; i[b] <= b1; ++i[b]) {
        const std::uint64_t id = first + static_cast<std::uint64_t>(i[c] * B.dims[b] + i[b]) * B.subtree;
        if (id + B.subtree <= from) continue;
        if (id >= hi) return {hi, false};
        visit(w, base_, i, static_cast<std::uint32_t>(id), 0, false);
        if (w.stopped) {
          ++counters.terminated;
          return {w.next, true};
        }
      }
  }
  return {hi, false};
}

void Splatter::visit(Walk& w, int level, const std::array<std::int64_t, 3>& index, std::uint32_t id,
                     std::size_t refinement, bool pixel_level_done) const {
  if (w.stopped || id >= w.hi) return;
  const std::uint32_t span = static_cast<std::uint32_t>(levels_[static_cast<std::size_t>(level)]->subtree);
  if (id + span <= w.from) return;
  const double d2 = distance2(w, level, index);
  const double reach = options_.radius + (level > 0 ? descendant_reach : 0.0);
  if (d2 >= reach * reach) return;
  // The pixel's own level first, then the refinements in order (as
  // Scene::segment does for a ray's segments).
  if (!pixel_level_done && scene_.factor(w.pixel_level) < scene_.factor(level)) {
    expand(w, level, index, id, w.pixel_level, 0, true);
    return;
  }
  const auto& refs = w.state->refinements;
  for (std::size_t j = refinement; j < refs.size(); ++j) {
    const Refinement& r = refs[j];
    if (scene_.factor(r.level) >= scene_.factor(level) || !r.region.contains(w.bx, w.by, scene_.width())) continue;
    Voxel v;
    v.level = level;
    v.index = index;
    const std::uint32_t k = key(w.ray, v);
    if (k < r.key_lo || k >= r.key_hi) continue;
    expand(w, level, index, id, r.level, j + 1, true);
    return;
  }
  if (id < w.from) return;
  leaf(w, level, index, id, d2);
}

void Splatter::expand(Walk& w, int level, const std::array<std::int64_t, 3>& index, std::uint32_t id, int to,
                      std::size_t refinement, bool pixel_level_done) const {
  const Level& p = *levels_[static_cast<std::size_t>(level)];
  const Level& f = *levels_[static_cast<std::size_t>(level - 1)];
  const int a = axis_, b = (a + 1) % 3, c = (a + 2) % 3;
  const auto& r = p.ratio;
  std::uint64_t digit = 0;
  std::array<std::int64_t, 3> k{};
  for (std::int64_t la = 0; la < r[a]; ++la)
    for (std::int64_t lc = 0; lc < r[c]; ++lc)
      for (std::int64_t lb = 0; lb < r[b]; ++lb, ++digit) {
        k[a] = index[a] * r[a] + (ascending_ ? la : r[a] - 1 - la);
        k[b] = index[b] * r[b] + lb;
        k[c] = index[c] * r[c] + lc;
        if (k[a] >= f.dims[a] || k[b] >= f.dims[b] || k[c] >= f.dims[c]) continue;
        const auto cid = static_cast<std::uint32_t>(id + 1 + digit * f.subtree);
        if (level - 1 > to) {
          const double reach = options_.radius + descendant_reach;
          if (cid + f.subtree > w.from && distance2(w, level - 1, k) < reach * reach)
            expand(w, level - 1, k, cid, to, refinement, pixel_level_done);
        } else {
          visit(w, level - 1, k, cid, refinement, pixel_level_done);
        }
        if (w.stopped) return;
      }
}

void Splatter::leaf(Walk& w, int level, const std::array<std::int64_t, 3>& i, std::uint32_t id, double d2) const {
  const double k2 = footprint(d2);
  if (!(k2 > 0.0)) return;
  const Level& lv = *levels_[static_cast<std::size_t>(level)];
  Shaded& v = lv.shaded[static_cast<std::size_t>((i[2] * lv.dims[1] + i[1]) * lv.dims[0] + i[0])];
  ++w.counters->samples;
  if (!(v.opacity > 0.0f)) return;
  // Footprint times the ray's length through one voxel, in finest steps
  // over the transfer function's unit distance.
  const double weight = k2 / w.per_voxel[static_cast<std::size_t>(level)];
  Sample s;
  s.colour = colour(level, i, v);
  s.class_id = v.class_id;
  s.id = id;
  Voxel vx;
  vx.level = level;
  vx.index = i;
  s.opacity = scene_.edited_opacity(*w.state, w.bx, w.by, v.class_id, key(w.ray, vx),
                                    -std::expm1(weight * std::log1p(-double(v.opacity))));
  if (!(s.opacity > 0.0)) return;
  w.out->push_back(s);
  ++w.counters->composited;
  w.log_t += std::log1p(-s.opacity);
  if (w.terminate && w.log_t < scene_.stop_log_t()) {
    w.stopped = true;
    w.next = id + 1;
  }
}

std::pair<std::uint32_t, std::uint32_t> Splatter::id_range(const Ray& ray, std::uint32_t key_lo,
                                                           std::uint32_t key_hi) const {
  const Level& B = *levels_.back();
  const int a = axis_, b = (a + 1) % 3, c = (a + 2) % 3;
  const std::uint64_t slice_ids = static_cast<std::uint64_t>(B.dims[b] * B.dims[c]) * B.subtree;
  const glm::dvec3 e = ray.dir / B.h;
  const double e_a = std::abs(e[a]) / glm::length(e);
  if (e_a < 1e-9 || key_lo >= key_hi) return {0, 0};
  // A voxel the walk of slice s meets lies within `half` base voxels of
  // the ray's crossing on both in-slice axes, so its depth is within D of
  // the crossing's; a descendant's centre is within its ancestor voxel.
  const double half = (options_.radius + descendant_reach) / e_a;
  const double D = std::sqrt(2.0) * half * std::max(B.h[b], B.h[c]) + glm::length(B.h) + scene_.step_world();
  const double lo = double(key_lo) * scene_.step_world(), hi = double(key_hi) * scene_.step_world();
  std::int64_t s0 = -1, s1 = 0;
  for (std::int64_t s = 0; s < B.dims[a]; ++s) {
    const std::int64_t i = ascending_ ? s : B.dims[a] - 1 - s;
    const double t = ((double(i) + 0.5) * B.h[a] - ray.origin[a]) / ray.dir[a];
    if (t + D >= lo && t - D < hi) {
      if (s0 < 0) s0 = s;
      s1 = s + 1;
    }
  }
  if (s0 < 0) return {0, 0};
  const auto clamp = [](std::uint64_t v) { return static_cast<std::uint32_t>(std::min<std::uint64_t>(v, UINT32_MAX)); };
  return {clamp(static_cast<std::uint64_t>(s0) * slice_ids), clamp(static_cast<std::uint64_t>(s1) * slice_ids)};
}

std::size_t Splatter::bytes() const {
  std::size_t n = table_.capacity() * sizeof(float);
  for (const auto& l : levels_)
    n += (l->shaded ? static_cast<std::size_t>(l->dims[0] * l->dims[1] * l->dims[2]) * sizeof(Shaded) : 0) +
         l->slice_box.capacity() * sizeof(std::array<std::int64_t, 4>);
  return n;
}

}  // namespace vplane::engine
