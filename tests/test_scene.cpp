// Cameras and the shared sampler: rays where they should be, trilinear
// interpolation, depth keys across levels, opacity correction and edits,
// and empty-space skipping that changes no sample.
#include <gtest/gtest.h>

#include <algorithm>
#include <array>
#include <cmath>
#include <random>

#include <glm/geometric.hpp>

#include "datasets/transfer_function.h"
#include "engine/compositor.h"
#include "engine/scene.h"

using namespace vplane;

namespace {

std::shared_ptr<datasets::Volume> random_body(std::uint64_t seed, datasets::Dims d = {12, 10, 40}) {
  auto v = std::make_shared<datasets::Volume>(d, -1000.0f);
  std::mt19937_64 rng(seed);
  std::uniform_real_distribution<float> u(-100.0f, 1200.0f);
  for (std::int64_t z = d.z / 8; z < d.z - d.z / 8; ++z)
    for (std::int64_t y = d.y / 5; y < d.y; ++y)
      for (std::int64_t x = 0; x < d.x * 3 / 4; ++x) v->at(x, y, z) = u(rng);
  return v;
}

engine::Scene axis_scene(std::shared_ptr<const datasets::Volume> v, engine::SceneOptions o = {}) {
  return engine::Scene(engine::Camera::ortho_z(v->dims(), v->spacing()), {{v, 1, "full"}},
                       datasets::TransferFunction::sloth_default(), o);
}

}  // namespace

TEST(Camera, OrthoZLooksDownVoxelColumnsWithTheHeadUp) {
  const engine::Camera c = engine::Camera::ortho_z({4, 5, 6}, glm::dvec3(1.0, 2.0, 0.5));
  EXPECT_EQ(c.width(), 4);
  EXPECT_EQ(c.height(), 5);
  EXPECT_DOUBLE_EQ(c.voxel(), 0.5);
  const engine::Ray r = c.ray(1, 0);  // top row = highest y
  EXPECT_DOUBLE_EQ(r.origin.x, 1.5);
  EXPECT_DOUBLE_EQ(r.origin.y, 4.5 * 2.0);
  EXPECT_DOUBLE_EQ(r.t0, 0.0);
  EXPECT_DOUBLE_EQ(r.t1, 3.0);
  EXPECT_EQ(r.dir, glm::dvec3(0, 0, 1));
}

TEST(Camera, OrthoAndPerspectiveCentreRaysPassThroughTheCentre) {
  const datasets::Dims d{20, 30, 40};
  const glm::dvec3 centre(10.0, 15.0, 20.0);
  const auto o = engine::Camera::ortho(d, glm::dvec3(1.0), glm::dvec3(1, 1, 1), glm::dvec3(0, 1, 0), 33, 33);
  const engine::Ray r = o.ray(16, 16);
  ASSERT_TRUE(r.hits());
  EXPECT_NEAR(glm::length(glm::cross(centre - r.origin, r.dir)), 0.0, 1e-9);
  EXPECT_NEAR(glm::length(r.dir), 1.0, 1e-12);
  // Every ray of an ortho camera is parallel; corners of a zoomed-out view miss.
  EXPECT_EQ(o.ray(0, 0).dir, r.dir);
  const auto p = engine::Camera::perspective(d, glm::dvec3(1.0), glm::dvec3(10, 15, -60), centre, glm::dvec3(0, 1, 0),
                                             30.0, 41, 41);
  const engine::Ray q = p.ray(20, 20);
  ASSERT_TRUE(q.hits());
  EXPECT_NEAR(q.t0, 60.0, 1e-9);
  EXPECT_NEAR(q.t1, 100.0, 1e-9);
  EXPECT_NEAR(glm::length(glm::cross(centre - q.origin, q.dir)), 0.0, 1e-9);
  EXPECT_FALSE(p.ray(0, 0).hits() && p.ray(0, 0).t1 - p.ray(0, 0).t0 > 40.0);
  EXPECT_THROW(engine::Camera::ortho(d, glm::dvec3(1.0), glm::dvec3(0, 1, 0), glm::dvec3(0, 1, 0), 8, 8),
               std::invalid_argument);
  EXPECT_THROW(engine::Camera::ortho(d, glm::dvec3(1.0), glm::dvec3(0, 0, 1), glm::dvec3(0, 1, 0), 0, 8),
               std::invalid_argument);
}

