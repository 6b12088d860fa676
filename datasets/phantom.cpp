// Procedural phantoms. The sloth is a set of signed-distance primitives
// evaluated at every voxel centre, so any scale costs only its own output
// and the result does not depend on how the slices are split among threads.
#include "datasets/phantom.h"

#include <algorithm>
#include <array>
#include <cmath>
#include <limits>
#include <mutex>

#include <tbb/blocked_range.h>
#include <tbb/parallel_for.h>

#include <glm/geometric.hpp>

#include "datasets/error.h"
#include "datasets/materials.h"
#include "datasets/memory_limit.h"

namespace vplane::datasets {
namespace {

using glm::dvec3;

constexpr std::array<std::string_view, 9> kind_names = {
    "sloth", "empty", "opaque-block", "fog", "thin-sheet",
    "slabs", "alternating", "bright-voxel", "nonfinite",
};

constexpr Dims sloth_dims{128, 197, 128};

// Layer thicknesses under the body surface, in scale-1 voxels. Both exceed
// 3 so that each layer keeps voxels whose 26 neighbours share its label.
constexpr double skin_thickness = 3.5;
constexpr double fat_thickness = 3.5;
constexpr double muscle_depth = skin_thickness + fat_thickness;

// Smooth-union radius of the body parts: rounds the joints of limbs, neck
// and trunk instead of leaving creases.
constexpr double body_blend = 4.0;

// Noise: the sum of four uniforms (Irwin-Hall), scaled to this standard
// deviation. Its bound, 2 * sqrt(3) * sigma = 27.7, stays inside the
// narrowest class half-width (skin, +-30 around 0), so a voxel that is fully
// inside one material never leaves that material's range.
constexpr double noise_sigma = 8.0;

constexpr double far_away = 1.0e9;

float nominal(Material m) { return material_info(m).nominal; }

// ---------------------------------------------------------------------------
// Signed-distance primitives (negative inside), in scale-1 voxel units.

struct Prim {
  enum class Shape : std::uint8_t { ellipsoid, superellipsoid, cone, shell, rib };
  Shape shape = Shape::ellipsoid;
  dvec3 c{0.0}, r{1.0};  // ellipsoid family: centre and semi-axes
  double exponent = 2.0;   // superellipsoid
  double thickness = 0.0;  // shell: wall thickness inwards from the surface
  dvec3 a{0.0}, b{0.0};    // cone: axis end points
  double ra = 0.0, rb = 0.0;  // cone: radii at a and b; rib: tube radius in ra
  // Rib: an arc of the ellipse with centre c and semi-axes r.x (lateral) and
  // r.z (depth), in the plane y = c.y, on side `side` of x = c.x. The arc runs
  // over parametric angles [t0, t1], 0 pointing to the back (-z); y drops by
  // `slope` per radian so the rib sweeps towards the tail.
  double side = 1.0, t0 = 0.0, t1 = 0.0, slope = 0.0;
  dvec3 lo{0.0}, hi{0.0};  // bounds of the shape itself (no padding)
};

// First-order distance to an ellipsoid, f / |grad f|: accurate near the
// surface, which is where the layers and blends need it.
double sd_ellipsoid(const dvec3& p, const dvec3& c, const dvec3& r) {
  const dvec3 q = (p - c) / r;
  const double k0 = glm::length(q);
  const double k1 = glm::length(q / r);
  if (k1 <= 0.0) return -std::min({r.x, r.y, r.z});
  return k0 * (k0 - 1.0) / k1;
}

// Same first-order distance for |x|^n + |y|^n + |z|^n = 1: boxier than an
// ellipsoid, so it fills more of its bounding box.
double sd_superellipsoid(const dvec3& p, const dvec3& c, const dvec3& r, double n) {
  const dvec3 q = glm::abs((p - c) / r);
  const double s = std::pow(q.x, n) + std::pow(q.y, n) + std::pow(q.z, n);
  if (s <= 0.0) return -std::min({r.x, r.y, r.z});
  const double f = std::pow(s, 1.0 / n);
  const double g = std::pow(s, 1.0 / n - 1.0);
  const dvec3 grad = g * dvec3(std::pow(q.x, n - 1.0) / r.x, std::pow(q.y, n - 1.0) / r.y,
                               std::pow(q.z, n - 1.0) / r.z);
  const double gl = glm::length(grad);
  return gl > 0.0 ? (f - 1.0) / gl : f - 1.0;
}

// Tapered capsule: the radius varies linearly along the axis.
double sd_cone(const dvec3& p, const dvec3& a, const dvec3& b, double ra, double rb) {
  const dvec3 ba = b - a;
  const double t = std::clamp(glm::dot(p - a, ba) / glm::dot(ba, ba), 0.0, 1.0);
  return glm::length(p - (a + t * ba)) - (ra + (rb - ra) * t);
}

dvec3 rib_point(const Prim& s, double t) {
  return {s.c.x + s.side * s.r.x * std::sin(t), s.c.y - s.slope * (t - s.t0),
          s.c.z - s.r.z * std::cos(t)};
}

double sd_rib(const Prim& s, const dvec3& p) {
  const double u = s.side * (p.x - s.c.x);  // lateral, positive on the rib's side
  const double w = p.z - s.c.z;
  const double ea = s.r.x, ec = s.r.z;
  const double t = std::atan2(u / ea, -w / ec);
  if (t >= s.t0 && t <= s.t1) {
    const double k0 = std::hypot(u / ea, w / ec);
    const double k1 = std::hypot(u / (ea * ea), w / (ec * ec));
    const double d2 = k1 > 0.0 ? k0 * (k0 - 1.0) / k1 : -std::min(ea, ec);
    const double dy = p.y - (s.c.y - s.slope * (t - s.t0));
    return std::hypot(d2, dy) - s.ra;
  }
  // Beyond the arc: round caps at both ends.
  return std::min(glm::length(p - rib_point(s, s.t0)), glm::length(p - rib_point(s, s.t1))) -
         s.ra;
}

double eval(const Prim& s, const dvec3& p) {
  switch (s.shape) {
    case Prim::Shape::ellipsoid: return sd_ellipsoid(p, s.c, s.r);
    case Prim::Shape::superellipsoid: return sd_superellipsoid(p, s.c, s.r, s.exponent);
    case Prim::Shape::cone: return sd_cone(p, s.a, s.b, s.ra, s.rb);
    case Prim::Shape::shell:
      return std::max(sd_ellipsoid(p, s.c, s.r),
                      -sd_ellipsoid(p, s.c, s.r - dvec3(s.thickness)));
    case Prim::Shape::rib: return sd_rib(s, p);
  }
  return far_away;
}

Prim ellipsoid(dvec3 c, dvec3 r) {
  Prim s;
  s.shape = Prim::Shape::ellipsoid;
  s.c = c;
  s.r = r;
  s.lo = c - r;
  s.hi = c + r;
  return s;
}

Prim superellipsoid(dvec3 c, dvec3 r, double n) {
  Prim s = ellipsoid(c, r);
  s.shape = Prim::Shape::superellipsoid;
  s.exponent = n;
  return s;
}

Prim shell(dvec3 c, dvec3 r, double thickness) {
  Prim s = ellipsoid(c, r);
  s.shape = Prim::Shape::shell;
  s.thickness = thickness;
  return s;
}

Prim cone(dvec3 a, dvec3 b, double ra, double rb) {
  Prim s;
  s.shape = Prim::Shape::cone;
  s.a = a;
  s.b = b;
  s.ra = ra;
  s.rb = rb;
  s.lo = glm::min(a - dvec3(ra), b - dvec3(rb));
  s.hi = glm::max(a + dvec3(ra), b + dvec3(rb));
  return s;
}

Prim rib(dvec3 c, double lateral, double depth, double side, double t0, double t1,
         double slope, double radius) {
  Prim s;
  s.shape = Prim::Shape::rib;
  s.c = c;
  s.r = dvec3(lateral, 0.0, depth);
  s.side = side;
  s.t0 = t0;
  s.t1 = t1;
  s.slope = slope;
  s.ra = radius;
  const double x_near = c.x, x_far = c.x + side * lateral;
  s.lo = dvec3(std::min(x_near, x_far) - radius, c.y - slope * (t1 - t0) - radius,
               c.z - depth - radius);
  s.hi = dvec3(std::max(x_near, x_far) + radius, c.y + radius, c.z + depth + radius);
  return s;
}

// Polynomial smooth minimum: equals min(a, b) when they differ by more
// than k, and never lies more than k / 4 below it.
double smooth_min(double a, double b, double k) {
  const double h = std::max(k - std::abs(a - b), 0.0) / k;
  return std::min(a, b) - h * h * k * 0.25;
}

// ---------------------------------------------------------------------------
// The sloth's anatomy, in scale-1 voxels.

struct SlothModel {
  Prim trunk;               // also bounds the chest cavity
  std::vector<Prim> body;   // smooth union: the outer surface
  std::vector<Prim> bones;  // union, kept inside the muscle
  std::vector<Prim> claws;  // union, free to leave the body
  std::vector<Prim> lungs;  // union, trimmed by the cavity and the heart
  Prim heart;
  Box body_box, chest_box;
};

constexpr double mid_x = 64.0;

// Trunk ellipsoid: centre and semi-axes. The chest, spine and pelvis are
// placed relative to its cross-section.
constexpr dvec3 trunk_c{mid_x, 90.0, 66.0};
constexpr dvec3 trunk_r{38.0, 62.0, 32.0};

// Fraction of the trunk's x and z semi-axes left at height y.
double trunk_profile(double y) {
  const double t = (y - trunk_c.y) / trunk_r.y;
  return std::sqrt(std::max(0.0, 1.0 - t * t));
}

// Depth (z) of the middle of the spine at height y: piecewise linear through
// points that keep the vertebrae about 12 voxels under the back.
double spine_z(double y) {
  static constexpr std::array<std::array<double, 2>, 7> pts = {{
      {24.0, 60.0}, {40.0, 56.0}, {60.0, 49.0}, {90.0, 46.0},
      {120.0, 49.0}, {140.0, 54.0}, {160.0, 57.0},
  }};
  if (y <= pts.front()[0]) return pts.front()[1];
  for (std::size_t i = 1; i < pts.size(); ++i)
    if (y <= pts[i][0]) {
      const double t = (y - pts[i - 1][0]) / (pts[i][0] - pts[i - 1][0]);
      return pts[i - 1][1] + t * (pts[i][1] - pts[i - 1][1]);
    }
  return pts.back()[1];
}

void add_limb(SlothModel& m, double side, dvec3 root, dvec3 joint, dvec3 end, double r_root,
              double r_joint, double r_end, dvec3 paw_r, double claw_dir) {
  auto mirror = [&](dvec3 p) { return dvec3(mid_x + side * (p.x - mid_x), p.y, p.z); };
  const dvec3 s = mirror(root), j = mirror(joint), e = mirror(end);
  m.body.push_back(cone(s, j, r_root, r_joint));
  m.body.push_back(cone(j, e, r_joint, r_end));
  m.body.push_back(ellipsoid(e + dvec3(0.0, claw_dir * 2.0, 1.0), paw_r));
  // Long bones, slightly bulbous at the joints.
  m.bones.push_back(cone(s, j, 4.2, 3.4));
  m.bones.push_back(cone(j, e, 3.4, 3.0));
  m.bones.push_back(ellipsoid(j, dvec3(4.4)));
  // Three claws per paw: a bone in the paw, then a curved claw that leaves
  // the paw and hooks towards the belly.
  for (double o : {-5.0, 0.0, 5.0}) {
    const dvec3 off(side * o, 0.0, 0.0);
    const dvec3 base = e + off + dvec3(0.0, claw_dir * 4.0, 2.0);
    const dvec3 mid = base + dvec3(0.0, claw_dir * 9.0, 3.0);
    const dvec3 tip = mid + dvec3(0.0, claw_dir * 5.0, 6.0);
    m.bones.push_back(cone(e + dvec3(side * o * 0.4, 0.0, 1.0), base, 1.8, 1.8));
    m.claws.push_back(cone(base, mid, 2.0, 1.5));
    m.claws.push_back(cone(mid, tip, 1.5, 0.9));
  }
}

SlothModel build_sloth() {
  SlothModel m;
  m.trunk = ellipsoid(trunk_c, trunk_r);
  m.body.push_back(m.trunk);
  m.body.push_back(ellipsoid({mid_x, 30.0, 62.0}, {12.0, 10.0, 10.0}));         // tail stub
  m.body.push_back(cone({mid_x, 140.0, 62.0}, {mid_x, 160.0, 60.0}, 17.0, 14.0));  // neck
  const dvec3 head_c{mid_x, 170.0, 60.0};
  m.body.push_back(ellipsoid(head_c, {22.0, 18.0, 19.0}));
  m.body.push_back(ellipsoid({mid_x, 183.0, 64.0}, {13.0, 10.0, 11.0}));  // snout

  // Arms reach forward beside the head, legs backwards beside the tail;
  // both spread sideways and hang towards the belly.
  for (double side : {-1.0, 1.0}) {
    add_limb(m, side, {mid_x + 28.0, 134.0, 74.0}, {mid_x + 44.0, 150.0, 82.0},
             {mid_x + 50.0, 170.0, 84.0}, 13.5, 12.5, 11.5, {10.0, 9.0, 8.0}, 1.0);
    add_limb(m, side, {mid_x + 26.0, 44.0, 76.0}, {mid_x + 44.0, 32.0, 84.0},
             {mid_x + 48.0, 20.0, 86.0}, 14.0, 12.5, 11.5, {10.0, 8.0, 8.0}, -1.0);
  }

  // Spine: vertebral bodies every 5 voxels with a process pointing to the back.
  for (double y = 26.0; y <= 158.0; y += 5.0) {
    const dvec3 v{mid_x, y, spine_z(y)};
    m.bones.push_back(ellipsoid(v, {5.5, 2.3, 4.5}));
    m.bones.push_back(cone(v, v + dvec3(0.0, -1.0, -6.0), 1.6, 1.2));
  }

  // Ribs: ten pairs, each an arc of the trunk's cross-section 10 voxels under
  // the surface, from beside the spine round to near the sternum.
  constexpr int rib_pairs = 10;
  constexpr double rib_inset = 10.0, rib_radius = 1.8;
  Box chest{dvec3(far_away), dvec3(-far_away)};
  for (int k = 0; k < rib_pairs; ++k) {
    const double y = 137.0 - 5.0 * k;
    const double f = trunk_profile(y);
    for (double side : {-1.0, 1.0}) {
      const Prim p = rib({mid_x, y, trunk_c.z}, trunk_r.x * f - rib_inset,
                         trunk_r.z * f - rib_inset, side, 0.2, 2.5, 2.0, rib_radius);
      chest.lo = glm::min(chest.lo, p.lo);
      chest.hi = glm::max(chest.hi, p.hi);
      m.bones.push_back(p);
    }
  }
  m.chest_box = chest;
  m.bones.push_back(cone({mid_x, 94.0, 87.0}, {mid_x, 132.0, 79.0}, 2.4, 2.2));  // sternum

  // Pelvis: iliac wings beside the lower spine, joined to the hips and, in
  // front, by the pubic bar.
  for (double side : {-1.0, 1.0}) {
    const double x = mid_x + side * 14.0;
    m.bones.push_back(ellipsoid({x, 48.0, 56.0}, {4.0, 11.0, 7.0}));
    m.bones.push_back(cone({x, 44.0, 60.0}, {mid_x + side * 26.0, 44.0, 76.0}, 3.2, 3.6));
    m.bones.push_back(cone({x, 44.0, 60.0}, {mid_x + side * 11.0, 38.0, 78.0}, 2.6, 2.6));
  }
  m.bones.push_back(cone({mid_x - 11.0, 38.0, 78.0}, {mid_x + 11.0, 38.0, 78.0}, 2.6, 2.6));

  // Skull: a 3.5-voxel shell round the brain, plus the jaw in the snout.
  m.bones.push_back(shell(head_c + dvec3(0.0, 1.0, 0.0), {15.0, 11.5, 12.5}, 3.5));
  for (double side : {-1.0, 1.0})
    m.bones.push_back(
        cone({mid_x + side * 8.0, 172.0, 70.0}, {mid_x + side * 3.0, 187.0, 70.0}, 2.4, 2.0));
  m.bones.push_back(ellipsoid({mid_x, 184.0, 62.0}, {5.0, 5.0, 4.0}));  // maxilla

  // Heart: in front of the spine between the lungs, slightly to one side.
  m.heart = superellipsoid({mid_x - 3.0, 110.0, 75.0}, {8.0, 8.5, 7.0}, 2.5);
  for (double side : {-1.0, 1.0})
    m.lungs.push_back(ellipsoid({mid_x + side * 15.0, 114.0, 66.0}, {11.0, 20.0, 15.0}));

  Box body{dvec3(far_away), dvec3(-far_away)};
  for (const auto* group : {&m.body, &m.claws})
    for (const Prim& p : *group) {
      body.lo = glm::min(body.lo, p.lo);
      body.hi = glm::max(body.hi, p.hi);
    }
  // The smooth union bulges by up to body_blend / 4 beyond its parts.
  body.lo -= dvec3(body_blend * 0.25);
  body.hi += dvec3(body_blend * 0.25);
  m.body_box = body;
  return m;
}

const SlothModel& sloth_model() {
  static const SlothModel model = build_sloth();
  return model;
}

// ---------------------------------------------------------------------------
// Evaluation.

// Per-voxel noise from a hash of the voxel and the seed, so that no two
// voxels share state and any thread split gives the same volume.
std::uint64_t mix64(std::uint64_t x) {
  x += 0x9e3779b97f4a7c15ull;
  x = (x ^ (x >> 30)) * 0xbf58476d1ce4e5b9ull;
  x = (x ^ (x >> 27)) * 0x94d049bb133111ebull;
  return x ^ (x >> 31);
}

double voxel_noise(std::int64_t i, std::int64_t j, std::int64_t k, std::uint64_t seed) {
  std::uint64_t h = mix64(seed);
  h = mix64(h ^ static_cast<std::uint64_t>(i));
  h = mix64(h ^ static_cast<std::uint64_t>(j));
  h = mix64(h ^ static_cast<std::uint64_t>(k));
  double sum = 0.0;
  for (int n = 0; n < 4; ++n) sum += (double((h >> (16 * n)) & 0xffffu) + 0.5) / 65536.0;
  // Four uniforms: mean 2, variance 1/3.
  return (sum - 2.0) * std::sqrt(3.0) * noise_sigma;
}

// Fraction of a voxel covered by a region, from its signed distance: a
// smoothstep over one output voxel (`width`, in scale-1 units).
double coverage(double d, double width) {
  const double t = std::clamp(0.5 - d / width, 0.0, 1.0);
  return t * t * (3.0 - 2.0 * t);
}

// Primitives whose padded bounds meet one row of voxels (fixed y and z).
struct RowGroup {
  std::vector<const Prim*> prims;
  void collect(const std::vector<Prim>& all, double y, double z, double pad) {
    prims.clear();
    for (const Prim& p : all)
      if (y >= p.lo.y - pad && y <= p.hi.y + pad && z >= p.lo.z - pad && z <= p.hi.z + pad)
        prims.push_back(&p);
  }
};

bool near_x(const Prim& p, double x, double pad) {
  return x >= p.lo.x - pad && x <= p.hi.x + pad;
}

bool near_yz(const Prim& p, double y, double z, double pad) {
  return y >= p.lo.y - pad && y <= p.hi.y + pad && z >= p.lo.z - pad && z <= p.hi.z + pad;
}

// Padding beyond which a primitive cannot matter. Body parts: far enough
// that the smooth union and the outer blend see nothing of them. Heart: the
// lungs keep a margin of `heart_gap` from it. Others: one voxel for the blend.
constexpr double body_pad = 1.5 * body_blend + 1.0;
constexpr double heart_gap = 2.5;
constexpr double heart_pad = heart_gap + 1.5;
constexpr double part_pad = 1.0;

// Margins that keep organs inside the muscle rather than in the fat.
constexpr double bone_margin = 1.0;
constexpr double lung_margin = 2.0;
constexpr double cavity_inset = 13.0;  // lungs stay inside the ribs

struct Sample {
  float value;
  Material label;
};

class SlothSlice {
 public:
  SlothSlice(const SlothModel& m, int scale) : m_(m), scale_(scale) {}

