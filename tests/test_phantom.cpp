// The phantom generator: sloth dims, anatomy proportions, value-range
// separability of its materials, determinism, thread-count independence and
// the defining property of every stress phantom.
#include <gtest/gtest.h>

#include <algorithm>
#include <array>
#include <atomic>
#include <cmath>
#include <cstring>
#include <limits>
#include <mutex>
#include <vector>

#include <tbb/global_control.h>

#include "datasets/error.h"
#include "datasets/materials.h"
#include "datasets/phantom.h"

using namespace vplane::datasets;

namespace {

bool in_range(Material m, float v) {
  const MaterialInfo& mi = material_info(m);
  return v >= mi.range_lo && v < mi.range_hi;
}

bool same_bits(const Volume& a, const Volume& b) {
  return a.dims() == b.dims() &&
         std::memcmp(a.data().data(), b.data().data(), a.size() * sizeof(float)) == 0;
}

std::array<double, material_count> fractions(const LabelVolume& labels) {
  std::array<double, material_count> f{};
  for (std::uint8_t l : labels.data()) f[l] += 1.0;
  for (double& x : f) x /= double(labels.size());
  return f;
}

// Per material: voxels whose 26 neighbours all share their label, and how
// many of those have a value inside the material's class range.
struct Interior {
  std::array<std::size_t, material_count> count{}, in_range{};
};

Interior interior_stats(const Phantom& p) {
  Interior s;
  const Dims d = p.labels.dims();
  for (std::int64_t z = 1; z + 1 < d.z; ++z)
    for (std::int64_t y = 1; y + 1 < d.y; ++y)
      for (std::int64_t x = 1; x + 1 < d.x; ++x) {
        const std::uint8_t l = p.labels.at(x, y, z);
        bool interior = true;
        for (int dz = -1; dz <= 1 && interior; ++dz)
          for (int dy = -1; dy <= 1 && interior; ++dy)
            for (int dx = -1; dx <= 1 && interior; ++dx)
              interior = p.labels.at(x + dx, y + dy, z + dz) == l;
        if (!interior) continue;
        ++s.count[l];
        if (in_range(Material(l), p.volume.at(x, y, z))) ++s.in_range[l];
      }
  return s;
}

// The seed-1 scale-1 sloth, built once for the tests that only read it.
// Its progress calls are recorded and checked for order and overlap.
struct SlothRun {
  Phantom phantom;
  std::vector<double> progress;
  bool overlapping_calls = false;
};

const SlothRun& sloth() {
  static const SlothRun run = [] {
    SlothRun r;
    std::atomic<int> inside{0};
    PhantomOptions o;
    o.progress = [&](double f) {
      if (inside.fetch_add(1) != 0) r.overlapping_calls = true;
      r.progress.push_back(f);
      inside.fetch_sub(1);
    };
    r.phantom = make_phantom(o);
    return r;
  }();
  return run;
}

Phantom make(PhantomKind kind, bool labels = true) {
  PhantomOptions o;
  o.kind = kind;
  o.labels = labels;
  return make_phantom(o);
}

bool box_inside(const Box& b, const Dims& d) {
  return b.lo.x >= 0 && b.lo.y >= 0 && b.lo.z >= 0 && b.hi.x <= double(d.x) &&
         b.hi.y <= double(d.y) && b.hi.z <= double(d.z) && b.lo.x < b.hi.x &&
         b.lo.y < b.hi.y && b.lo.z < b.hi.z;
}

bool voxel_in(const Box& b, std::int64_t x, std::int64_t y, std::int64_t z) {
  return x + 0.5 > b.lo.x && x + 0.5 < b.hi.x && y + 0.5 > b.lo.y && y + 0.5 < b.hi.y &&
         z + 0.5 > b.lo.z && z + 0.5 < b.hi.z;
}

}  // namespace

TEST(PhantomKinds, NamesRoundTrip) {
  const auto names = phantom_kind_names();
  ASSERT_EQ(names.size(), 9u);
  EXPECT_EQ(names[0], "sloth");
  EXPECT_EQ(names[2], "opaque-block");
  for (std::size_t i = 0; i < names.size(); ++i) {
    const auto kind = phantom_kind_from_name(names[i]);
    ASSERT_TRUE(kind.has_value()) << names[i];
    EXPECT_EQ(static_cast<std::size_t>(*kind), i);
    EXPECT_EQ(phantom_kind_name(*kind), names[i]);
  }
  EXPECT_FALSE(phantom_kind_from_name("opaque_block").has_value());
  EXPECT_FALSE(phantom_kind_from_name("").has_value());
}