TEST(Scene, TrilinearIsExactForLinearFieldsAndVoxelCentres) {
  auto v = std::make_shared<datasets::Volume>(datasets::Dims{6, 7, 8}, 0.0f, glm::dvec3(1.0, 2.0, 0.5));
  for (std::int64_t z = 0; z < 8; ++z)
    for (std::int64_t y = 0; y < 7; ++y)
      for (std::int64_t x = 0; x < 6; ++x) v->at(x, y, z) = float(3 * x - 2 * y + 5 * z);
  const engine::Scene s = axis_scene(v);
  std::mt19937_64 rng(7);
  std::uniform_real_distribution<double> ux(0.5, 5.5), uy(1.0, 13.0), uz(0.25, 3.75);
  for (int i = 0; i < 200; ++i) {
    const glm::dvec3 p(ux(rng), uy(rng), uz(rng));
    const glm::dvec3 u = p / glm::dvec3(1.0, 2.0, 0.5) - 0.5;
    EXPECT_NEAR(s.interpolate(0, p), 3 * u.x - 2 * u.y + 5 * u.z, 1e-4);
  }
  EXPECT_EQ(s.interpolate(0, glm::dvec3(2.5, 3.0, 1.25)), v->at(2, 1, 2));
}

TEST(Scene, AxisWalkClassifiesEveryVoxelCentreWithCorrectedOpacity) {
  auto v = random_body(1);
  engine::SceneOptions o;
  o.shading.enabled = false;
  o.termination = 0.0;
  o.step = 0.5;  // two samples a voxel
  const engine::Scene s = axis_scene(v, o);
  const auto tf = datasets::TransferFunction::sloth_default();
  engine::SceneState st;
  for (int px = 0; px < s.width(); ++px) {
    std::vector<engine::Sample> out;
    engine::Counters c;
    const engine::RayEnd e = s.walk(st, px, 3, 0, 0.0, out, c);
    EXPECT_FALSE(e.terminated);
    for (std::size_t i = 1; i < out.size(); ++i) EXPECT_LT(out[i - 1].id, out[i].id);
    for (const auto& a : out) {
      const double z = (a.id + 0.5) * 0.5;
      const float val = s.interpolate(0, glm::dvec3(px + 0.5, (s.height() - 1 - 3) + 0.5, z));
      const auto l = tf.lookup(val);
      ASSERT_GE(l.class_id, 0);
      EXPECT_EQ(a.class_id, l.class_id);
      EXPECT_EQ(a.opacity, double(float(engine::correct_opacity(l.opacity, 0.5))));
      EXPECT_EQ(a.colour, l.colour);
    }
  }
}

TEST(Scene, BrickSkippingChangesNoSampleAndTakesFewer) {
  auto v = random_body(2, {40, 36, 64});
  for (int brick : {0, 4, 8, 16}) {
    engine::SceneOptions a, b;
    a.brick = 0;
    b.brick = brick;
    // Bit for bit with the six-lookup gradients on both sides (the bricks'
    // gradients agree to float rounding: GradientBricksEqualCentralDifferences).
    b.gradient_bricks = false;
    const engine::Scene sa = axis_scene(v, a), sb = axis_scene(v, b);
    const auto ortho = [&](const engine::SceneOptions& o) {
      return engine::Scene(engine::Camera::ortho(v->dims(), v->spacing(), glm::dvec3(0.3, -0.4, 1.0), glm::dvec3(0, 1, 0), 48, 40),
                           {{v, 1, "full"}}, datasets::TransferFunction::sloth_default(), o);
    };
    const engine::Scene oa = ortho(a), ob = ortho(b);
    for (const auto& pair : {std::array<const engine::Scene*, 2>{&sa, &sb}, std::array<const engine::Scene*, 2>{&oa, &ob}}) {
      engine::Counters ca, cb;
      for (int y = 0; y < pair[0]->height(); ++y)
        for (int x = 0; x < pair[0]->width(); ++x) {
          std::vector<engine::Sample> ra, rb;
          const auto ea = pair[0]->walk({}, x, y, 0, 0.0, ra, ca);
          const auto eb = pair[1]->walk({}, x, y, 0, 0.0, rb, cb);
          ASSERT_EQ(ra.size(), rb.size()) << "brick " << brick << " pixel " << x << "," << y;
          for (std::size_t i = 0; i < ra.size(); ++i) {
            ASSERT_EQ(ra[i].id, rb[i].id);
            ASSERT_EQ(ra[i].opacity, rb[i].opacity);
            ASSERT_EQ(ra[i].colour, rb[i].colour);
          }
          ASSERT_EQ(ea.next, eb.next);
          ASSERT_EQ(ea.terminated, eb.terminated);
        }
      if (brick > 0) {
        EXPECT_LT(cb.samples, ca.samples) << "brick " << brick;
        EXPECT_GT(cb.skipped, 0u);
      }
      EXPECT_EQ(ca.composited, cb.composited);
    }
  }
}