  // Fills one row: voxels (0..nx-1, j, k).
  void row(std::int64_t j, std::int64_t k, std::int64_t nx, std::uint64_t seed, float* values,
           std::uint8_t* labels) {
    const double inv = 1.0 / scale_;
    const double y = (double(j) + 0.5) * inv, z = (double(k) + 0.5) * inv;
    body_.collect(m_.body, y, z, body_pad);
    bones_.collect(m_.bones, y, z, part_pad);
    claws_.collect(m_.claws, y, z, part_pad);
    lungs_.collect(m_.lungs, y, z, part_pad);
    const bool heart_row = near_yz(m_.heart, y, z, heart_pad);
    const bool empty_row = body_.prims.empty() && claws_.prims.empty();
    for (std::int64_t i = 0; i < nx; ++i) {
      const dvec3 p((double(i) + 0.5) * inv, y, z);
      const Sample s = empty_row ? Sample{nominal(Material::air), Material::air}
                                 : sample(p, heart_row, inv);
      // Pure air stays exactly air: a sparse .vdb keeps it inactive, and the
      // renderers' empty-space skipping sees a clean background.
      values[i] = s.value == nominal(Material::air)
                      ? s.value
                      : static_cast<float>(double(s.value) + voxel_noise(i, j, k, seed));
      if (labels) labels[i] = static_cast<std::uint8_t>(s.label);
    }
  }