TEST(Sloth, DimsAtScaleOne) {
  const Phantom& p = sloth().phantom;
  EXPECT_EQ(p.volume.dims(), (Dims{128, 197, 128}));
  EXPECT_EQ(p.labels.dims(), p.volume.dims());
  EXPECT_DOUBLE_EQ(p.volume.spacing().x, 1.0);
  EXPECT_FALSE(p.description.empty());
  const ValueRange r = value_range(p.volume);
  EXPECT_EQ(r.non_finite, 0u);
}

TEST(Sloth, ProgressIsMonotoneAndSerialised) {
  const SlothRun& r = sloth();
  ASSERT_GE(r.progress.size(), 2u);
  EXPECT_DOUBLE_EQ(r.progress.front(), 0.0);
  EXPECT_DOUBLE_EQ(r.progress.back(), 1.0);
  EXPECT_TRUE(std::is_sorted(r.progress.begin(), r.progress.end()));
  EXPECT_FALSE(r.overlapping_calls);
}

TEST(Sloth, MaterialFractions) {
  // Measured at scale 1, seed 1 (share of all voxels): air 0.8552,
  // skin 0.0442, fat 0.0344, soft 0.0506, lung 0.00567, heart 0.00075,
  // bone 0.0092 (about 6.5% of the body). Bounds are +-30% of those.
  struct Bound {
    Material m;
    double lo, hi;
  };
  const Bound bounds[] = {
      {Material::air, 0.60, 0.99},     {Material::skin, 0.031, 0.057},
      {Material::fat, 0.024, 0.045},   {Material::soft, 0.035, 0.066},
      {Material::lung, 0.0040, 0.0074}, {Material::heart, 0.00052, 0.00098},
      {Material::bone, 0.0064, 0.012},
  };
  const auto f = fractions(sloth().phantom.labels);
  for (const Bound& b : bounds) {
    const double x = f[static_cast<int>(b.m)];
    EXPECT_GE(x, b.lo) << material_info(b.m).name;
    EXPECT_LE(x, b.hi) << material_info(b.m).name;
  }
  EXPECT_GT(f[int(Material::air)], 0.5);
  EXPECT_LT(f[int(Material::heart)], 0.01);
  EXPECT_GT(f[int(Material::bone)], f[int(Material::heart)]);
}

TEST(Sloth, MaterialsSeparableByValueRange) {
  // The contract is 95% of each material's interior voxels inside its own
  // class range; measured 100% for every material, so < 99% is a regression.
  const Interior s = interior_stats(sloth().phantom);
  for (int m = 0; m < material_count; ++m) {
    const auto name = material_info(Material(m)).name;
    ASSERT_GE(s.count[m], 1000u) << name << ": too few interior voxels to judge";
    EXPECT_GE(double(s.in_range[m]) / double(s.count[m]), 0.99) << name;
  }
}

TEST(Sloth, LayersUnderTheBack) {
  // Along +z through the middle of the trunk: air, skin and fat at least
  // 3 voxels each, then muscle, then the spine.
  const LabelVolume& l = sloth().phantom.labels;
  std::vector<Material> run;
  std::vector<int> length;
  for (std::int64_t z = 0; z < l.dims().z && run.size() < 5; ++z) {
    const Material m = Material(l.at(64, 90, z));
    if (run.empty() || run.back() != m) {
      run.push_back(m);
      length.push_back(0);
    }
    ++length.back();
  }
  ASSERT_EQ(run.size(), 5u);
  EXPECT_EQ(run[0], Material::air);
  EXPECT_EQ(run[1], Material::skin);
  EXPECT_EQ(run[2], Material::fat);
  EXPECT_EQ(run[3], Material::soft);
  EXPECT_EQ(run[4], Material::bone);
  EXPECT_GE(length[1], 3);
  EXPECT_GE(length[2], 3);
}