// The bricks' gradient (trilinear of the voxels' central differences) is
// the six-lookup central difference of the trilinear field, up to float
// rounding, everywhere the fast path answers: tolerance 1e-5 of the
// field's gradient scale (values span 2200 over one voxel here). Points
// within a voxel of a face take the six-lookup path.
TEST(Scene, GradientBricksEqualCentralDifferences) {
  for (const glm::dvec3 spacing : {glm::dvec3(1.0), glm::dvec3(0.7, 1.3, 2.0)}) {
    auto v = random_body(5, {40, 36, 48});
    v->set_spacing(spacing);
    for (int brick : {4, 8, 5}) {
      engine::SceneOptions o;
      o.brick = brick;
      const engine::Scene s = axis_scene(v, o);
      ASSERT_GT(s.brick_bytes(), 0u);
      std::mt19937_64 rng(11);
      std::uniform_real_distribution<double> ux(0.0, 40.0 * spacing.x), uy(0.0, 36.0 * spacing.y),
          uz(0.0, 48.0 * spacing.z);
      int fast = 0, near_face = 0;
      const double scale = 2200.0 / std::min({spacing.x, spacing.y, spacing.z});
      for (int i = 0; i < 20000; ++i) {
        const glm::dvec3 p(ux(rng), uy(rng), uz(rng));
        glm::dvec3 g;
        const glm::dvec3 u = p / spacing - 0.5;
        const bool inside = u.x >= 1 && u.y >= 1 && u.z >= 1 && u.x <= 38 && u.y <= 34 && u.z <= 46;
        if (!s.brick_gradient(0, p, g)) {
          near_face += !inside;
          continue;
        }
        ASSERT_TRUE(inside) << "the fast path answered within a voxel of a face";
        ++fast;
        const glm::dvec3 c = s.central_gradient(0, p);
        for (int a = 0; a < 3; ++a) ASSERT_NEAR(g[a], c[a], 1e-5 * scale) << "axis " << a << " at " << p.x << "," << p.y << "," << p.z;
      }
      EXPECT_GT(fast, 5000) << "brick " << brick;
      EXPECT_GT(near_face, 0);
    }
  }
}

// With and without the bricks, a walk hands out the same samples (same
// keys and opacities: the value is interpolated the same way), colours
// within float rounding of the shading.
TEST(Scene, GradientBricksChangeNoSampleBeyondRounding) {
  auto v = random_body(6, {40, 36, 64});
  engine::SceneOptions a, b;
  a.gradient_bricks = false;
  const engine::Scene sa = axis_scene(v, a), sb = axis_scene(v, b);
  ASSERT_EQ(sa.brick_bytes(), 0u);
  ASSERT_GT(sb.brick_bytes(), 0u);
  engine::Counters ca, cb;
  double worst = 0.0;
  for (int y = 0; y < sa.height(); ++y)
    for (int x = 0; x < sa.width(); ++x) {
      std::vector<engine::Sample> ra, rb;
      sa.walk({}, x, y, 0, 0.0, ra, ca);
      sb.walk({}, x, y, 0, 0.0, rb, cb);
      ASSERT_EQ(ra.size(), rb.size());
      for (std::size_t i = 0; i < ra.size(); ++i) {
        ASSERT_EQ(ra[i].id, rb[i].id);
        ASSERT_EQ(ra[i].opacity, rb[i].opacity);
        for (int c = 0; c < 3; ++c) worst = std::max(worst, double(std::abs(ra[i].colour[c] - rb[i].colour[c])));
      }
    }
  EXPECT_LE(worst, 1e-4);
  EXPECT_EQ(ca.samples, cb.samples);
}

