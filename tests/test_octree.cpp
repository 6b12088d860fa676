// The octree and the level-of-detail pyramid against brute force, on seeded
// random volumes with awkward dims (37x21x18, 5x3x70, 19x33x9 with NaN and
// Inf voxels), spacings other than 1, leaf sizes 1, 4 and 8 and random
// transfer functions (several classes with ramps, some with zero-opacity
// parts). Every comparison states its tolerance: node ranges, class
// presence and pyramid values are exact (==), node means relative 1e-9,
// octree leaf means against pyramid values relative 1e-6. Each sweep
// prints its first 8 mismatches; VPLANE_SHOW_ALL=1 prints them all.
#include <gtest/gtest.h>

#include <algorithm>
#include <cmath>
#include <cstdint>
#include <cstdio>
#include <cstdlib>
#include <limits>
#include <map>
#include <memory>
#include <random>
#include <set>
#include <sstream>
#include <stdexcept>
#include <string>
#include <vector>

#include <glm/geometric.hpp>
#include <glm/vec3.hpp>

#include "datasets/transfer_function.h"
#include "datasets/volume.h"
#include "octree/octree.h"
#include "octree/pyramid.h"

using namespace vplane;
using datasets::Dims;
using datasets::TransferFunction;
using datasets::Volume;
using octree::NodeRef;
using octree::Octree;
using octree::Pyramid;

namespace {

constexpr double inf = std::numeric_limits<double>::infinity();
constexpr float finf = std::numeric_limits<float>::infinity();

// Collects mismatches of a long brute-force sweep: the first few are
// printed in full, the rest only counted (one gtest failure per sweep).
class Failures {
 public:
  explicit Failures(std::string what) : what_(std::move(what)) {}
  ~Failures() { EXPECT_EQ(count_, 0) << count_ << " mismatches in " << what_; }
  template <class F>
  void check(bool ok, F&& describe) {
    if (ok) return;
    static const bool all = std::getenv("VPLANE_SHOW_ALL") != nullptr;
    if (++count_ <= 8 || all) ADD_FAILURE() << what_ << ": " << describe();
  }
  int count() const { return count_; }

 private:
  std::string what_;
  int count_ = 0;
};

std::string str(const NodeRef& n) {
  std::ostringstream s;
  s << "node L" << n.level << " (" << n.x << ", " << n.y << ", " << n.z << ")";
  return s.str();
}
std::string str(const glm::dvec3& v) {
  char buf[128];
  std::snprintf(buf, sizeof buf, "(%.17g, %.17g, %.17g)", v.x, v.y, v.z);
  return buf;
}

std::int64_t ceil_div(std::int64_t a, std::int64_t b) { return (a + b - 1) / b; }

// ---- volumes ----------------------------------------------------------------

// A smooth field (so that node ranges are narrow and classes vary across
// the volume) plus noise, a constant slab at -20 (outside every class), and
// optionally values quantised to halves (they then land exactly on class
// ends and ramp points) and a few NaN / Inf voxels.
std::shared_ptr<Volume> make_volume(Dims d, glm::dvec3 sp, std::uint64_t seed, bool quantise, bool bad_voxels) {
  std::mt19937_64 rng(seed);
  std::uniform_real_distribution<double> ph(0.0, 6.283), noise(-1.0, 1.0);
  const double p0 = ph(rng), p1 = ph(rng), p2 = ph(rng);
  auto v = std::make_shared<Volume>(d, 0.0f, sp);
  for (std::int64_t z = 0; z < d.z; ++z)
    for (std::int64_t y = 0; y < d.y; ++y)
      for (std::int64_t x = 0; x < d.x; ++x) {
        double f = 50.0 + 35.0 * std::sin(0.29 * x + 0.21 * y + p0) * std::cos(0.17 * z + 0.11 * x + p1) +
                   8.0 * std::sin(0.4 * y + 0.3 * z + p2) + noise(rng);
        if (x < std::max<std::int64_t>(1, d.x / 3) && z < d.z / 2) f = -20.0;
        if (quantise) f = std::round(f * 2.0) / 2.0;
        v->at(x, y, z) = static_cast<float>(f);
      }
  if (bad_voxels) {
    std::uniform_int_distribution<std::int64_t> X(0, d.x - 1), Y(0, d.y - 1), Z(0, d.z - 1);
    const float nan = std::numeric_limits<float>::quiet_NaN();
    for (int i = 0; i < 5; ++i) v->at(X(rng), Y(rng), Z(rng)) = nan;
    v->at(X(rng), Y(rng), Z(rng)) = finf;
    v->at(X(rng), Y(rng), Z(rng)) = -finf;
    // A NaN block: with leaf 1 some leaves have no finite voxel at all.
    for (int z = 2; z < 4; ++z)
      for (int y = 5; y < 7; ++y)
        for (int x = 10; x < 12; ++x) v->at(x, y, z) = nan;
  }
  return v;
}

struct Case {
  const char* name;
  std::shared_ptr<Volume> vol;
};

const std::vector<Case>& volumes() {
  static const std::vector<Case> cases = {
      {"37x21x18", make_volume({37, 21, 18}, {1.0, 1.5, 0.75}, 11, true, false)},
      {"5x3x70", make_volume({5, 3, 70}, {2.0, 0.5, 1.25}, 12, false, false)},
      {"19x33x9+nan", make_volume({19, 33, 9}, {0.75, 1.0, 1.5}, 13, true, true)},
  };
  return cases;
}

const int leaf_sizes[] = {1, 4, 8};

// ---- transfer functions -----------------------------------------------------

std::string num(double v) {
  char buf[64];
  std::snprintf(buf, sizeof buf, "%.17g", v);
  return buf;
}

// Several classes with integer ends in [-5, 105] (gaps between them, some
// adjacent), ramps of 1-4 points on half-integer values with opacities
// that are zero with probability 0.4, and now and then a class that is
// transparent throughout.
std::string random_tf_json(std::uint64_t seed) {
  std::mt19937_64 rng(seed);
  const int n = std::uniform_int_distribution<int>(3, 5)(rng);
  std::set<int> ends;
  while (static_cast<int>(ends.size()) < 2 * n) ends.insert(std::uniform_int_distribution<int>(-5, 105)(rng));
  std::vector<int> b(ends.begin(), ends.end());
  for (int i = 0; i + 1 < n; ++i)
    if (std::uniform_real_distribution<double>(0, 1)(rng) < 0.3) b[2 * i + 1] = b[2 * i + 2];
  std::string s = "{\"unit_distance\": 1.0, \"classes\": [";
  for (int i = 0; i < n; ++i) {
    const int lo = b[2 * i], hi = b[2 * i + 1];
    const int slots = 2 * (hi - lo) + 1;  // values lo, lo + 0.5, ..., hi
    const int m = std::min(slots, std::uniform_int_distribution<int>(1, 4)(rng));
    std::set<int> ks;
    while (static_cast<int>(ks.size()) < m) ks.insert(std::uniform_int_distribution<int>(0, slots - 1)(rng));
    const bool dark = std::uniform_real_distribution<double>(0, 1)(rng) < 0.25;
    s += std::string(i ? ", " : "") + "{\"name\": \"c" + std::to_string(i) + "\", \"range\": [" + num(lo) + ", " +
         num(hi) + "], \"color\": [0.5, 0.5, 0.5], \"opacity\": [";
    bool first = true;
    for (int k : ks) {
      double a = std::uniform_int_distribution<int>(1, 100)(rng) / 100.0;
      if (dark || std::uniform_real_distribution<double>(0, 1)(rng) < 0.4) a = 0.0;
      s += std::string(first ? "" : ", ") + "[" + num(lo + 0.5 * k) + ", " + num(a) + "]";
      first = false;
    }
    s += "]}";
  }
  return s + "]}";
}

const std::vector<TransferFunction>& tfs() {
  static const std::vector<TransferFunction> t = {
      TransferFunction::parse(random_tf_json(101), "tf0"),
      TransferFunction::parse(random_tf_json(202), "tf1"),
      TransferFunction::parse(random_tf_json(303), "tf2"),
  };
  return t;
}

// ---- brute force ------------------------------------------------------------

struct NodeStats {
  std::int64_t lo[3], hi[3];  // voxel box, clipped
  float min = finf, max = -finf, smin = finf, smax = -finf;
  double sum = 0.0;
  std::int64_t finite = 0;
  bool nonfinite = false;
};

// Every node of every level, straight from the voxels.
struct Brute {
  int leaf = 0;
  std::vector<Dims> dims;
  std::vector<std::vector<NodeStats>> nodes;