TEST(Sloth, HeartLiesInFrontOfTheSpine) {
  const LabelVolume& l = sloth().phantom.labels;
  const Box h = sloth_geometry().heart;
  const auto x = std::int64_t((h.lo.x + h.hi.x) / 2), y = std::int64_t((h.lo.y + h.hi.y) / 2);
  std::int64_t first_bone = -1, first_heart = -1;
  for (std::int64_t z = 0; z < l.dims().z; ++z) {
    const Material m = Material(l.at(x, y, z));
    if (m == Material::bone && first_bone < 0) first_bone = z;
    if (m == Material::heart && first_heart < 0) first_heart = z;
  }
  ASSERT_GE(first_bone, 0);
  ASSERT_GE(first_heart, 0);
  EXPECT_LT(first_bone, first_heart);
  // About 14-18 voxels across.
  for (double extent : {h.hi.x - h.lo.x, h.hi.y - h.lo.y, h.hi.z - h.lo.z}) {
    EXPECT_GE(extent, 13.0);
    EXPECT_LE(extent, 19.0);
  }
}

TEST(Sloth, NoiseIsMildAndAirIsClean) {
  // Air far from the body is exactly -1000 (a sparse .vdb leaves it
  // inactive); inside the body, soft tissue holds its nominal value plus the
  // noise alone.
  const Phantom& p = sloth().phantom;
  const Volume& v = p.volume;
  for (std::int64_t z = 0; z < 20; ++z)
    for (std::int64_t y = 0; y < v.dims().y; y += 7)
      for (std::int64_t x = 0; x < v.dims().x; x += 5) ASSERT_EQ(v.at(x, y, z), -1000.0f);
  double sum = 0.0, sum2 = 0.0;
  std::size_t n = 0;
  const auto soft = static_cast<std::uint8_t>(Material::soft);
  for (std::int64_t z = 1; z + 1 < v.dims().z; ++z)
    for (std::int64_t y = 1; y + 1 < v.dims().y; ++y)
      for (std::int64_t x = 1; x + 1 < v.dims().x; ++x) {
        bool interior = true;
        for (int d = -1; d <= 1 && interior; d += 2)
          interior = p.labels.at(x + d, y, z) == soft && p.labels.at(x, y + d, z) == soft &&
                     p.labels.at(x, y, z + d) == soft;
        if (!interior || p.labels.at(x, y, z) != soft) continue;
        const double e = double(v.at(x, y, z)) - double(material_info(Material::soft).nominal);
        sum += e;
        sum2 += e * e;
        ++n;
      }
  ASSERT_GT(n, 1000u);
  const double mean = sum / double(n), sd = std::sqrt(sum2 / double(n) - mean * mean);
  EXPECT_NEAR(mean, 0.0, 1.0);
  EXPECT_GT(sd, 7.0);
  EXPECT_LT(sd, 9.0);
}

TEST(Sloth, GeometryBoxes) {
  const Phantom& p = sloth().phantom;
  const LabelVolume& l = p.labels;
  const SlothGeometry g = sloth_geometry();
  for (const Box* b : {&g.body, &g.heart, &g.middle, &g.chest})
    EXPECT_TRUE(box_inside(*b, l.dims()));
  const double third = (g.body.hi.y - g.body.lo.y) / 3.0;
  EXPECT_NEAR(g.middle.lo.y, g.body.lo.y + third, 1e-9);
  EXPECT_NEAR(g.middle.hi.y, g.body.hi.y - third, 1e-9);
  EXPECT_EQ(g.middle.lo.x, g.body.lo.x);
  EXPECT_EQ(g.middle.hi.z, g.body.hi.z);

  std::size_t heart_total = 0, heart_in_box = 0, box_voxels = 0, body_outside = 0,
              lung_total = 0, lung_in_chest = 0;
  const Dims d = l.dims();
  for (std::int64_t z = 0; z < d.z; ++z)
    for (std::int64_t y = 0; y < d.y; ++y)
      for (std::int64_t x = 0; x < d.x; ++x) {
        const Material m = Material(l.at(x, y, z));
        const bool in_heart_box = voxel_in(g.heart, x, y, z);
        if (in_heart_box) ++box_voxels;
        if (m == Material::heart) {
          ++heart_total;
          if (in_heart_box) ++heart_in_box;
        }
        if (m == Material::lung) {
          ++lung_total;
          if (voxel_in(g.chest, x, y, z)) ++lung_in_chest;
        }
        if (m != Material::air && !voxel_in(g.body, x, y, z)) ++body_outside;
      }
  EXPECT_EQ(body_outside, 0u);
  EXPECT_EQ(heart_in_box, heart_total);
  EXPECT_EQ(lung_in_chest, lung_total);
  // Measured 63.5%: the heart is a superellipsoid that fills its box well.
  EXPECT_GT(double(heart_in_box) / double(box_voxels), 0.5);
}