// A walk takes the samples of a span in runs and batches (Scene::march);
// walks of one key each take them one by one (each a short walk that asks
// the sample's leaf). Both hand out the very same visible samples, bit for
// bit: along the paper's ortho-z rays (samples on voxel planes and leaf
// faces, the bricks' fast axis z), an oblique parallel view at a step of
// 0.7 and a perspective one, with bricks of 8 and 4.
TEST(Scene, RunsTakeTheSamplesWalksOfOneKeyTake) {
  auto v = random_body(9, {32, 28, 48});
  for (int brick : {8, 4})
    for (int view = 0; view < 3; ++view) {
      engine::SceneOptions o;
      o.brick = brick;
      o.termination = 0.0;  // the walks of one key could not know where the ray stops
      if (view == 1) o.step = 0.7;
      const engine::Camera cam =
          view == 0   ? engine::Camera::ortho_z(v->dims(), v->spacing())
          : view == 1 ? engine::Camera::ortho(v->dims(), v->spacing(), glm::dvec3(0.3, -0.2, 1.0), glm::dvec3(0, 1, 0), 24, 22)
                      : engine::Camera::perspective(v->dims(), v->spacing(), glm::dvec3(20, 12, -30), glm::dvec3(14, 13, 24),
                                                    glm::dvec3(0, 1, 0), 40.0, 22, 20);
      const engine::Scene s(cam, {{v, 1, "full"}}, datasets::TransferFunction::sloth_default(), o);
      ASSERT_GT(s.brick_bytes(), 0u);
      std::size_t compared = 0;
      for (int y = 0; y < s.height(); ++y)
        for (int x = 0; x < s.width(); ++x) {
          engine::Counters c;
          std::vector<engine::Sample> whole, single;
          const std::uint32_t first = s.first_key(x, y);
          const std::uint32_t end = first + 400;  // past every ray's exit here
          s.walk_range({}, x, y, first, end, whole, c);
          for (std::uint32_t k = first; k < end; ++k) s.walk_range({}, x, y, k, k + 1, single, c);
          ASSERT_EQ(whole.size(), single.size()) << "pixel " << x << "," << y << " view " << view;
          for (std::size_t i = 0; i < whole.size(); ++i) {
            ASSERT_EQ(whole[i].id, single[i].id);
            ASSERT_EQ(whole[i].class_id, single[i].class_id);
            ASSERT_EQ(whole[i].opacity, single[i].opacity);
            for (int ch = 0; ch < 3; ++ch) ASSERT_EQ(whole[i].colour[ch], single[i].colour[ch]);
          }
          compared += whole.size();
        }
      EXPECT_GT(compared, 2000u) << "brick " << brick << " view " << view;
    }
}

// walk_composite (the exact renderer's path: samples straight into the
// compositor with the walk's log1p terms) gives composite(walk()) bit for
// bit, with the same counters, with edits and at two levels.
TEST(Scene, WalkCompositeEqualsCompositingTheWalk) {
  auto full = random_body(7, {24, 20, 64});
  auto half = std::make_shared<datasets::Volume>(datasets::compress_pairs(*full, 2));
  const engine::Scene s(engine::Camera::ortho_z(full->dims(), full->spacing()), {{full, 1, "full"}, {half, 2, "z/2"}},
                        datasets::TransferFunction::sloth_default(), {});
  for (int base : {0, 1}) {
    engine::SceneState st;
    st.base = base;
    engine::OpacityEdit e;
    e.region = {3, 2, 15, 12, nullptr};
    e.factor = 2.5;
    st.edits.push_back(e);
    engine::Counters ca, cb;
    for (int y = 0; y < s.height(); ++y)
      for (int x = 0; x < s.width(); ++x) {
        std::vector<engine::Sample> list;
        const auto ea = s.walk(st, x, y, 0, 0.0, list, ca);
        engine::ExactCompositor c;
        const auto eb = s.walk_composite(st, x, y, c, cb);
        ASSERT_EQ(engine::composite(list), c.rgba()) << x << "," << y;
        ASSERT_EQ(ea.next, eb.next);
        ASSERT_EQ(ea.terminated, eb.terminated);
      }
    EXPECT_EQ(ca.samples, cb.samples);
    EXPECT_EQ(ca.composited, cb.composited);
    EXPECT_EQ(ca.terminated, cb.terminated);
  }
}

