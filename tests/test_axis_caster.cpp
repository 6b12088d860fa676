// The axis ray caster: the virtual plane's image against the exact one of the
// same rays, empty space costs no cells, and thread-count independence.
#include <gtest/gtest.h>

#include <cmath>
#include <random>

#include <tbb/global_control.h>

#include "datasets/transfer_function.h"
#include "engine/axis_caster.h"
#include "engine/compositor.h"

using namespace vplane;

namespace {

datasets::Volume random_body(std::uint64_t seed) {
  datasets::Volume v(datasets::Dims{12, 10, 40}, -1000.0f);
  std::mt19937_64 rng(seed);
  std::uniform_real_distribution<float> u(-100.0f, 1200.0f);
  for (std::int64_t z = 5; z < 35; ++z)
    for (std::int64_t y = 2; y < 10; ++y)
      for (std::int64_t x = 0; x < 9; ++x) v.at(x, y, z) = u(rng);
  return v;
}

}  // namespace

TEST(AxisCaster, PlaneMatchesExactWithinTheCarryBound) {
  const auto vol = random_body(3);
  const auto tf = datasets::TransferFunction::sloth_default();
  engine::CastOptions co;
  co.termination = 0.0;
  engine::AxisCaster caster(vol, tf, co);
  engine::CastStats st;
  const auto exact = caster.render_exact(st);
  for (int k : {2, 8, 16}) {
    engine::PlaneConfig pc;
    pc.rate = k;
    engine::CastStats vst;
    const engine::VirtualPlane vp = caster.render_plane(pc, vst);
    EXPECT_EQ(vst.samples, st.samples);
    for (int y = 0; y < caster.height(); ++y)
      for (int x = 0; x < caster.width(); ++x) {
        const glm::vec4 p = vp.pixel(x, y), e = exact[static_cast<std::size_t>(y) * caster.width() + x];
        // Cells hold 8-bit colours: half a step of quantisation on top.
        const double bound = engine::carry_bound(vp.samples(x, y), k * k) + 0.5 / 255.0 + 1e-6;
        for (int c = 0; c < 3; ++c) ASSERT_LE(std::abs(p[c] - e[c]), bound) << x << "," << y << " K " << k;
        ASSERT_LE(std::abs(p.a - e.a), 1.0 / (2 * k * k) + 1e-6);
      }
  }
}

TEST(AxisCaster, EmptySpaceGetsNoCellsAndTerminationIsReported) {
  const auto vol = random_body(4);
  const auto tf = datasets::TransferFunction::sloth_default();
  engine::AxisCaster caster(vol, tf, {});
  engine::CastStats st;
  const engine::VirtualPlane vp = caster.render_plane(engine::PlaneConfig{}, st);
  // Columns x >= 9 or y < 2 are all air: no pixel memory there.
  for (int y = 0; y < caster.height(); ++y)
    for (int x = 0; x < caster.width(); ++x) EXPECT_EQ(vp.allocated(x, y), x < 9 && y >= 2);
  EXPECT_GT(st.terminated, 0u);  // bone-heavy columns saturate
}

TEST(AxisCaster, ImageIsIdenticalForAnyThreadCount) {
  const auto vol = random_body(5);
  const auto tf = datasets::TransferFunction::sloth_default();
  engine::AxisCaster caster(vol, tf, {});
  std::vector<glm::vec4> one, two;
  engine::CastStats s1, s2;
  {
    tbb::global_control gc(tbb::global_control::max_allowed_parallelism, 1);
    one = caster.render_exact(s1);
  }
  {
    tbb::global_control gc(tbb::global_control::max_allowed_parallelism, 2);
    two = caster.render_exact(s2);
  }
  ASSERT_EQ(one.size(), two.size());
  for (std::size_t i = 0; i < one.size(); ++i) ASSERT_EQ(one[i], two[i]);
  EXPECT_EQ(s1.samples, s2.samples);
  EXPECT_EQ(s1.composited, s2.composited);
}