TEST(Sloth, GeometryScales) {
  const SlothGeometry a = sloth_geometry(1), b = sloth_geometry(3);
  EXPECT_DOUBLE_EQ(b.heart.lo.x, 3.0 * a.heart.lo.x);
  EXPECT_DOUBLE_EQ(b.body.hi.y, 3.0 * a.body.hi.y);
  EXPECT_DOUBLE_EQ(b.chest.hi.z, 3.0 * a.chest.hi.z);
}

TEST(Sloth, SeedChangesOnlyTheNoise) {
  PhantomOptions o;
  o.seed = 2;
  const Phantom other = make_phantom(o);
  const Phantom& base = sloth().phantom;
  EXPECT_EQ(other.labels.data(), base.labels.data());
  EXPECT_FALSE(same_bits(other.volume, base.volume));
  // Two noise samples apart at most (each bounded by 2 * sqrt(3) * 8).
  float worst = 0.0f;
  for (std::size_t i = 0; i < base.volume.size(); ++i)
    worst = std::max(worst, std::abs(other.volume.data()[i] - base.volume.data()[i]));
  EXPECT_LT(worst, 56.0f);
}

TEST(Sloth, DeterministicForAnyThreadCount) {
  PhantomOptions o;
  o.labels = false;
  Phantom one, two;
  {
    tbb::global_control limit(tbb::global_control::max_allowed_parallelism, 1);
    one = make_phantom(o);
  }
  {
    tbb::global_control limit(tbb::global_control::max_allowed_parallelism, 2);
    two = make_phantom(o);
  }
  EXPECT_TRUE(one.labels.empty());
  EXPECT_TRUE(same_bits(one.volume, two.volume));
  // Same seed as the shared run, which also carried labels.
  EXPECT_TRUE(same_bits(one.volume, sloth().phantom.volume));
}

TEST(Sloth, ScaleTwo) {
  PhantomOptions o;
  o.scale = 2;
  const Phantom p = make_phantom(o);
  EXPECT_EQ(p.volume.dims(), (Dims{256, 394, 256}));
  EXPECT_EQ(p.labels.dims(), p.volume.dims());
  // Same anatomy, finer sampling: fractions agree with scale 1 closely.
  const auto f1 = fractions(sloth().phantom.labels), f2 = fractions(p.labels);
  for (int m = 0; m < material_count; ++m)
    EXPECT_NEAR(f2[m], f1[m], 0.05 * f1[m]) << material_info(Material(m)).name;
}

TEST(Phantom, ScaleOutOfRangeThrows) {
  for (int scale : {0, -1, 9}) {
    for (PhantomKind kind : {PhantomKind::sloth, PhantomKind::empty}) {
      PhantomOptions o;
      o.kind = kind;
      o.scale = scale;
      EXPECT_THROW(make_phantom(o), InputError) << scale;
    }
    EXPECT_THROW(sloth_geometry(scale), InputError) << scale;
  }
}

TEST(Stress, EveryKindHasDescriptionAndLabels) {
  for (std::string_view name : phantom_kind_names()) {
    const PhantomKind kind = *phantom_kind_from_name(name);
    if (kind == PhantomKind::sloth) continue;
    const Phantom p = make(kind);
    EXPECT_FALSE(p.description.empty()) << name;
    EXPECT_EQ(p.labels.dims(), p.volume.dims()) << name;
    EXPECT_TRUE(make(kind, false).labels.empty()) << name;
    // Labels follow the values (non-finite voxels count as soft).
    for (std::size_t i = 0; i < p.volume.size(); ++i) {
      const float v = p.volume.data()[i];
      if (std::isfinite(v)) {
        ASSERT_TRUE(in_range(Material(p.labels.data()[i]), v)) << name << " voxel " << i;
      }
    }
  }
}

TEST(Stress, Empty) {
  const Phantom p = make(PhantomKind::empty);
  EXPECT_EQ(p.volume.dims(), (Dims{32, 32, 32}));
  for (float v : p.volume.data()) ASSERT_LT(v, -900.0f);
}

TEST(Stress, OpaqueBlock) {
  const Phantom p = make(PhantomKind::opaque_block);
  std::size_t bone = 0;
  for (float v : p.volume.data()) {
    if (in_range(Material::bone, v)) ++bone;
    else ASSERT_TRUE(in_range(Material::air, v));
  }
  EXPECT_EQ(bone, 16u * 16u * 16u);
  EXPECT_TRUE(in_range(Material::bone, p.volume.at(16, 16, 16)));
  EXPECT_TRUE(in_range(Material::air, p.volume.at(0, 0, 0)));
}