  const NodeStats& at(const NodeRef& n) const {
    const Dims& d = dims[static_cast<std::size_t>(n.level)];
    return nodes[static_cast<std::size_t>(n.level)][static_cast<std::size_t>((n.z * d.y + n.y) * d.x + n.x)];
  }
  // The node's voxels may be visible under tf (of one of `classes` when
  // given; an out-of-range class holds nothing). Non-finite voxels count
  // as "may be visible".
  bool visible(const NodeRef& n, const TransferFunction& tf, const std::vector<int>& classes = {}) const {
    const NodeStats& s = at(n);
    if (s.nonfinite) return true;
    if (classes.empty()) {
      for (int c = 0; c < tf.class_count(); ++c)
        if (tf.class_visible(c, s.smin, s.smax)) return true;
      return false;
    }
    for (int c : classes)
      if (c >= 0 && c < tf.class_count() && tf.class_visible(c, s.smin, s.smax)) return true;
    return false;
  }
};

Brute brute(const Volume& v, int leaf) {
  Brute b;
  b.leaf = leaf;
  const Dims& vd = v.dims();
  const std::int64_t n[3] = {vd.x, vd.y, vd.z};
  for (int level = 0;; ++level) {
    const std::int64_t span = std::int64_t{leaf} << level;
    Dims ld{ceil_div(vd.x, span), ceil_div(vd.y, span), ceil_div(vd.z, span)};
    b.dims.push_back(ld);
    std::vector<NodeStats> st(static_cast<std::size_t>(ld.count()));
    for (std::int64_t k = 0; k < ld.z; ++k)
      for (std::int64_t j = 0; j < ld.y; ++j)
        for (std::int64_t i = 0; i < ld.x; ++i) {
          NodeStats& s = st[static_cast<std::size_t>((k * ld.y + j) * ld.x + i)];
          const std::int64_t c[3] = {i, j, k};
          std::int64_t dlo[3], dhi[3];
          for (int a = 0; a < 3; ++a) {
            s.lo[a] = c[a] * span;
            s.hi[a] = std::min((c[a] + 1) * span, n[a]);
            dlo[a] = std::max<std::int64_t>(s.lo[a] - 1, 0);
            dhi[a] = std::min(s.hi[a] + 1, n[a]);
          }
          for (std::int64_t z = dlo[2]; z < dhi[2]; ++z)
            for (std::int64_t y = dlo[1]; y < dhi[1]; ++y)
              for (std::int64_t x = dlo[0]; x < dhi[0]; ++x) {
                const float val = v.at(x, y, z);
                if (!std::isfinite(val)) {
                  s.nonfinite = true;
                  continue;
                }
                s.smin = std::min(s.smin, val);
                s.smax = std::max(s.smax, val);
                const bool inner = x >= s.lo[0] && x < s.hi[0] && y >= s.lo[1] && y < s.hi[1] && z >= s.lo[2] &&
                                   z < s.hi[2];
                if (inner) {
                  s.min = std::min(s.min, val);
                  s.max = std::max(s.max, val);
                  s.sum += val;
                  ++s.finite;
                }
              }
        }
    b.nodes.push_back(std::move(st));
    if (ld.count() == 1) break;
  }
  return b;
}

const Brute& brute_for(std::size_t vi, int leaf) {
  static std::map<std::pair<std::size_t, int>, Brute> cache;
  auto it = cache.find({vi, leaf});
  if (it == cache.end()) it = cache.emplace(std::make_pair(vi, leaf), brute(*volumes()[vi].vol, leaf)).first;
  return it->second;
}

template <class F>
void for_each_node(const Octree& t, F&& f) {
  for (int l = 0; l < t.levels(); ++l) {
    const Dims d = t.nodes(l);
    for (std::int64_t z = 0; z < d.z; ++z)
      for (std::int64_t y = 0; y < d.y; ++y)
        for (std::int64_t x = 0; x < d.x; ++x) f(NodeRef{l, x, y, z});
  }
}

// The world region of sample positions that belong to a node (header:
// u = p / spacing - 0.5 clamped to the volume, leaf floor(u) / leaf),
// restricted to the volume [0, dims * spacing): per axis [plo, phi).
void node_region(const Volume& v, const NodeStats& s, double plo[3], double phi[3]) {
  const std::int64_t n[3] = {v.dims().x, v.dims().y, v.dims().z};
  for (int a = 0; a < 3; ++a) {
    const double sp = v.spacing()[a];
    plo[a] = s.lo[a] == 0 ? 0.0 : (double(s.lo[a]) + 0.5) * sp;
    phi[a] = s.hi[a] >= n[a] ? double(n[a]) * sp : (double(s.hi[a]) + 0.5) * sp;
  }
}
bool region_overlaps(const Volume& v, const NodeStats& s, const glm::dvec3& lo, const glm::dvec3& hi) {
  double plo[3], phi[3];
  node_region(v, s, plo, phi);
  for (int a = 0; a < 3; ++a)
    if (!(plo[a] <= hi[a] && phi[a] > lo[a])) return false;
  return true;
}
bool region_inside(const Volume& v, const NodeStats& s, const glm::dvec3& lo, const glm::dvec3& hi) {
  double plo[3], phi[3];
  node_region(v, s, plo, phi);
  for (int a = 0; a < 3; ++a)
    if (!(plo[a] >= lo[a] && phi[a] <= hi[a])) return false;
  return true;
}

// ---- 1. node statistics -----------------------------------------------------

TEST(Octree, ShapeAndAccessors) {
  for (std::size_t vi = 0; vi < volumes().size(); ++vi)
    for (int leaf : leaf_sizes) {
      SCOPED_TRACE(std::string(volumes()[vi].name) + " leaf " + std::to_string(leaf));
      const Volume& v = *volumes()[vi].vol;
      Octree t(volumes()[vi].vol, tfs()[0], leaf);
      const Brute& b = brute_for(vi, leaf);
      EXPECT_EQ(&t.volume(), &v);
      EXPECT_EQ(t.leaf(), leaf);
      EXPECT_EQ(t.class_count(), tfs()[0].class_count());
      ASSERT_EQ(t.levels(), static_cast<int>(b.dims.size()));
      EXPECT_EQ(t.nodes(t.levels() - 1), (Dims{1, 1, 1}));
      std::size_t count = 0;
      for (int l = 0; l < t.levels(); ++l) {
        EXPECT_EQ(t.nodes(l), b.dims[static_cast<std::size_t>(l)]) << "level " << l;
        count += static_cast<std::size_t>(b.dims[static_cast<std::size_t>(l)].count());
      }
      EXPECT_EQ(t.node_count(), count);
      EXPECT_GT(t.bytes(), count * 4 * sizeof(float));
      EXPECT_GE(t.build_seconds(), 0.0);
      Failures f("voxel_box");
      for_each_node(t, [&](const NodeRef& n) {
        std::int64_t lo[3], hi[3];
        t.voxel_box(n, lo, hi);
        const NodeStats& s = b.at(n);
        for (int a = 0; a < 3; ++a)
          f.check(lo[a] == s.lo[a] && hi[a] == s.hi[a], [&] { return str(n) + " axis " + std::to_string(a); });
      });
    }
}

TEST(Octree, NodeStatisticsMatchBruteForce) {
  for (std::size_t vi = 0; vi < volumes().size(); ++vi)
    for (int leaf : leaf_sizes) {
      const std::string where = std::string(volumes()[vi].name) + " leaf " + std::to_string(leaf);
      Octree t(volumes()[vi].vol, tfs()[0], leaf);
      const Brute& b = brute_for(vi, leaf);
      ASSERT_EQ(t.levels(), static_cast<int>(b.dims.size())) << where;
      Failures f("node statistics, " + where);
      int empty_nodes = 0, nonfinite_nodes = 0;
      for_each_node(t, [&](const NodeRef& n) {
        const NodeStats& s = b.at(n);
        if (s.finite > 0) {
          f.check(t.min(n) == s.min, [&] { return str(n) + " min " + num(t.min(n)) + " != " + num(s.min); });
          f.check(t.max(n) == s.max, [&] { return str(n) + " max " + num(t.max(n)) + " != " + num(s.max); });
          const double mean = s.sum / double(s.finite);
          f.check(std::abs(t.mean(n) - mean) <= 1e-9 * std::max(std::abs(mean), 1e-3),
                  [&] { return str(n) + " mean " + num(t.mean(n)) + " != " + num(mean); });
        } else {
          ++empty_nodes;
          f.check(t.min(n) > t.max(n), [&] { return str(n) + " has no finite voxel but min <= max"; });
        }
        f.check(t.sampled_min(n) == s.smin,
                [&] { return str(n) + " sampled_min " + num(t.sampled_min(n)) + " != " + num(s.smin); });
        f.check(t.sampled_max(n) == s.smax,
                [&] { return str(n) + " sampled_max " + num(t.sampled_max(n)) + " != " + num(s.smax); });
        f.check(t.non_finite(n) == s.nonfinite, [&] { return str(n) + " non_finite"; });
        nonfinite_nodes += s.nonfinite;
      });
      // The NaN volume exercises both cases it is there for.
      if (vi == 2) {
        EXPECT_GT(nonfinite_nodes, 0) << where;
        if (leaf == 1) {
          EXPECT_GT(empty_nodes, 0) << where;
        }
      }
    }
}

// Class presence and transparency of every node under `tf`, by brute force.
void expect_classes(const Octree& t, const Brute& b, const TransferFunction& tf, const std::string& where,
                    int* transparent_leaves = nullptr, int* visible_leaves = nullptr) {
  Failures f("classes, " + where);
  ASSERT_EQ(t.class_count(), tf.class_count()) << where;
  for_each_node(t, [&](const NodeRef& n) {
    const NodeStats& s = b.at(n);
    bool any = false;
    for (int c = 0; c < tf.class_count(); ++c) {
      const bool want = tf.class_visible(c, s.smin, s.smax);
      any |= want;
      f.check(t.holds(n, c) == want, [&] { return str(n) + " holds(" + std::to_string(c) + ")"; });
    }
    f.check(!t.holds(n, -1) && !t.holds(n, tf.class_count()), [&] { return str(n) + " holds an invalid class"; });
    const bool transparent = !any && !s.nonfinite;
    f.check(t.transparent(n) == transparent, [&] { return str(n) + " transparent"; });
    if (n.level == 0 && transparent_leaves) ++(transparent ? *transparent_leaves : *visible_leaves);
  });
}

TEST(Octree, ClassesAndTransparencyMatchBruteForce) {
  int transparent = 0, visible = 0;
  for (std::size_t vi = 0; vi < volumes().size(); ++vi)
    for (int leaf : leaf_sizes)
      for (std::size_t ti = 0; ti < tfs().size(); ++ti) {
        const std::string where = std::string(volumes()[vi].name) + " leaf " + std::to_string(leaf) + " tf" +
                                  std::to_string(ti);
        Octree t(volumes()[vi].vol, tfs()[ti], leaf);
        expect_classes(t, brute_for(vi, leaf), tfs()[ti], where, &transparent, &visible);
      }
  // Not vacuous: the functions leave both kinds of leaves.
  EXPECT_GT(transparent, 1000);
  EXPECT_GT(visible, 1000);
}

// ---- 2. reclassification ----------------------------------------------------

TEST(Octree, SetTransferFunctionEqualsFreshBuild) {
  for (std::size_t vi = 0; vi < volumes().size(); ++vi)
    for (int leaf : leaf_sizes)
      for (std::size_t t1 = 0; t1 < tfs().size(); ++t1)
        for (std::size_t t2 = 0; t2 < tfs().size(); ++t2) {
          if (t1 == t2) continue;
          const std::string where = std::string(volumes()[vi].name) + " leaf " + std::to_string(leaf) + " tf" +
                                    std::to_string(t1) + " -> tf" + std::to_string(t2);
          Octree re(volumes()[vi].vol, tfs()[t1], leaf);
          re.set_transfer_function(tfs()[t2]);
          const Octree fresh(volumes()[vi].vol, tfs()[t2], leaf);
          ASSERT_EQ(re.class_count(), fresh.class_count()) << where;
          ASSERT_EQ(re.levels(), fresh.levels()) << where;
          Failures f("set_transfer_function, " + where);
          for_each_node(fresh, [&](const NodeRef& n) {
            f.check(re.transparent(n) == fresh.transparent(n), [&] { return str(n) + " transparent"; });
            for (int c = -1; c <= fresh.class_count(); ++c)
              f.check(re.holds(n, c) == fresh.holds(n, c), [&] { return str(n) + " class " + std::to_string(c); });
            f.check(re.sampled_min(n) == fresh.sampled_min(n) && re.sampled_max(n) == fresh.sampled_max(n) &&
                        re.mean(n) == fresh.mean(n),
                    [&] { return str(n) + " ranges changed"; });
          });
          expect_classes(re, brute_for(vi, leaf), tfs()[t2], where);
        }
}

// ---- positions --------------------------------------------------------------

TEST(Octree, LeafAtAndLeafSpread) {
  std::mt19937_64 rng(7);
  for (std::size_t vi = 0; vi < volumes().size(); ++vi)
    for (int leaf : leaf_sizes) {
      const Volume& v = *volumes()[vi].vol;
      Octree t(volumes()[vi].vol, tfs()[1], leaf);
      const Brute& b = brute_for(vi, leaf);
      const std::int64_t n[3] = {v.dims().x, v.dims().y, v.dims().z};
      Failures f(std::string("leaf_at, ") + volumes()[vi].name + " leaf " + std::to_string(leaf));
      for (int i = 0; i < 3000; ++i) {
        glm::dvec3 p;
        for (int a = 0; a < 3; ++a) {
          const double e = double(n[a]) * v.spacing()[a];
          p[a] = std::uniform_real_distribution<double>(-0.3 * e, 1.3 * e)(rng);
          // Exactly on voxel centres (leaf boundaries among them) now and then.
          if (i % 3 == 0)
            p[a] = (double(std::uniform_int_distribution<std::int64_t>(-1, n[a])(rng)) + 0.5) * v.spacing()[a];
        }
        std::int64_t want[3];
        for (int a = 0; a < 3; ++a) {
          const double u = p[a] / v.spacing()[a] - 0.5;
          const std::int64_t vox = u <= 0.0 ? 0 : std::min<std::int64_t>(std::int64_t(std::floor(u)), n[a] - 1);
          want[a] = vox / leaf;
        }
        const NodeRef got = t.leaf_at(p);
        f.check(got.level == 0 && got.x == want[0] && got.y == want[1] && got.z == want[2],
                [&] { return "leaf_at" + str(p) + " = " + str(got); });
        const NodeStats& s = b.at({0, want[0], want[1], want[2]});
        float spread = 0.0f;
        if (s.smax >= s.smin) spread = s.smax - s.smin;
        f.check(t.leaf_spread(p) == spread, [&] { return "leaf_spread" + str(p) + " = " + num(t.leaf_spread(p)); });
      }
    }
}

// ---- 3. and 4. the ray cursor -----------------------------------------------

struct Ray {
  glm::dvec3 origin, dir;
  double t0, t1;      // walk from t0 to t1 (past the box)
  double step_max;    // increments in (0, step_max]; exact: always step_max
  bool exact = false;
};

// Random rays through (or near, or from inside) the volume's box.
std::vector<Ray> make_rays(const Volume& v, std::uint64_t seed, int count) {
  std::mt19937_64 rng(seed);
  std::uniform_real_distribution<double> U(0.0, 1.0);
  std::normal_distribution<double> N(0.0, 1.0);
  const std::int64_t n[3] = {v.dims().x, v.dims().y, v.dims().z};
  const glm::dvec3 sp = v.spacing();
  const glm::dvec3 E(double(n[0]) * sp.x, double(n[1]) * sp.y, double(n[2]) * sp.z);
  const glm::dvec3 C = 0.5 * E;
  const double diag = glm::length(E);
  const double min_sp = std::min({sp.x, sp.y, sp.z});
  std::vector<Ray> rays;
  for (int i = 0; i < count; ++i) {
    Ray r;
    const int kind = i % 5;
    if (kind == 4) {
      // Exactly axis-aligned, origin on voxel centres (so on leaf faces),
      // steps of a quarter voxel: positions land exactly on node faces.
      const int axis = std::uniform_int_distribution<int>(0, 2)(rng);
      const double sign = U(rng) < 0.5 ? -1.0 : 1.0;
      for (int a = 0; a < 3; ++a)
        r.origin[a] = (double(std::uniform_int_distribution<std::int64_t>(0, n[a] - 1)(rng)) + 0.5) * sp[a];
      if (U(rng) < 0.5) r.origin[axis] = sign > 0 ? -2.0 * sp[axis] : E[axis] + 2.0 * sp[axis];
      r.dir = glm::dvec3(0.0);
      r.dir[axis] = sign;
      r.t0 = 0.0;
      r.t1 = E[axis] + 5.0 * sp[axis];
      r.step_max = 0.25 * sp[axis];
      r.exact = true;
      rays.push_back(r);
      continue;
    }
    glm::dvec3 d(N(rng), N(rng), N(rng));
    const double shape = U(rng);
    if (shape < 0.2) {  // axis-aligned (either sign)
      const int axis = std::uniform_int_distribution<int>(0, 2)(rng);
      d = glm::dvec3(0.0);
      d[axis] = U(rng) < 0.5 ? -1.0 : 1.0;
    } else if (shape < 0.4) {  // one zero component
      d[std::uniform_int_distribution<int>(0, 2)(rng)] = 0.0;
    }
    if (glm::length(d) == 0.0) d = glm::dvec3(1.0, -1.0, 0.5);
    d = glm::normalize(d) * (U(rng) < 0.3 ? 0.5 + 1.5 * U(rng) : 1.0);  // not always unit length
    if (kind <= 1) {
      // From outside, aimed at a point in (or just around) the box.
      glm::dvec3 u(N(rng), N(rng), N(rng));
      r.origin = C + glm::normalize(u) * diag * (0.6 + U(rng));
      const glm::dvec3 target(E.x * (-0.1 + 1.2 * U(rng)), E.y * (-0.1 + 1.2 * U(rng)), E.z * (-0.1 + 1.2 * U(rng)));
      if (shape >= 0.4 && glm::length(target - r.origin) > 0.0)
        d = glm::normalize(target - r.origin) * glm::length(d);
    } else if (kind == 2) {
      // From outside, any direction (often missing the box).
      glm::dvec3 u(N(rng), N(rng), N(rng));
      r.origin = C + glm::normalize(u) * diag * (0.6 + U(rng));
    } else {
      // From inside.
      r.origin = glm::dvec3(E.x * U(rng), E.y * U(rng), E.z * U(rng));
    }
    r.dir = d;
    const double len = glm::length(d);
    r.t0 = kind == 3 && U(rng) < 0.5 ? -0.5 * diag / len : 0.0;
    r.t1 = (glm::length(r.origin - C) + diag) / len;
    r.step_max = 0.4 * min_sp / len;
    rays.push_back(r);
  }
  return rays;
}

// The leaf tables the cursor checks read: per leaf, "may be visible" under
// the function (or of one of the classes).
std::vector<char> visible_leaves(const Brute& b, const TransferFunction& tf, const std::vector<int>& classes) {
  const Dims& d = b.dims[0];
  std::vector<char> vis(static_cast<std::size_t>(d.count()));
  for (std::int64_t z = 0; z < d.z; ++z)
    for (std::int64_t y = 0; y < d.y; ++y)
      for (std::int64_t x = 0; x < d.x; ++x)
        vis[static_cast<std::size_t>((z * d.y + y) * d.x + x)] = b.visible({0, x, y, z}, tf, classes);
  return vis;
}

struct WalkCounts {
  long skipped = 0, sampled = 0, calls = 0, rays = 0;
};

// Emulates the renderer: walks t from t0 in small random increments to
// past the box, asks next(t) whenever t reaches the end of the current
// span, and checks that every skipped position lies in a leaf that cannot
// be visible (brute force). With `expect_skip_all` the first answer must be
// a = +inf; with `expect_skip_none` no position may be skipped.
void walk(const Octree& t, const Brute& b, const std::vector<char>& vis, const Ray& r,
          const std::vector<int>* classes, std::mt19937_64& rng, Failures& f, WalkCounts& wc,
          bool expect_skip_all = false, bool expect_skip_none = false, double until = inf) {
  Octree::RayCursor cur(t, r.origin, r.dir, classes);
  const Dims& nb = b.dims[0];
  // Between two calls the ray crosses at least one leaf face, and it
  // crosses each face at most once.
  const long max_calls = nb.x + nb.y + nb.z + 2;
  long calls = 0;
  Octree::RayCursor::Span span{-inf, -inf};
  std::uniform_real_distribution<double> U(0.0, 1.0);
  auto what = [&](double at) {
    return "ray o=" + str(r.origin) + " d=" + str(r.dir) + " t=" + num(at) + " span [" + num(span.a) + ", " +
           num(span.b) + ")";
  };
  ++wc.rays;
  // A walk given `until` stops there, as the renderer's short walks do.
  for (double at = r.t0; at <= std::min(r.t1, until);) {
    if (at >= span.b) {
      const double prev_b = span.b;
      span = cur.next(at, until);
      ++calls;
      ++wc.calls;
      if (until < inf) {
        // Ended early at `until` at most: the same start as a cursor that
        // finds the whole span, and an end between until and that one's.
        const Octree::RayCursor::Span whole = Octree::RayCursor(t, r.origin, r.dir, classes).next(at);
        f.check(span.a == whole.a && span.b <= whole.b && (span.b >= until || span.b == whole.b),
                [&] { return "until " + num(until) + ": whole span [" + num(whole.a) + ", " + num(whole.b) + "): " + what(at); });
      }
      f.check(span.a >= at, [&] { return "a < t: " + what(at); });
      f.check(span.b >= span.a && (span.a == inf || span.b > span.a), [&] { return "bad span: " + what(at); });
      f.check(span.b > prev_b || span.b == inf, [&] { return "no progress: " + what(at); });
      if (expect_skip_all) f.check(span.a == inf, [&] { return "visible span under an all-transparent tf: " + what(at); });
      if (calls > max_calls) {
        f.check(false, [&] { return "too many calls: " + what(at); });
        return;
      }
      if (!(at < span.b)) return;  // reported above; avoid looping
    }
    if (at < span.a) {
      ++wc.skipped;
      const glm::dvec3 p = r.origin + at * r.dir;
      const NodeRef l = t.leaf_at(p);
      const bool visible = vis[static_cast<std::size_t>((l.z * nb.y + l.y) * nb.x + l.x)] != 0;
      f.check(!visible, [&] { return "skipped a visible " + str(l) + " at p=" + str(p) + ": " + what(at); });
      f.check(!expect_skip_none, [&] { return "skipped under an all-visible tf: " + what(at); });
    } else {
      ++wc.sampled;
    }
    double step = r.exact ? r.step_max : r.step_max * U(rng);
    if (!r.exact && U(rng) < 0.03) step = 0.0;  // the same t again (non-decreasing is allowed)
    if (!r.exact && U(rng) < 0.01) step = r.step_max * 30.0 * U(rng);  // a long stride
    at += step;
  }
}

TEST(RayCursor, SkipsOnlyTransparentLeaves) {
  WalkCounts wc;
  for (std::size_t vi = 0; vi < volumes().size(); ++vi)
    for (int leaf : leaf_sizes)
      for (std::size_t ti = 0; ti < tfs().size(); ++ti) {
        const std::string where = std::string(volumes()[vi].name) + " leaf " + std::to_string(leaf) + " tf" +
                                  std::to_string(ti);
        const Octree t(volumes()[vi].vol, tfs()[ti], leaf);
        const Brute& b = brute_for(vi, leaf);
        const auto vis = visible_leaves(b, tfs()[ti], {});
        std::mt19937_64 rng(1000 + 17 * vi + 5 * static_cast<std::uint64_t>(leaf) + ti);
        Failures f("cursor, " + where);
        const std::vector<int> none;  // an empty list: the plain cursor
        int i = 0;
        for (const Ray& r : make_rays(*volumes()[vi].vol, rng(), 150)) {
          // Every third ray a short walk's cursor: spans may end at `until`.
          const double until = i % 3 == 1 ? r.t0 + (r.t1 - r.t0) * std::uniform_real_distribution<double>(0.0, 1.0)(rng) : inf;
          walk(t, b, vis, r, i++ % 7 == 0 ? &none : nullptr, rng, f, wc, false, false, until);
        }
      }
  EXPECT_GT(wc.skipped, 100000);
  EXPECT_GT(wc.sampled, 100000);
  std::printf("cursor: %ld rays, %ld calls, %ld positions skipped, %ld sampled\n", wc.rays, wc.calls, wc.skipped,
              wc.sampled);
}

TEST(RayCursor, SelectiveSkipsLeavesWithoutTheClasses) {
  WalkCounts wc;
  for (std::size_t vi = 0; vi < volumes().size(); ++vi)
    for (int leaf : leaf_sizes)
      for (std::size_t ti = 0; ti < tfs().size(); ++ti) {
        const TransferFunction& tf = tfs()[ti];
        const int k = tf.class_count();
        const std::vector<std::vector<int>> lists = {{0}, {k - 1}, {1, k - 1}, {k + 3}, {-1, 1}};
        const Octree t(volumes()[vi].vol, tf, leaf);
        const Brute& b = brute_for(vi, leaf);
        std::mt19937_64 rng(5000 + 17 * vi + 5 * static_cast<std::uint64_t>(leaf) + ti);
        for (const auto& classes : lists) {
          std::string where = std::string(volumes()[vi].name) + " leaf " + std::to_string(leaf) + " tf" +
                              std::to_string(ti) + " classes {";
          for (int c : classes) {
            where += ' ';
            where += std::to_string(c);
          }
          Failures f("selective cursor, " + where + " }");
          const auto vis = visible_leaves(b, tf, classes);
          for (const Ray& r : make_rays(*volumes()[vi].vol, rng(), 40)) walk(t, b, vis, r, &classes, rng, f, wc);
        }
      }
  EXPECT_GT(wc.skipped, 100000);
  EXPECT_GT(wc.sampled, 10000);
}

TEST(RayCursor, AllTransparentSkipsEverythingAllVisibleNothing) {
  const TransferFunction dark = TransferFunction::parse(
      R"({"classes": [
        {"name": "a", "range": [-100, 40], "color": [1, 1, 1], "opacity": [[-100, 0], [40, 0]]},
        {"name": "b", "range": [40, 200], "color": [1, 1, 1], "opacity": [[60, 0]]}]})",
      "dark");
  const TransferFunction none = TransferFunction::parse(R"({"classes": []})", "none");
  const TransferFunction bright = TransferFunction::parse(
      R"({"classes": [{"name": "all", "range": [-1e6, 1e6], "color": [1, 1, 1], "opacity": [[0, 0.5]]}]})",
      "bright");
  WalkCounts wc;
  for (std::size_t vi = 0; vi < 2; ++vi)  // the finite volumes
    for (int leaf : leaf_sizes) {
      const std::string where = std::string(volumes()[vi].name) + " leaf " + std::to_string(leaf);
      const Brute& b = brute_for(vi, leaf);
      const auto rays = make_rays(*volumes()[vi].vol, 77 + vi, 100);
      std::mt19937_64 rng(99);
      for (const TransferFunction* tf : {&dark, &none}) {
        const Octree t(volumes()[vi].vol, *tf, leaf);
        Failures f("all-transparent, " + where);
        for_each_node(t, [&](const NodeRef& n) { f.check(t.transparent(n), [&] { return str(n); }); });
        const auto vis = visible_leaves(b, *tf, {});
        for (const Ray& r : rays) {
          Octree::RayCursor cur(t, r.origin, r.dir);
          const auto s = cur.next(r.t0);
          f.check(s.a == inf && s.b == inf, [&] { return "first span [" + num(s.a) + ", " + num(s.b) + ")"; });
          walk(t, b, vis, r, nullptr, rng, f, wc, true, false);
        }
      }
      // Everything visible: nothing is skipped, with or without classes.
      const Octree t(volumes()[vi].vol, bright, leaf);
      Failures f("all-visible, " + where);
      for_each_node(t, [&](const NodeRef& n) { f.check(!t.transparent(n) && t.holds(n, 0), [&] { return str(n); }); });
      const auto vis = visible_leaves(b, bright, {});
      const std::vector<int> cls = {0};
      for (const Ray& r : rays) {
        walk(t, b, vis, r, nullptr, rng, f, wc, false, true);
        walk(t, b, vis, r, &cls, rng, f, wc, false, true);
      }
    }
  // A default cursor samples everything.
  Octree::RayCursor idle;
  const auto s = idle.next(2.5);
  EXPECT_EQ(s.a, 2.5);
  EXPECT_EQ(s.b, inf);
}