TEST(Scene, LevelsShareDepthKeysAndRefinementSwitchesSegments) {
  auto full = random_body(3, {8, 8, 32});
  auto coarse = std::make_shared<datasets::Volume>(datasets::compress_pairs(*full, 2));
  engine::SceneOptions o;
  o.termination = 0.0;
  const engine::Scene s(engine::Camera::ortho_z(full->dims(), full->spacing()), {{full, 1, "full"}, {coarse, 2, "z/2"}},
                        datasets::TransferFunction::sloth_default(), o);
  engine::SceneState st;
  st.base = 1;
  std::vector<engine::Sample> out;
  engine::Counters c;
  s.walk(st, 2, 2, 0, 0.0, out, c);
  ASSERT_FALSE(out.empty());
  for (const auto& a : out) EXPECT_EQ(a.id % 2, 0u);
  EXPECT_LE(c.samples + c.skipped, 16u);
  // Refine keys [8, 20) of pixel (2, 2): segments 8..18 sample the full data.
  engine::Refinement r;
  r.region = {2, 2, 3, 3, nullptr};
  r.key_lo = 8;
  r.key_hi = 20;
  r.level = 0;
  st.refinements.push_back(r);
  for (std::uint32_t j = 0; j < 32; ++j) {
    const auto seg = s.segment(st, 2, 2, j);
    if (j >= 8 && j < 20) {
      EXPECT_EQ(seg.level, 0);
      EXPECT_EQ(seg.key, j);
    } else {
      EXPECT_EQ(seg.level, 1);
      EXPECT_EQ(seg.key, j - j % 2);
    }
    EXPECT_EQ(s.segment(st, 3, 2, j).level, 1);  // outside the region
  }
  std::vector<engine::Sample> fine, direct;
  engine::Counters c2;
  s.walk_range(st, 2, 2, 8, 20, fine, c2);
  EXPECT_LE(c2.samples + c2.skipped, 12u);
  // The fine samples are those of a direct full-resolution render.
  engine::SceneState full_state;
  s.walk_range(full_state, 2, 2, 8, 20, direct, c2);
  ASSERT_EQ(fine.size(), direct.size());
  for (std::size_t i = 0; i < fine.size(); ++i) {
    EXPECT_EQ(fine[i].id, direct[i].id);
    EXPECT_EQ(fine[i].opacity, direct[i].opacity);
  }
}

TEST(Scene, EditsApplyInOrderAndTerminationIsExplicit) {
  auto v = random_body(4);
  const engine::Scene s = axis_scene(v);
  engine::SceneState st;
  engine::OpacityEdit a, b;
  a.region = {0, 0, 4, 4, nullptr};
  a.factor = 0.5;
  b.region = {2, 2, 6, 6, nullptr};
  b.factor = 3.0;
  b.classes.set(5);
  st.edits = {a, b};
  EXPECT_EQ(s.edited_opacity(st, 3, 3, 5, 0, 0.4), double(float(std::min(1.0, 3.0 * double(float(0.5 * double(0.4f)))))));
  EXPECT_EQ(s.edited_opacity(st, 3, 3, 4, 0, 0.4), double(float(0.5 * double(0.4f))));
  EXPECT_EQ(s.edited_opacity(st, 5, 5, 5, 0, 0.4), double(float(std::min(1.0, 3.0 * double(0.4f)))));
  EXPECT_EQ(s.edited_opacity(st, 7, 7, 5, 0, 0.4), double(0.4f));
  EXPECT_EQ(s.edited_opacity(st, 3, 3, 5, 0, std::nan("")), 0.0);
  // Early termination: a terminated ray's transmittance is below the threshold.
  engine::Counters c;
  bool any = false;
  for (int y = 0; y < s.height(); ++y)
    for (int x = 0; x < s.width(); ++x) {
      std::vector<engine::Sample> out;
      const auto e = s.walk({}, x, y, 0, 0.0, out, c);
      if (!e.terminated) continue;
      any = true;
      double l = 0.0;
      for (const auto& q : out) l += std::log1p(-q.opacity);
      EXPECT_LT(l, std::log(1e-4));
      double before = l - std::log1p(-out.back().opacity);
      EXPECT_GE(before, std::log(1e-4));
      EXPECT_EQ(e.next, out.back().id + 1);
    }
  EXPECT_TRUE(any);
  engine::SceneOptions tiny;
  tiny.step = 1e-9;
  EXPECT_THROW(axis_scene(v, tiny), std::invalid_argument);
}