TEST(Stress, Fog) {
  const Phantom p = make(PhantomKind::fog);
  EXPECT_GE(p.volume.dims().z, 2048);
  for (float v : p.volume.data()) {
    ASSERT_TRUE(std::isfinite(v));
    ASSERT_TRUE(in_range(Material::lung, v));
  }
}

TEST(Stress, ThinSheet) {
  const Phantom p = make(PhantomKind::thin_sheet);
  const Dims d = p.volume.dims();
  for (std::int64_t y = 0; y < d.y; ++y)
    for (std::int64_t x = 0; x < d.x; ++x) {
      int bone = 0;
      for (std::int64_t z = 0; z < d.z; ++z) {
        const float v = p.volume.at(x, y, z);
        if (in_range(Material::bone, v)) {
          ++bone;
          EXPECT_EQ(z, 16);
        } else {
          ASSERT_TRUE(in_range(Material::air, v));
        }
      }
      ASSERT_EQ(bone, 1);
    }
}

TEST(Stress, Slabs) {
  const Phantom p = make(PhantomKind::slabs);
  const Dims d = p.volume.dims();
  // Every column is the same stack of bone and air runs, 1 or 2 voxels each.
  std::vector<bool> stack;
  for (std::int64_t z = 0; z < d.z; ++z) {
    const float v = p.volume.at(0, 0, z);
    ASSERT_TRUE(in_range(Material::bone, v) || in_range(Material::air, v));
    stack.push_back(in_range(Material::bone, v));
    for (std::int64_t y = 0; y < d.y; ++y)
      for (std::int64_t x = 0; x < d.x; ++x) ASSERT_EQ(p.volume.at(x, y, z), v);
  }
  int runs = 0, bone_runs = 0;
  for (std::size_t z = 0; z < stack.size();) {
    std::size_t end = z;
    while (end < stack.size() && stack[end] == stack[z]) ++end;
    const std::size_t len = end - z;
    if (end < stack.size()) {  // the last run may be cut short by the volume's end
      EXPECT_TRUE(len == 1 || len == 2) << "run at z = " << z;
    }
    ++runs;
    if (stack[z]) ++bone_runs;
    z = end;
  }
  EXPECT_GE(runs, 20);
  EXPECT_GE(bone_runs, 10);
}

TEST(Stress, Alternating) {
  const Phantom p = make(PhantomKind::alternating);
  const Dims d = p.volume.dims();
  EXPECT_GE(d.z, 32);
  for (std::int64_t z = 0; z < d.z; ++z)
    for (std::int64_t y = 0; y < d.y; ++y)
      for (std::int64_t x = 0; x < d.x; ++x)
        ASSERT_TRUE(in_range(z % 2 == 0 ? Material::heart : Material::soft, p.volume.at(x, y, z)))
            << z;
}

TEST(Stress, BrightVoxel) {
  const Phantom p = make(PhantomKind::bright_voxel);
  std::size_t bone = 0;
  for (float v : p.volume.data()) {
    if (in_range(Material::bone, v)) ++bone;
    else ASSERT_TRUE(in_range(Material::air, v));
  }
  EXPECT_EQ(bone, 1u);
  EXPECT_TRUE(in_range(Material::bone, p.volume.at(16, 16, 16)));
}

TEST(Stress, NonFinite) {
  const Phantom p = make(PhantomKind::nonfinite);
  const Volume& v = p.volume;
  EXPECT_TRUE(std::isnan(v.at(8, 8, 8)));
  EXPECT_TRUE(std::isinf(v.at(16, 16, 16)) && v.at(16, 16, 16) > 0);
  EXPECT_TRUE(std::isinf(v.at(24, 24, 24)) && v.at(24, 24, 24) < 0);
  for (std::int64_t z = 0; z < v.dims().z; ++z) EXPECT_TRUE(std::isnan(v.at(4, 4, z)));
  const ValueRange r = value_range(v);
  EXPECT_EQ(r.non_finite, 3u + std::size_t(v.dims().z));
  EXPECT_TRUE(in_range(Material::soft, r.min));
  EXPECT_TRUE(in_range(Material::soft, r.max));
}