 private:
  Sample sample(const dvec3& p, bool heart_row, double width) const {
    double d_body = far_away;
    for (const Prim* s : body_.prims)
      if (near_x(*s, p.x, body_pad)) d_body = smooth_min(d_body, eval(*s, p), body_blend);
    const double d_muscle = d_body + muscle_depth;

    double d_bone = far_away;
    if (d_muscle < bone_margin + width) {
      for (const Prim* s : bones_.prims)
        if (near_x(*s, p.x, part_pad)) d_bone = std::min(d_bone, eval(*s, p));
      d_bone = std::max(d_bone, d_muscle + bone_margin);
    }
    for (const Prim* s : claws_.prims)
      if (near_x(*s, p.x, part_pad)) d_bone = std::min(d_bone, eval(*s, p));

    double d_heart = far_away;
    if (heart_row && near_x(m_.heart, p.x, heart_pad))
      d_heart = std::max(eval(m_.heart, p), d_muscle + bone_margin);

    double d_lung = far_away;
    for (const Prim* s : lungs_.prims)
      if (near_x(*s, p.x, part_pad)) d_lung = std::min(d_lung, eval(*s, p));
    if (d_lung < far_away) {
      d_lung = std::max({d_lung, eval(m_.trunk, p) + cavity_inset, d_muscle + lung_margin,
                         heart_gap - d_heart});
    }

    // Layers from the outside in; each later region overrides the earlier
    // ones, blended over one voxel so boundaries carry partial volumes.
    double v = nominal(Material::air);
    Material label = Material::air;
    auto layer = [&](double d, Material mat) {
      v += (double(nominal(mat)) - v) * coverage(d, width);
      if (d < 0.0) label = mat;
    };
    layer(d_body, Material::skin);
    layer(d_body + skin_thickness, Material::fat);
    layer(d_muscle, Material::soft);
    layer(d_lung, Material::lung);
    layer(d_heart, Material::heart);
    layer(d_bone, Material::bone);
    return {static_cast<float>(v), label};
  }