// ---- 5. region queries ------------------------------------------------------

TEST(Octree, QueryMatchesBruteForceOverLeaves) {
  std::mt19937_64 rng(31337);
  std::uniform_real_distribution<double> U(0.0, 1.0);
  long reported = 0, answers = 0, empty_outside = 0;
  for (std::size_t vi = 0; vi < volumes().size(); ++vi)
    for (int leaf : leaf_sizes)
      for (std::size_t ti = 0; ti < tfs().size(); ++ti) {
        const Volume& v = *volumes()[vi].vol;
        const TransferFunction& tf = tfs()[ti];
        const Octree t(volumes()[vi].vol, tf, leaf);
        const Brute& b = brute_for(vi, leaf);
        const Dims nb = b.dims[0];
        const glm::dvec3 E(double(v.dims().x) * v.spacing().x, double(v.dims().y) * v.spacing().y,
                           double(v.dims().z) * v.spacing().z);
        const int k = tf.class_count();
        const std::vector<std::vector<int>> lists = {{}, {0}, {1, k - 1}, {k + 1}};
        const std::string where = std::string(volumes()[vi].name) + " leaf " + std::to_string(leaf) + " tf" +
                                  std::to_string(ti);
        Failures f("query, " + where);
        for (int q = 0; q < 60; ++q) {
          glm::dvec3 lo, hi;
          bool outside = false;
          if (q == 0) {
            lo = glm::dvec3(-1.0);
            hi = E + 1.0;
          } else if (q == 1) {
            lo = glm::dvec3(-inf);
            hi = glm::dvec3(inf);
          } else if (q < 12) {
            // Wholly outside the volume on one axis (touching its far face
            // counts as outside: the volume is [0, dims * spacing)).
            for (int a = 0; a < 3; ++a) {
              lo[a] = E[a] * (-0.2 + 1.4 * U(rng));
              hi[a] = lo[a] + E[a] * U(rng);
            }
            const int a = q % 3;
            if (q % 2) {
              hi[a] = -E[a] * 0.3 * U(rng) - 1e-9;
              lo[a] = hi[a] - E[a] * U(rng);
            } else {
              lo[a] = q % 4 == 0 ? E[a] : E[a] * (1.0 + 0.3 * U(rng));
              hi[a] = lo[a] + E[a] * U(rng);
            }
            outside = true;
          } else {
            for (int a = 0; a < 3; ++a) {
              lo[a] = E[a] * (-0.2 + 1.2 * U(rng));
              hi[a] = lo[a] + E[a] * (q % 10 == 0 ? 0.0 : 0.7 * U(rng));  // points now and then
              if (q % 7 == 0) {  // on node faces exactly
                lo[a] = (std::floor(lo[a] / v.spacing()[a]) + 0.5) * v.spacing()[a];
                hi[a] = (std::floor(hi[a] / v.spacing()[a]) + 0.5) * v.spacing()[a];
              }
            }
          }
          for (const auto& classes : lists) {
            const auto got = t.query(lo, hi, classes);
            ++answers;
            reported += static_cast<long>(got.size());
            auto box = [&] { return "box " + str(lo) + " - " + str(hi) + " classes " + std::to_string(classes.size()); };
            if (outside) {
              f.check(got.empty(), [&] { return box() + ": outside the volume, yet " + std::to_string(got.size()) +
                                                " nodes"; });
              empty_outside += got.empty();
            }
            // Every reported node overlaps the box, may be visible, is
            // whole inside the box unless a leaf, and is the coarsest such;
            // no leaf is reported twice.
            std::vector<int> cover(static_cast<std::size_t>(nb.count()), 0);
            for (const NodeRef& n : got) {
              if (n.level < 0 || n.level >= t.levels() || n.x < 0 || n.y < 0 || n.z < 0 ||
                  n.x >= b.dims[static_cast<std::size_t>(n.level)].x ||
                  n.y >= b.dims[static_cast<std::size_t>(n.level)].y ||
                  n.z >= b.dims[static_cast<std::size_t>(n.level)].z) {
                f.check(false, [&] { return box() + ": invalid " + str(n); });
                continue;
              }
              const NodeStats& s = b.at(n);
              f.check(region_overlaps(v, s, lo, hi), [&] { return box() + ": " + str(n) + " does not overlap"; });
              f.check(b.visible(n, tf, classes), [&] { return box() + ": " + str(n) + " cannot be visible"; });
              f.check(n.level == 0 || region_inside(v, s, lo, hi),
                      [&] { return box() + ": " + str(n) + " is cut by the box but not split"; });
              if (n.level + 1 < t.levels()) {
                const NodeRef parent{n.level + 1, n.x / 2, n.y / 2, n.z / 2};
                f.check(!region_inside(v, b.at(parent), lo, hi),
                        [&] { return box() + ": " + str(n) + " reported though its parent is inside the box"; });
              }
              const std::int64_t w = std::int64_t{1} << n.level;
              for (std::int64_t z = n.z * w; z < std::min((n.z + 1) * w, nb.z); ++z)
                for (std::int64_t y = n.y * w; y < std::min((n.y + 1) * w, nb.y); ++y)
                  for (std::int64_t x = n.x * w; x < std::min((n.x + 1) * w, nb.x); ++x)
                    ++cover[static_cast<std::size_t>((z * nb.y + y) * nb.x + x)];
            }
            // Every leaf that overlaps the box and may be visible is covered.
            for (std::int64_t z = 0; z < nb.z; ++z)
              for (std::int64_t y = 0; y < nb.y; ++y)
                for (std::int64_t x = 0; x < nb.x; ++x) {
                  const NodeRef l{0, x, y, z};
                  const int c = cover[static_cast<std::size_t>((z * nb.y + y) * nb.x + x)];
                  f.check(c <= 1, [&] { return box() + ": " + str(l) + " reported " + std::to_string(c) + " times"; });
                  if (b.visible(l, tf, classes) && region_overlaps(v, b.at(l), lo, hi))
                    f.check(c == 1, [&] { return box() + ": visible " + str(l) + " in the box is missing"; });
                }
          }
        }
      }
  EXPECT_GT(reported, 10000);
  EXPECT_GT(empty_outside, 0);
  std::printf("query: %ld answers, %ld nodes reported\n", answers, reported);
}