TEST(Scene, OpacityIsPerVoxelWhateverTheSpacing) {
  // The transfer function's unit distance and the step are both in voxels:
  // scaling the spacing changes no sample.
  auto a = random_body(9);
  auto b = std::make_shared<datasets::Volume>(*a);
  b->set_spacing(glm::dvec3(2.0, 2.0, 2.0));
  const engine::Scene sa = axis_scene(a), sb = axis_scene(b);
  for (int y = 0; y < sa.height(); ++y)
    for (int x = 0; x < sa.width(); ++x) {
      std::vector<engine::Sample> ra, rb;
      engine::Counters c;
      sa.walk({}, x, y, 0, 0.0, ra, c);
      sb.walk({}, x, y, 0, 0.0, rb, c);
      ASSERT_EQ(ra.size(), rb.size());
      for (std::size_t i = 0; i < ra.size(); ++i) {
        ASSERT_EQ(ra[i].opacity, rb[i].opacity);
        ASSERT_EQ(ra[i].id, rb[i].id);
      }
    }
}

// The sampler and the shading against numbers, not against another
// method: a linear field v = 100 + 3 i + 2 j + 5 k (voxel indices) is
// reproduced exactly by trilinear interpolation, its world gradient is
// (3 / sx, 2 / sy, 5 / sz), and under the headlight of an ortho-z ray every
// sample's colour is C (ambient + diffuse n.l) + specular (n.l)^shininess
// with n.l = |g_z| / |g|; its opacity is the transfer function's ramp at v,
// corrected for the step. With and without the gradient bricks, at two
// z spacings (which turn the gradient).
TEST(Scene, ShadingOfALinearFieldIsTheBlinnPhongFormula) {
  const auto tf = datasets::TransferFunction::parse(
      R"({"unit_distance": 1.0, "classes": [{"name": "ramp", "range": [0, 1000], "color": [0.8, 0.6, 0.4],
          "opacity": [[0, 0.001], [1000, 0.101]]}]})",
      "linear.tf.json");
  for (double sz : {1.0, 2.0})
    for (bool bricks : {true, false}) {
      const datasets::Dims d{16, 16, 40};
      auto v = std::make_shared<datasets::Volume>(d, 0.0f);
      v->set_spacing(glm::dvec3(1.0, 1.0, sz));
      for (std::int64_t k = 0; k < d.z; ++k)
        for (std::int64_t j = 0; j < d.y; ++j)
          for (std::int64_t i = 0; i < d.x; ++i) v->at(i, j, k) = static_cast<float>(100 + 3 * i + 2 * j + 5 * k);
      engine::SceneOptions o;
      o.termination = 0.0;
      o.gradient_bricks = bricks;
      const engine::Scene s(engine::Camera::ortho_z(d, v->spacing()), {{v, 1, "full"}}, tf, o);
      const engine::ShadingOptions& sh = o.shading;
      const glm::dvec3 g(3.0, 2.0, 5.0 / sz);
      const double ndl = std::abs(g.z) / glm::length(g);
      std::vector<engine::Sample> out;
      engine::Counters c;
      const int px = 7, py = 6;
      s.walk({}, px, py, 0, 0.0, out, c);
      const engine::Ray ray = s.camera().ray(px, py);
      int checked = 0;
      for (const engine::Sample& q : out) {
        const glm::dvec3 p = ray.origin + ray.dir * ((q.id + 0.5) * s.step_world());
        const glm::dvec3 u = p / v->spacing() - 0.5;  // voxel coordinates of the sample
        // Away from the faces, where the central differences clamp.
        if (u.x < 1.0 || u.y < 1.0 || u.z < 1.0 || u.x > d.x - 2.0 || u.y > d.y - 2.0 || u.z > d.z - 2.0) continue;
        const double value = 100 + 3 * u.x + 2 * u.y + 5 * u.z;
        const double ramp = 0.001 + 0.1 * value / 1000.0;
        const double ratio = s.step_world() / sz;  // the step in voxels of z along an ortho-z ray
        EXPECT_NEAR(q.opacity, 1.0 - std::pow(1.0 - ramp, ratio), 2e-6) << "key " << q.id;
        const glm::dvec3 base(0.8, 0.6, 0.4);
        for (int ch = 0; ch < 3; ++ch) {
          const double want = std::min(1.0, base[ch] * (sh.ambient + sh.diffuse * ndl) + sh.specular * std::pow(ndl, sh.shininess));
          EXPECT_NEAR(q.colour[ch], want, 2e-5) << "sz " << sz << " bricks " << bricks << " key " << q.id << " ch " << ch;
        }
        ++checked;
      }
      EXPECT_GT(checked, 20) << "sz " << sz;
    }
}