  const SlothModel& m_;
  int scale_;
  RowGroup body_, bones_, claws_, lungs_;
};

void check_scale(int scale) {
  if (scale < 1 || scale > 8)
    throw InputError("phantom", "scale must be in [1, 8], got " + std::to_string(scale));
}

// Calls options.progress with non-decreasing fractions, one call at a time.
class Progress {
 public:
  Progress(const std::function<void(double)>& fn, std::int64_t total) : fn_(fn), total_(total) {}
  void step() {
    if (!fn_) return;
    std::lock_guard<std::mutex> lock(mutex_);
    ++done_;
    fn_(double(done_) / double(total_));
  }
  void report(double f) {
    if (!fn_) return;
    std::lock_guard<std::mutex> lock(mutex_);
    fn_(f);
  }

 private:
  const std::function<void(double)>& fn_;
  std::int64_t total_;
  std::int64_t done_ = 0;
  std::mutex mutex_;
};

Phantom make_sloth(const PhantomOptions& o) {
  const SlothModel& model = sloth_model();
  const Dims dims{sloth_dims.x * o.scale, sloth_dims.y * o.scale, sloth_dims.z * o.scale};
  Phantom ph;
  ph.volume = Volume(dims, 0.0f);
  if (o.labels) ph.labels = LabelVolume(dims, 0);
  Progress progress(o.progress, dims.z);
  progress.report(0.0);
  float* values = ph.volume.data().data();
  std::uint8_t* labels = o.labels ? ph.labels.data().data() : nullptr;
  const std::size_t slice = static_cast<std::size_t>(dims.x * dims.y);
  tbb::parallel_for(tbb::blocked_range<std::int64_t>(0, dims.z), [&](const auto& range) {
    SlothSlice eval_slice(model, o.scale);
    for (std::int64_t k = range.begin(); k != range.end(); ++k) {
      for (std::int64_t j = 0; j < dims.y; ++j) {
        const std::size_t off = static_cast<std::size_t>(k) * slice +
                                static_cast<std::size_t>(j * dims.x);
        eval_slice.row(j, k, dims.x, o.seed, values + off, labels ? labels + off : nullptr);
      }
      progress.step();
    }
  });
  ph.description = "sloth phantom " + to_string(dims) + " (scale " + std::to_string(o.scale) +
                   ", seed " + std::to_string(o.seed) +
                   "): skin, fat, soft tissue, lungs, heart and bone in air";
  return ph;
}

Material material_of(float v) {
  if (!std::isfinite(v)) return Material::soft;
  for (const auto& mi : materials)
    if (v >= mi.range_lo && v < mi.range_hi) return mi.id;
  return v < materials[0].range_lo ? Material::air : Material::bone;
}

// Stress volumes: exact values from a rule per voxel.
template <class Rule>
Phantom make_stress(const PhantomOptions& o, Dims dims, std::string description, Rule rule) {
  Phantom ph;
  ph.volume = Volume(dims, 0.0f);
  for (std::int64_t z = 0; z < dims.z; ++z)
    for (std::int64_t y = 0; y < dims.y; ++y)
      for (std::int64_t x = 0; x < dims.x; ++x) ph.volume.at(x, y, z) = rule(x, y, z);
  if (o.labels) {
    ph.labels = LabelVolume(dims, 0);
    for (std::size_t n = 0; n < ph.volume.size(); ++n)
      ph.labels.data()[n] = static_cast<std::uint8_t>(material_of(ph.volume.data()[n]));
  }
  ph.description = std::string(phantom_kind_name(o.kind)) + " phantom " + to_string(dims) +
                   ": " + std::move(description);
  if (o.progress) o.progress(1.0);
  return ph;
}

}  // namespace

std::optional<PhantomKind> phantom_kind_from_name(std::string_view name) {
  for (std::size_t i = 0; i < kind_names.size(); ++i)
    if (kind_names[i] == name) return static_cast<PhantomKind>(i);
  return std::nullopt;
}

std::string_view phantom_kind_name(PhantomKind kind) {
  const auto i = static_cast<std::size_t>(kind);
  return i < kind_names.size() ? kind_names[i] : std::string_view("unknown");
}

std::vector<std::string_view> phantom_kind_names() {
  return {kind_names.begin(), kind_names.end()};
}

Phantom make_phantom(const PhantomOptions& o) {
  check_scale(o.scale);
  const float air = nominal(Material::air), bone = nominal(Material::bone);
  const float soft = nominal(Material::soft), heart = nominal(Material::heart);
  const float lung = nominal(Material::lung);
  const Dims cube{32, 32, 32};
  switch (o.kind) {
    case PhantomKind::sloth: {
      // 128 x 197 x 128 voxels at scale 1: floats, plus a byte each for the labels.
      const double n = 128.0 * 197.0 * 128.0 * o.scale * o.scale * o.scale;
      check_allocation(n * (sizeof(float) + (o.labels ? 1.0 : 0.0)), "phantom",
                       "the sloth at scale " + std::to_string(o.scale));
      return make_sloth(o);
    }
    case PhantomKind::empty:
      return make_stress(o, cube, "air everywhere",
                         [=](std::int64_t, std::int64_t, std::int64_t) { return air; });
    case PhantomKind::opaque_block:
      return make_stress(o, cube, "bone block [8, 24)^3 in air",
                         [=](std::int64_t x, std::int64_t y, std::int64_t z) {
                           auto in = [](std::int64_t c) { return c >= 8 && c < 24; };
                           return in(x) && in(y) && in(z) ? bone : air;
                         });
    case PhantomKind::fog:
      return make_stress(o, Dims{32, 32, 2048}, "lung-density fog, 2048 voxels deep",
                         [=](std::int64_t, std::int64_t, std::int64_t) { return lung; });
    case PhantomKind::thin_sheet:
      return make_stress(o, cube, "one-voxel bone sheet at z = 16 in air",
                         [=](std::int64_t, std::int64_t, std::int64_t z) {
                           return z == 16 ? bone : air;
                         });
    case PhantomKind::slabs:
      return make_stress(o, Dims{32, 32, 64}, "bone and air slabs 1-2 voxels thick along z",
                         [=](std::int64_t, std::int64_t, std::int64_t z) {
                           const std::int64_t m = z % 6;
                           return m == 0 || m == 3 || m == 4 ? bone : air;
                         });
    case PhantomKind::alternating:
      return make_stress(o, Dims{32, 32, 64}, "heart and soft tissue alternating every slice",
                         [=](std::int64_t, std::int64_t, std::int64_t z) {
                           return z % 2 == 0 ? heart : soft;
                         });
    case PhantomKind::bright_voxel:
      return make_stress(o, cube, "one bone voxel at (16, 16, 16) in air",
                         [=](std::int64_t x, std::int64_t y, std::int64_t z) {
                           return x == 16 && y == 16 && z == 16 ? bone : air;
                         });
    case PhantomKind::nonfinite:
      return make_stress(
          o, cube,
          "soft tissue with NaN at (8, 8, 8) and along x = 4, y = 4, +Inf at (16, 16, 16), "
          "-Inf at (24, 24, 24)",
          [=](std::int64_t x, std::int64_t y, std::int64_t z) {
            constexpr float nan = std::numeric_limits<float>::quiet_NaN();
            constexpr float inf = std::numeric_limits<float>::infinity();
            if ((x == 8 && y == 8 && z == 8) || (x == 4 && y == 4)) return nan;
            if (x == 16 && y == 16 && z == 16) return inf;
            if (x == 24 && y == 24 && z == 24) return -inf;
            return soft;
          });
  }
  throw InputError("phantom", "unknown phantom kind " +
                                  std::to_string(static_cast<int>(o.kind)));
}

SlothGeometry sloth_geometry(int scale) {
  check_scale(scale);
  const SlothModel& m = sloth_model();
  const dvec3 extent(double(sloth_dims.x), double(sloth_dims.y), double(sloth_dims.z));
  auto fit = [&](Box b) {
    b.lo = glm::clamp(b.lo, dvec3(0.0), extent) * double(scale);
    b.hi = glm::clamp(b.hi, dvec3(0.0), extent) * double(scale);
    return b;
  };
  SlothGeometry g;
  g.body = fit(m.body_box);
  g.heart = fit(Box{m.heart.lo, m.heart.hi});
  g.chest = fit(m.chest_box);
  g.middle = g.body;
  const double third = (g.body.hi.y - g.body.lo.y) / 3.0;
  g.middle.lo.y = g.body.lo.y + third;
  g.middle.hi.y = g.body.lo.y + 2.0 * third;
  return g;
}

}  // namespace vplane::datasets