// ---- 6. the pyramid ---------------------------------------------------------

TEST(Pyramid, LevelsAreBlockMeans) {
  for (std::size_t vi = 0; vi < 2; ++vi) {  // the finite volumes
    const auto& vol = volumes()[vi].vol;
    const Volume& v0 = *vol;
    const std::int64_t n[3] = {v0.dims().x, v0.dims().y, v0.dims().z};
    for (int top : {0, 1, 3, 7}) {
      SCOPED_TRACE(std::string(volumes()[vi].name) + " top " + std::to_string(top));
      const Pyramid p(vol, top);
      ASSERT_EQ(p.levels(), top + 1);
      EXPECT_EQ(p.level(0).get(), vol.get());
      EXPECT_GE(p.build_seconds(), 0.0);
      std::size_t bytes = 0;
      Failures f(std::string("pyramid, ") + volumes()[vi].name + " top " + std::to_string(top));
      for (int l = 1; l <= top; ++l) {
        const Volume& c = *p.level(l);
        const std::int64_t s = std::int64_t{1} << l;
        ASSERT_EQ(c.dims(), (Dims{ceil_div(n[0], s), ceil_div(n[1], s), ceil_div(n[2], s)})) << "level " << l;
        EXPECT_EQ(c.spacing(), v0.spacing() * double(s)) << "level " << l;
        bytes += c.size() * sizeof(float);
        for (std::int64_t k = 0; k < c.dims().z; ++k)
          for (std::int64_t j = 0; j < c.dims().y; ++j)
            for (std::int64_t i = 0; i < c.dims().x; ++i) {
              double sum = 0.0;
              std::int64_t cnt = 0;
              for (std::int64_t z = k * s; z < std::min((k + 1) * s, n[2]); ++z)
                for (std::int64_t y = j * s; y < std::min((j + 1) * s, n[1]); ++y)
                  for (std::int64_t x = i * s; x < std::min((i + 1) * s, n[0]); ++x) {
                    sum += double(v0.at(x, y, z));
                    ++cnt;
                  }
              const float want = static_cast<float>(sum / double(cnt));
              f.check(c.at(i, j, k) == want, [&] {
                return "level " + std::to_string(l) + " (" + std::to_string(i) + ", " + std::to_string(j) + ", " +
                       std::to_string(k) + ") = " + num(c.at(i, j, k)) + ", want " + num(want);
              });
            }
      }
      EXPECT_EQ(p.bytes(), bytes);
      if (top == 0) {
        EXPECT_EQ(p.bytes(), 0u);
      }
    }
  }
}

