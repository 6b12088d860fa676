#include "engine/scene.h"
#include "engine/tool_math.h"

#include <algorithm>
#include <array>
#include <bit>
#include <cmath>
#include <limits>
#include <new>
#include <stdexcept>
#include <type_traits>

#include <glm/common.hpp>
#include <glm/geometric.hpp>
#include <tbb/blocked_range.h>
#include <tbb/parallel_for.h>

#include "engine/compositor.h"

namespace vplane::engine {

Counters& Counters::operator+=(const Counters& o) {
  samples += o.samples;
  composited += o.composited;
  skipped += o.skipped;
  terminated += o.terminated;
  continued += o.continued;
  pixels += o.pixels;
  cells_written += o.cells_written;
  nodes_visited += o.nodes_visited;
  return *this;
}

namespace {

// j down to a multiple of f (a mask for a power of two: the factors
// usually are, and a division per walk showed in the refinements' profile).
std::uint32_t align_down(std::uint32_t j, int f) {
  const auto u = static_cast<std::uint32_t>(f);
  return (u & (u - 1)) == 0 ? j & ~(u - 1) : j - j % u;
}

// std::floor and std::ceil, the same values (but for the sign of a zero),
// inline for |x| < 2^52: without SSE4.1 the library's are calls, three of
// them at the start of every walk.
inline double floor_of(double x) {
  if (!(std::abs(x) < 0x1p52)) return std::floor(x);
  const auto t = static_cast<double>(static_cast<std::int64_t>(x));
  return t > x ? t - 1.0 : t;
}
inline double ceil_of(double x) {
  if (!(std::abs(x) < 0x1p52)) return std::ceil(x);
  const auto t = static_cast<double>(static_cast<std::int64_t>(x));
  return t < x ? t + 1.0 : t;
}

}  // namespace

Scene::Scene(Camera camera, std::vector<LevelSpec> specs, datasets::TransferFunction tf, SceneOptions options)
    : camera_(std::move(camera)), tf_(std::move(tf)), options_(options) {
  if (specs.empty() || !specs[0].volume) throw std::invalid_argument("scene: no volume");
  if (specs[0].factor != 1) throw std::invalid_argument("scene: level 0 must have factor 1");
  if (!(options_.step > 0.0) || !std::isfinite(options_.step))
    throw std::invalid_argument("scene: the sample step must be positive");
  if (!(options_.termination >= 0.0 && options_.termination < 1.0))
    throw std::invalid_argument("scene: the termination threshold must be in [0, 1)");
  if (options_.brick < 0 || options_.brick > 1024) throw std::invalid_argument("scene: brick size must be in [0, 1024]");
  for (const LevelSpec& s : specs)
    if (s.leaf < 0 || s.leaf > 1024) throw std::invalid_argument("scene: a level's leaf size must be in [0, 1024]");
  step_world_ = options_.step * camera_.voxel();
  if (const float n = options_.shading.shininess; n >= 0.0f && n <= 64.0f && n == std::floor(n))
    specular_n_ = static_cast<int>(n);
  stop_ = options_.termination > 0.0 ? std::log(options_.termination) : -std::numeric_limits<double>::infinity();
  const auto& d0 = specs[0].volume->dims();
  const glm::dvec3 box0 = glm::dvec3(double(d0.x), double(d0.y), double(d0.z)) * specs[0].volume->spacing();
  for (std::size_t l = 0; l < specs.size(); ++l) {
    const LevelSpec& s = specs[l];
    if (!s.volume || s.volume->empty()) throw std::invalid_argument("scene: a level has no volume");
    if (l > 0 && (s.factor <= specs[l - 1].factor || s.factor % specs[l - 1].factor != 0))
      throw std::invalid_argument("scene: each level's factor must be a multiple of the one before");
    const auto& d = s.volume->dims();
    const glm::dvec3 sp = s.volume->spacing();
    const glm::dvec3 box = glm::dvec3(double(d.x), double(d.y), double(d.z)) * sp;
    for (int a = 0; a < 3; ++a)
      if (std::abs(box[a] - box0[a]) > sp[a] + 1e-9)
        throw std::invalid_argument("scene: the levels do not cover the same box");
    Level lv;
    lv.spec = s;
    lv.volume = s.volume.get();
    lv.spacing = sp;
    lv.inv_spacing = 1.0 / sp;
    // The transfer function's unit distance is in voxels, as the step is.
    lv.opacity_ratio = options_.step * s.factor / tf_.unit_distance();
    levels_.push_back(std::move(lv));
  }
  const double max_key = camera_.max_depth() / step_world_ + 2.0 * specs.back().factor;
  if (!(max_key < double(INT32_MAX)))
    throw std::invalid_argument("scene: the sample step is too small: depth keys would pass 2^31 - 1");
  key_limit_ = static_cast<std::uint32_t>(max_key);
  {
    // A ray's keys inside the box span at most its diagonal, plus a
    // segment at each end for the alignment.
    const double segs = (glm::length(box0) / step_world_ + 2.0 * specs.back().factor) / specs.back().factor + 2.0;
    segment_words_ = static_cast<int>(std::min(std::ceil(segs / 64.0), double(1 << 20)));
  }

  if (levels_.size() > max_levels) throw std::invalid_argument("scene: at most 17 levels of detail");
  for (std::size_t l = 0; l < levels_.size(); ++l) {
    factors_[l] = static_cast<std::uint32_t>(levels_[l].spec.factor);
    factor_pow2_[l] = std::has_single_bit(factors_[l]);
  }
  // The octree of each level: a leaf is transparent if the transfer
  // function is transparent over the values its samples can read.
  if (options_.brick > 0)
    for (Level& lv : levels_) {
      lv.tree = std::make_shared<octree::Octree>(lv.spec.volume, tf_, lv.spec.leaf > 0 ? lv.spec.leaf : options_.brick);
      build_bricks(lv);
    }
}

int Scene::main_axis() const {
  // The axis the central pixel's ray runs along the most (z for ortho-z).
  const glm::dvec3 d = glm::abs(camera_.ray(width() / 2, height() / 2).dir);
  return d.z >= d.x && d.z >= d.y ? 2 : d.y >= d.x ? 1 : 0;
}

void Scene::build_bricks(Level& lv) {
  const auto& d = lv.volume->dims();
  lv.u_hi[0] = double(d.x - 2);
  lv.u_hi[1] = double(d.y - 2);
  lv.u_hi[2] = double(d.z - 2);
  lv.bricks.reset();
  if (lv.tree && options_.shading.enabled && options_.gradient_bricks && d.x >= 3 && d.y >= 3 && d.z >= 3)
    lv.bricks = std::make_shared<const GradientBricks>(*lv.volume, *lv.tree, main_axis());
}

std::size_t Scene::brick_bytes() const {
  std::size_t n = 0;
  for (const Level& lv : levels_)
    if (lv.bricks) n += lv.bricks->bytes();
  return n;
}

double Scene::brick_seconds() const {
  double t = 0.0;
  for (const Level& lv : levels_)
    if (lv.bricks) t += lv.bricks->build_seconds();
  return t;
}

bool Scene::brick_gradient(int level, const glm::dvec3& p, glm::dvec3& g) const {
  float vg[4];
  if (!brick_sample(levels_.at(static_cast<std::size_t>(level)), p, vg, nullptr)) return false;
  g = glm::dvec3(vg[1], vg[2], vg[3]);
  return true;
}

double Scene::transparent_bricks(int level) const {
  const Level& lv = levels_.at(static_cast<std::size_t>(level));
  if (!lv.tree) return 0.0;
  const auto& d = lv.tree->nodes(0);
  std::size_t n = 0;
  for (std::int64_t z = 0; z < d.z; ++z)
    for (std::int64_t y = 0; y < d.y; ++y)
      for (std::int64_t x = 0; x < d.x; ++x) n += lv.tree->transparent({0, x, y, z});
  return double(n) / double(d.count());
}

void Scene::set_transfer_function(datasets::TransferFunction tf) {
  tf_ = std::move(tf);
  for (Level& lv : levels_) {
    lv.opacity_ratio = options_.step * lv.spec.factor / tf_.unit_distance();
    if (lv.tree) lv.tree->set_transfer_function(tf_);
    build_bricks(lv);  // the visible leaves have changed
  }
}

bool Scene::may_select(int x, int y, const std::bitset<256>& classes, std::uint32_t key_lo,
                       std::uint32_t key_hi) const {
  if (classes.none()) return true;
  const Ray ray = camera_.ray(x, y);
  if (!ray.hits()) return false;
  std::vector<int> list;
  for (int c = 0; c < tf_.class_count(); ++c)
    if (classes.test(static_cast<std::size_t>(c))) list.push_back(c);
  if (list.empty()) return false;  // no class of the function: nothing selected
  // Sample positions of keys in [key_lo, key_hi) at any level lie in
  // [key_lo S, key_hi S) (a coarse sample's key is the start of its span).
  const double lo = std::max(ray.t0, double(key_lo) * step_world_);
  const double hi = std::min(ray.t1, double(key_hi) * step_world_ + double(factor(levels() - 1)) * step_world_);
  if (!(lo < hi)) return false;
  for (const Level& lv : levels_) {
    if (!lv.tree) return true;
    octree::Octree::RayCursor cur(*lv.tree, ray.origin, ray.dir, &list);
    if (cur.next(lo).a < hi) return true;
  }
  return false;
}

double Scene::edited_opacity(const SceneState& state, int x, int y, std::uint8_t class_id, std::uint32_t key,
                             double o) const {
  // Opacities are float-valued at every stage, as the structures store
  // them, so every renderer composites the very same numbers.
  o = static_cast<float>(sanitize_opacity(o));
  for (const OpacityEdit& e : state.edits)
    if (e.selects(x, y, width(), class_id, key)) o = e.apply(o);
  return o;
}

std::uint32_t Scene::first_key(int x, int y) const {
  const Ray ray = camera_.ray(x, y);
  if (!ray.hits()) return 0;
  const double first = std::max(0.0, std::floor(ray.t0 / step_world_));
  return align_down(static_cast<std::uint32_t>(first), factor(levels() - 1));
}

Scene::Segment Scene::segment(const SceneState& state, int x, int y, std::uint32_t j) const {
  if (fine_at(state, x, y, j)) return {j, 0};
  int l = pixel_level(state, x, y);
  std::uint32_t key = align(j, l);
  for (const Refinement& r : state.refinements)
    if (factors_[static_cast<std::size_t>(r.level)] < factors_[static_cast<std::size_t>(l)] && key >= r.key_lo &&
        key < r.key_hi && r.region.contains(x, y, width())) {
      l = r.level;
      key = align(j, l);
    }
  return {key, l};
}

int Scene::level_at(std::span<const Refinement* const> mine, int own, std::uint32_t j) const {
  int l = own;
  std::uint32_t key = align(j, l);
  for (const Refinement* r : mine)
    if (factors_[static_cast<std::size_t>(r->level)] < factors_[static_cast<std::size_t>(l)] && key >= r->key_lo &&
        key < r->key_hi) {
      l = r->level;
      key = align(j, l);
    }
  return l;
}

float Scene::value(const Level& lv, const glm::dvec3& p) const {
  const auto& d = lv.volume->dims();
  const glm::dvec3 u = p * lv.inv_spacing - 0.5;
  std::int64_t i[3], n[3] = {d.x, d.y, d.z};
  float f[3];
  for (int a = 0; a < 3; ++a) {
    const double c = std::clamp(u[a], 0.0, double(n[a] - 1));
    i[a] = std::min<std::int64_t>(static_cast<std::int64_t>(c), std::max<std::int64_t>(n[a] - 2, 0));
    f[a] = static_cast<float>(c - double(i[a]));
  }
  const std::int64_t i1 = std::min(i[0] + 1, n[0] - 1), j1 = std::min(i[1] + 1, n[1] - 1),
                     k1 = std::min(i[2] + 1, n[2] - 1);
  const auto& v = *lv.volume;
  auto lerp = [](float a, float b, float t) { return t == 0.0f ? a : a + t * (b - a); };
  const float c00 = lerp(v.at(i[0], i[1], i[2]), v.at(i1, i[1], i[2]), f[0]);
  const float c10 = lerp(v.at(i[0], j1, i[2]), v.at(i1, j1, i[2]), f[0]);
  const float c01 = lerp(v.at(i[0], i[1], k1), v.at(i1, i[1], k1), f[0]);
  const float c11 = lerp(v.at(i[0], j1, k1), v.at(i1, j1, k1), f[0]);
  return lerp(lerp(c00, c10, f[1]), lerp(c01, c11, f[1]), f[2]);
}

namespace {

using f4 = float __attribute__((vector_size(16)));

inline f4 load4(const float* p) {
  f4 v;
  __builtin_memcpy(&v, p, sizeof v);
  return v;
}

// a + t (b - a), as value() interpolates (t = 0 gives a exactly: every
// voxel in a brick is finite).
inline f4 lerp4(f4 a, f4 b, float t) { return a + t * (b - a); }

// x^n: by squaring for a whole n up to 64 (the usual shininess; whole is
// n as a whole number, found once per scene, else -1), else powf.
inline float specular_power(float x, float n, int whole) {
  if (whole >= 0) {
    auto k = static_cast<unsigned>(whole);
    float r = 1.0f, b = x;
    while (k) {
      if (k & 1u) r *= b;
      b *= b;
      k >>= 1u;
    }
    return r;
  }
  return std::pow(x, n);
}

}  // namespace

// Inlined into sample(): as a call its result went through memory, and the
// reload waited on the store (about 6 % of a render, perf annotate).
[[gnu::always_inline]] inline bool Scene::brick_sample(const Level& lv, const glm::dvec3& p, float vg[4],
                                                     BrickRun* run) const {
  if (!lv.bricks) return false;
  const glm::dvec3 u = p * lv.inv_spacing - 0.5;
  // Outside the bounds (or NaN) the slow path; a run inside them tested
  // its ends.
  if (!(run && run->inside) && !in_brick_bounds(lv, u)) return false;
  const GradientBricks& b = *lv.bricks;
  const std::int64_t ix = static_cast<std::int64_t>(u.x), iy = static_cast<std::int64_t>(u.y),
                     iz = static_cast<std::int64_t>(u.z);
  const int L = b.leaf();
  std::int64_t bx, by, bz, lx, ly, lz;
  if (const int s = b.leaf_shift(); s >= 0) {
    bx = ix >> s, by = iy >> s, bz = iz >> s;
    lx = ix & (L - 1), ly = iy & (L - 1), lz = iz & (L - 1);
  } else {
    bx = ix / L, by = iy / L, bz = iz / L;
    lx = ix - bx * L, ly = iy - by * L, lz = iz - bz * L;
  }
  const float* base;
  if (run) {
    // A run looks a brick up once for the samples in it (about 8 in a row).
    if (bx != run->bx || by != run->by || bz != run->bz) {
      run->base = b.brick(bx, by, bz);
      run->bx = bx, run->by = by, run->bz = bz;
    }
    base = run->base;
  } else {
    base = b.brick(bx, by, bz);
  }
  if (!base) return false;
  const std::int64_t sx = b.stride(0), sy = b.stride(1), sz = b.stride(2);
  const float* c = base + lx * sx + ly * sy + lz * sz;
  const float fx = static_cast<float>(u.x - double(ix)), fy = static_cast<float>(u.y - double(iy)),
              fz = static_cast<float>(u.z - double(iz));
  // An axis whose fraction is 0 (a sample on a voxel's plane: every
  // sample of the paper's ortho-z rays at a whole step) takes the near
  // corners as they are, which is what the lerp would give (t = 0), and
  // skips the loads of the far ones. Along one ray the tests go the same way
  // sample after sample.
  auto row = [&](const float* q) {
    const f4 a = load4(q);
    return fx != 0.0f ? lerp4(a, load4(q + sx), fx) : a;
  };
  auto plane = [&](const float* q) { return fy != 0.0f ? lerp4(row(q), row(q + sy), fy) : row(q); };
  const f4 r = fz != 0.0f ? lerp4(plane(c), plane(c + sz), fz) : plane(c);
  __builtin_memcpy(vg, &r, sizeof r);
  return true;
}

glm::dvec3 Scene::gradient(const Level& lv, const glm::dvec3& p) const {
  const glm::dvec3& h = lv.spacing;
  return {(value(lv, p + glm::dvec3(h.x, 0, 0)) - value(lv, p - glm::dvec3(h.x, 0, 0))) / (2.0 * h.x),
          (value(lv, p + glm::dvec3(0, h.y, 0)) - value(lv, p - glm::dvec3(0, h.y, 0))) / (2.0 * h.y),
          (value(lv, p + glm::dvec3(0, 0, h.z)) - value(lv, p - glm::dvec3(0, 0, h.z))) / (2.0 * h.z)};
}

bool Scene::classify(int level, const glm::dvec3& p, const glm::dvec3& dir, Sample& s) const {
  return sample(levels_.at(static_cast<std::size_t>(level)), p, dir, s, 0.0);
}

bool Scene::sample(const Level& lv, const glm::dvec3& p, const glm::dvec3& dir, Sample& s, double ratio) const {
  return sample_at(lv, p, dir, s, ratio, nullptr);
}

[[gnu::always_inline]] inline bool Scene::sample_at(const Level& lv, const glm::dvec3& p, const glm::dvec3& dir,
                                                  Sample& s, double ratio, BrickRun* run) const {
  float vg[4];
  if (brick_sample(lv, p, vg, run))
    return shade(vg[0], [&] { return glm::dvec3(vg[1], vg[2], vg[3]); }, dir, s, ratio);
  return shade(value(lv, p), [&] { return gradient(lv, p); }, dir, s, ratio);
}

template <class Gradient>
[[gnu::always_inline]] inline bool Scene::shade(float v, Gradient&& gradient_at, const glm::dvec3& dir, Sample& s,
                                              double ratio) const {
  const auto c = tf_.lookup(v);
  if (c.class_id < 0 || !(c.opacity > 0.0f)) return false;
  s.opacity = ratio > 0.0 ? correct_opacity(c.opacity, ratio) : double(c.opacity);
  s.class_id = static_cast<std::uint8_t>(c.class_id);
  glm::vec3 col = c.colour;
  const ShadingOptions& sh = options_.shading;
  if (sh.enabled) {
    const glm::dvec3 g = gradient_at();
    const double len = glm::length(g);
    // Blinn-Phong with a headlight: light, view and half vector all lie
    // along the ray, two-sided.
    if (len > 1e-6 && std::isfinite(len)) {
      const float ndl = static_cast<float>(std::min(1.0, std::abs(glm::dot(g, dir)) / len));
      col = col * (sh.ambient + sh.diffuse * ndl) + glm::vec3(sh.specular * specular_power(ndl, sh.shininess, specular_n_));
    } else {
      col = col * (sh.ambient + sh.diffuse);
    }
    col = glm::clamp(col, glm::vec3(0.0f), glm::vec3(1.0f));
  }
  s.colour = col;
  return true;
}

namespace {

// An edit as a walk tests it at every sample: OpacityEdit::selects_sample
// with the classes as words.
struct EditTest {
  const OpacityEdit* edit;
  ClassWords classes;
  explicit EditTest(const OpacityEdit& e) : edit(&e), classes(e.classes) {}
  bool selects(std::uint8_t class_id, std::uint32_t key) const {
    return key >= edit->key_lo && key < edit->key_hi && classes.takes(class_id);
  }
};

// Where a march's samples go: a list, or straight into an exact compositor
// (the exact renderer: no list, no second pass). A list for the virtual
// plane multiplies the transmittance as the plane does.
struct ListSink {
  std::vector<Sample>& out;
  bool plane = false;
  bool plane_product() const { return plane; }
  void add(const Sample& s) { out.push_back(s); }
  void zero(std::uint32_t key) {
    Sample z;
    z.class_id = no_class;
    z.id = key;
    out.push_back(z);
  }
};

struct CompositeSink {
  ExactCompositor& c;
  bool plane_product() const { return false; }
  void add(const Sample& s) { c.add(s); }
  void zero(std::uint32_t) {}
};

}  // namespace

template <class Sink>
RayEnd Scene::march(const SceneState& state, int x, int y, std::uint32_t from, std::uint32_t hi, double t0,
                    double stop_t, Keep keep, Sink& sink, Counters& counters) const {
  auto zero = [&](std::uint32_t key) { sink.zero(key); };
  // The transmittance is multiplied as the virtual plane multiplies it
  // where the samples go to a plane, else as the exact compositor does
  // (with its tiny opacities kept); either way the ray stops after the
  // sample that brings it below stop_t.
  const bool plain = sink.plane_product();
  double plane_t = t0;
  Transmittance transmittance(t0);
  const Ray ray = camera_.ray(x, y);
  if (!ray.hits()) return {from, false};
  // The refinements that cover this pixel, found once per walk (segment()
  // would test every refinement's region at every step).
  thread_local std::vector<const Refinement*> mine;
  mine.clear();
  for (const Refinement& r : state.refinements)
    if (r.region.contains(x, y, width())) mine.push_back(&r);
  const bool refined = !mine.empty();
  // Likewise the edits whose region covers it, in order: a sample then
  // tests only their classes and depth keys (edited_opacity's result),
  // the classes as words (ClassWords).
  thread_local std::vector<EditTest> my_edits;
  my_edits.clear();
  for (const OpacityEdit& e : state.edits)
    if (e.region.contains(x, y, width())) my_edits.emplace_back(e);
  using Span = octree::Octree::RayCursor::Span;
  // One cursor per level, made when the walk first needs it (a walk of a
  // refined segment or two needs one at most, and making all 17 up front
  // was a store of 1.5 KB per walk).
  union CursorSlot {
    CursorSlot() {}
    octree::Octree::RayCursor c;
  };
  static_assert(std::is_trivially_destructible_v<octree::Octree::RayCursor>);
  std::array<CursorSlot, max_levels> cursors;
  std::array<Span, max_levels> spans;
  spans.fill({-std::numeric_limits<double>::infinity(), -std::numeric_limits<double>::infinity()});
  std::uint32_t cursor_made = 0;
  const int f_max = factor(levels() - 1);
  const double first = floor_of(ray.t0 / step_world_);
  std::uint32_t j = std::max(from, align_down(static_cast<std::uint32_t>(std::max(first, 0.0)), f_max));
  // No segment starting at or after this key has its centre inside the box
  // (aligned for every level): where an exited ray ends, whichever way the
  // walk got there.
  const double last = ceil_of(ceil_of(ray.t1 / step_world_) / f_max) * f_max;
  const std::uint32_t exit_key = static_cast<std::uint32_t>(std::min(last, double(key_limit_)));
  hi = std::min(hi, exit_key);
  // Past the last key's segment (at the coarsest factor) no span matters.
  const double t_hi = hi >= exit_key ? std::numeric_limits<double>::infinity() : (double(hi) + f_max) * step_world_;
  // A pixel without refinements samples its own level all along, at keys
  // that stay aligned to it.
  const int own_level = pixel_level(state, x, y);
  // Keys below fine_end sample level 0; it is a multiple of every factor.
  const std::uint32_t fine_end = fine_until(state, x, y);
  // Segments behind it that the schedule refined (SceneState::fine_bits).
  // A pixel with none set walks as without them (its empty-space jumps
  // need not stop at every block).
  const std::uint64_t* bits = fine_bits(state, x, y);
  const std::uint32_t bits_base = bits ? state.fine_base[static_cast<std::size_t>(y) * width() + x] : 0;
  const bool short_walk = hi <= j + 2 * static_cast<std::uint32_t>(f_max);
  // One sample at key j of level lv, at p: composited if visible (an edit's
  // opacity applied); true if the ray stops after it. Both the key-by-key
  // loop and a span's run below take their samples through it.
  auto consume = [&](std::uint32_t key, Sample& s, bool sampled) __attribute__((always_inline)) -> bool {
    ++counters.samples;
    bool visible = false;
    if (sampled) {
      s.id = key;
      double o = static_cast<float>(sanitize_opacity(s.opacity));
      for (const EditTest& e : my_edits)
        if (e.selects(s.class_id, key)) o = e.edit->apply(o);
      s.opacity = o;
      visible = s.opacity > 0.0;
    }
    if (visible) {
      ++counters.composited;
      sink.add(s);
      bool stops;
      if (plain) {
        plane_t = absorb(plane_t, static_cast<float>(sanitize_opacity(s.opacity)));
        stops = plane_t < stop_t;
      } else {
        transmittance.absorb(s.opacity);
        stops = transmittance.value() < stop_t;
      }
      if (stops) {
        ++counters.terminated;
        return true;
      }
    } else if (keep == Keep::all) {
      zero(key);
    }
    return false;
  };
  auto take = [&](const Level& lv, std::uint32_t key, const glm::dvec3& p) __attribute__((always_inline)) -> bool {
    Sample s;
    const bool sampled = sample_at(lv, p, ray.dir, s, lv.opacity_ratio, nullptr);
    return consume(key, s, sampled);
  };
  // The block of f_max keys holding the nearest refinement boundary past
  // the block of key k (UINT32_MAX: none). Below it every aligned key is
  // in or out of each refinement as k is, so level_at does not change.
  auto refinement_block = [&](std::uint32_t k) -> std::uint32_t {
    const std::uint32_t a = align_down(k, f_max);
    std::uint32_t b = UINT32_MAX;
    for (const Refinement* r : mine) {
      if (r->key_lo > a) b = std::min(b, r->key_lo);
      if (r->key_hi > a) b = std::min(b, r->key_hi);
    }
    return b == UINT32_MAX ? b : align_down(b, f_max);
  };
  // The key below which every key from k on lies at k's level: the end of
  // the fine front, of k's block of refined-segment bits, or the block
  // holding the next refinement boundary.
  auto same_level_until = [&](std::uint32_t k) -> std::uint32_t {
    if (k < fine_end) return std::min(hi, fine_end);
    std::uint32_t e = hi;
    if (bits) {
      const auto F = static_cast<std::uint32_t>(f_max);
      e = std::min(e, k < bits_base ? bits_base : bits_base + ((k - bits_base) / F + 1u) * F);
    }
    if (refined) e = std::min(e, refinement_block(k));
    return e;
  };
  // A run of samples at keys j, j + f, ... of level lv below `end` and at t
  // below t_end, none in a transparent leaf, the first at p; j ends past
  // the last. True if the ray stopped (its end in `stopped`).
  //
  // It goes in batches of up to 8 samples, in three passes: their values
  // and gradients from the bricks, their classification and shading, and
  // last compositing them in order (which may stop the ray: the samples
  // behind that are dropped, uncounted). Each pass over independent
  // samples lets the processor overlap their long chains (a load, the
  // interpolation, the transfer function, a square root and a division),
  // which one sample after another through the whole chain does not: a
  // third less time per sample. Samples without a brick (or near a face)
  // take the six-lookup path, as sample() would. A run looks each brick up once, and tests the bricks' bounds
  // at its ends only when the whole run lies inside them.
  RayEnd stopped{0, true};
  auto run = [&](const Level& lv, int f, std::uint32_t end, double t_end, const glm::dvec3& p) -> bool {
    const auto df = static_cast<std::uint32_t>(f);
    // No sample of the run lies past t_last (the key before `end`).
    const double t_last = std::min(t_end, (double(end) - 0.5 * f) * step_world_);
    BrickRun bricks;
    bricks.inside = lv.bricks && std::isfinite(t_last) && inside_bricks(lv, p, ray.origin + ray.dir * t_last);
    constexpr int batch = 8;
    glm::dvec3 q = p;
    bool more = true;
    while (more) {
      std::uint32_t keys[batch];
      glm::dvec3 at[batch];
      float vg[batch][4];
      bool brick[batch];
      int n = 0;
      for (;;) {
        keys[n] = j;
        at[n] = q;
        brick[n] = brick_sample(lv, q, vg[n], &bricks);
        ++n;
        j += df;
        if (j >= end) {
          more = false;
          break;
        }
        const double tk = (double(j) + 0.5 * f) * step_world_;
        if (!(tk < t_end)) {
          more = false;
          break;
        }
        q = ray.origin + ray.dir * tk;
        if (n == batch) break;
      }
      Sample s[batch];
      bool sampled[batch];
      for (int k = 0; k < n; ++k) {
        const float* g = vg[k];
        const glm::dvec3& pk = at[k];
        sampled[k] = brick[k] ? shade(g[0], [g] { return glm::dvec3(g[1], g[2], g[3]); }, ray.dir, s[k], lv.opacity_ratio)
                              : shade(value(lv, pk), [&] { return gradient(lv, pk); }, ray.dir, s[k], lv.opacity_ratio);
      }
      for (int k = 0; k < n; ++k)
        if (consume(keys[k], s[k], sampled[k])) {
          stopped.next = keys[k] + df;
          return true;
        }
    }
    return false;
  };
  // A short walk whose first and last level-0 sample positions share a
  // leaf has all its level-0 samples in that leaf (a leaf is a box, each
  // axis's leaf index is monotone along the ray): one look for all of them
  // (-1: none, the samples ask one by one).
  int short_transparent = -1;
  if (short_walk && levels_[0].tree && j < hi) {
    const octree::Octree& fine_tree = *levels_[0].tree;
    const octree::NodeRef a = fine_tree.leaf_at(ray.origin + ray.dir * ((double(j) + 0.5) * step_world_));
    const octree::NodeRef b = fine_tree.leaf_at(ray.origin + ray.dir * ((double(hi - 1) + 0.5) * step_world_));
    if (a.x == b.x && a.y == b.y && a.z == b.z) short_transparent = fine_tree.transparent(a) ? 1 : 0;
  }
  while (j < hi) {
    const bool fine = j < fine_end || (bits && segment_bit(bits, state.fine_words, bits_base, j));
    const Segment seg{j, fine ? 0 : refined ? level_at(mine, own_level, j) : own_level};
    const int f = static_cast<int>(factors_[static_cast<std::size_t>(seg.level)]);
    const double t = (double(j) + 0.5 * f) * step_world_;
    if (t >= ray.t1) {
      j = hi;
      break;
    }
    if (t < ray.t0) {
      j += static_cast<std::uint32_t>(f);
      continue;
    }
    const Level& lv = levels_[static_cast<std::size_t>(seg.level)];
    const glm::dvec3 p = ray.origin + ray.dir * t;
    if (lv.tree && short_walk) {
      // A short walk (one block of a refined segment) asks each sample's
      // leaf, without a cursor's descent from the root and its leaf face
      // crossings for a walk of a few samples. It skips the samples the
      // cursor skips, those in transparent leaves (but for a sample exactly
      // on a leaf face, which the cursor may place in the next leaf);
      // `skipped` counts only the keys inside the box, where the cursor
      // also counts those a jump passes beyond the ray's exit.
      if (seg.level == 0 && short_transparent >= 0 ? short_transparent == 1 : lv.tree->transparent(lv.tree->leaf_at(p))) {
        ++counters.skipped;
        if (keep == Keep::all) zero(j);
        j += static_cast<std::uint32_t>(f);
        continue;
      }
      // All of its level-0 samples in one visible leaf: a run of them.
      if (seg.level == 0 && short_transparent == 0)
        if (const std::uint32_t end = same_level_until(j); end >= j + 2u * static_cast<std::uint32_t>(f)) {
          if (run(lv, f, end, ray.t1, p)) return stopped;
          continue;
        }
    } else if (lv.tree) {
      // Empty-space skipping: one cursor per level, asked again only when
      // the walk passes the end of the span it last returned.
      const auto l = static_cast<std::size_t>(seg.level);
      Span& sp = spans[l];
      if (t >= sp.b) {
        if (!(cursor_made >> l & 1)) {
          new (&cursors[l].c) octree::Octree::RayCursor(*lv.tree, ray.origin, ray.dir);
          cursor_made |= 1u << l;
        }
        sp = cursors[l].c.next(t, t_hi);
      }
      if (t < sp.a) {
        const double t_exit = sp.a;
        std::uint32_t next = j + static_cast<std::uint32_t>(f);
        // Jump to the first sample at or past the span's start, while the
        // level stays this one: all along for a pixel without refinements;
        // else up to the block of f_max keys holding the next refinement
        // boundary.
        std::uint32_t level_end = hi;
        if (refined) level_end = std::min(level_end, refinement_block(j));
        // Refined segments change the level at block boundaries: no jump
        // past this block behind the front.
        if (bits && j >= fine_end) level_end = std::min(level_end, align_down(j, f_max) + static_cast<std::uint32_t>(f_max));
        if (level_end > next) {
          if (std::isfinite(t_exit)) {
            const double k = std::ceil((t_exit * (1.0 - 1e-12)) / (step_world_ * f) - 0.5);
            if (k * f < double(level_end))
              next = std::max(next, static_cast<std::uint32_t>(std::max(k, 0.0)) * static_cast<std::uint32_t>(f));
            else
              next = level_end;
          } else {
            next = level_end;
          }
        }
        // Not past the end of the fine front: the own level resumes there.
        if (j < fine_end) next = std::min(next, fine_end);
        counters.skipped += (next - j) / static_cast<std::uint32_t>(f);
        if (keep == Keep::all)
          for (std::uint32_t k = j; k < next; k += static_cast<std::uint32_t>(f))
            if ((double(k) + 0.5 * f) * step_world_ < ray.t1) zero(k);
        j = next;
        continue;
      }
      // A run: the samples of this span, up to the ray's exit and to where
      // the level may change. The loop here would find for each of them
      // what it finds for this one (same level, inside the span and the
      // box), so the run takes the very same samples without asking again;
      // it stops where any of that may change, and this loop goes on there.
      if (const std::uint32_t end = same_level_until(j); end >= j + 2u * static_cast<std::uint32_t>(f)) {
        if (run(lv, f, end, std::min(sp.b, ray.t1), p)) return stopped;
        continue;
      }
    }
    if (take(lv, j, p)) return {j + static_cast<std::uint32_t>(f), true};
    j += static_cast<std::uint32_t>(f);
  }
  return {std::max(j, hi), false};
}

RayEnd Scene::walk(const SceneState& state, int x, int y, std::uint32_t from, double log_t, std::vector<Sample>& out,
                   Counters& counters, Keep keep) const {
  ListSink sink{out};
  return march(state, x, y, from, UINT32_MAX, std::exp(log_t), std::exp(stop_), keep, sink, counters);
}

RayEnd Scene::walk_to(const SceneState& state, int x, int y, std::uint32_t from, double t, double stop_t,
                      std::vector<Sample>& out, Counters& counters) const {
  ListSink sink{out, true};
  return march(state, x, y, from, UINT32_MAX, t, stop_t, Keep::visible, sink, counters);
}

void Scene::walk_range(const SceneState& state, int x, int y, std::uint32_t lo, std::uint32_t hi,
                       std::vector<Sample>& out, Counters& counters, Keep keep) const {
  ListSink sink{out};
  march(state, x, y, lo, hi, 1.0, 0.0, keep, sink, counters);
}

RayEnd Scene::walk_composite(const SceneState& state, int x, int y, ExactCompositor& c, Counters& counters) const {
  CompositeSink sink{c};
  return march(state, x, y, 0, UINT32_MAX, c.transmittance(), std::exp(stop_), Keep::visible, sink, counters);
}

}  // namespace vplane::engine