TEST(Pyramid, MatchesOctreeLeafMeans) {
  for (std::size_t vi = 0; vi < 2; ++vi) {
    const auto& vol = volumes()[vi].vol;
    const Pyramid p(vol, 3);
    for (int l = 0; l <= 3; ++l) {
      const Octree t(vol, tfs()[0], 1 << l);
      const Volume& c = *p.level(l);
      ASSERT_EQ(t.nodes(0), c.dims()) << volumes()[vi].name << " level " << l;
      Failures f(std::string("pyramid vs octree, ") + volumes()[vi].name + " level " + std::to_string(l));
      for (std::int64_t k = 0; k < c.dims().z; ++k)
        for (std::int64_t j = 0; j < c.dims().y; ++j)
          for (std::int64_t i = 0; i < c.dims().x; ++i) {
            const double m = t.mean({0, i, j, k}), pv = c.at(i, j, k);
            f.check(std::abs(m - pv) <= 1e-6 * std::max(std::abs(m), 1.0),
                    [&] { return "leaf (" + std::to_string(i) + ", " + std::to_string(j) + ", " + std::to_string(k) +
                                 ") mean " + num(m) + " vs " + num(pv); });
          }
    }
  }
}

TEST(Pyramid, BadArgumentsThrow) {
  const auto& vol = volumes()[1].vol;
  EXPECT_THROW(Pyramid(nullptr, 1), std::invalid_argument);
  EXPECT_THROW(Pyramid(std::make_shared<Volume>(), 1), std::invalid_argument);
  EXPECT_THROW(Pyramid(std::make_shared<Volume>(Dims{0, 4, 4}), 1), std::invalid_argument);
  EXPECT_THROW(Pyramid(vol, -1), std::invalid_argument);
  EXPECT_THROW(Pyramid(vol, 17), std::invalid_argument);
  const Pyramid deep(vol, 16);  // the upper levels are 1x1x1
  EXPECT_EQ(deep.levels(), 17);
  EXPECT_EQ(deep.level(16)->dims(), (Dims{1, 1, 1}));
}

TEST(Octree, BadArgumentsThrow) {
  const auto& vol = volumes()[1].vol;
  const TransferFunction& tf = tfs()[0];
  EXPECT_THROW(Octree(nullptr, tf), std::invalid_argument);
  EXPECT_THROW(Octree(std::make_shared<Volume>(), tf), std::invalid_argument);
  EXPECT_THROW(Octree(vol, tf, 0), std::invalid_argument);
  EXPECT_THROW(Octree(vol, tf, -8), std::invalid_argument);
  EXPECT_THROW(Octree(vol, tf, 1025), std::invalid_argument);
  const Octree one(vol, tf, 1024);  // one leaf is the root
  EXPECT_EQ(one.levels(), 1);
  EXPECT_EQ(one.node_count(), 1u);
}

}  // namespace
