// The exact compositor and opacity correction against closed forms.
#include <gtest/gtest.h>

#include <cmath>
#include <limits>
#include <vector>

#include "engine/compositor.h"
#include "engine/tool_math.h"

using namespace vplane::engine;

static std::vector<Sample> slab(int n, double o, float c) {
  std::vector<Sample> s(static_cast<std::size_t>(n));
  for (int i = 0; i < n; ++i) s[static_cast<std::size_t>(i)] = Sample{glm::vec3(c), o, 1, static_cast<std::uint32_t>(i)};
  return s;
}

TEST(ExactCompositor, HomogeneousSlabMatchesClosedForm) {
  for (int n : {1, 2, 10, 1000, 100000})
    for (double o : {1e-12, 1e-6, 0.001, 0.1, 0.5, 0.99, 1.0}) {
      const glm::dvec4 r = composite(slab(n, o, 0.8f));
      const double alpha = -std::expm1(n * std::log1p(-o));
      EXPECT_NEAR(r.a, alpha, 1e-12 + 1e-11 * alpha) << n << " " << o;
      EXPECT_NEAR(r.r, 0.8f * alpha, 1e-12 + 1e-11 * alpha) << n << " " << o;
    }
}

TEST(ExactCompositor, TwoMediaOverOperator) {
  // Eq. 1: C = Ca Oa + (1 - Oa) Ob Cb.
  std::vector<Sample> s = {{glm::vec3(0.2f, 0.4f, 0.6f), 0.3, 1, 0}, {glm::vec3(1.0f, 0.5f, 0.0f), 0.6, 2, 1}};
  const glm::dvec4 r = composite(s);
  EXPECT_NEAR(r.r, 0.2f * 0.3 + 0.7 * 0.6 * 1.0, 1e-7);
  EXPECT_NEAR(r.g, 0.4f * 0.3 + 0.7 * 0.6 * 0.5, 1e-7);
  EXPECT_NEAR(r.a, 0.3 + 0.7 * 0.6, 1e-15);
}

TEST(ExactCompositor, NonFiniteOpacityNeverReachesThePixel) {
  const double nan = std::numeric_limits<double>::quiet_NaN();
  std::vector<Sample> s = {{glm::vec3(1.0f), nan, 1, 0}, {glm::vec3(1.0f), 2.0, 1, 1},
                           {glm::vec3(1.0f), -1.0, 1, 2}};
  const glm::dvec4 r = composite(s);
  EXPECT_TRUE(std::isfinite(r.r) && std::isfinite(r.a));
  EXPECT_DOUBLE_EQ(r.a, 1.0);
}

TEST(OpacityCorrection, MatchesPowerLawAndKeepsEndpoints) {
  for (double o : {1e-10, 0.01, 0.3, 0.9})
    for (double ratio : {0.25, 0.5, 2.0, 4.0, 64.0})
      EXPECT_NEAR(correct_opacity(o, ratio), 1.0 - std::pow(1.0 - o, ratio), 1e-12) << o << " " << ratio;
  EXPECT_EQ(correct_opacity(1.0, 0.5), 1.0);
  EXPECT_EQ(correct_opacity(0.0, 8.0), 0.0);
  EXPECT_EQ(correct_opacity(std::numeric_limits<double>::quiet_NaN(), 2.0), 0.0);
  // Below float epsilon the digits survive (1 - o rounds to 1 in float).
  EXPECT_NEAR(correct_opacity(1e-9, 2.0) / 2e-9, 1.0, 1e-8);
  // Two half steps composite to one full step.
  const double h = correct_opacity(0.4, 0.5);
  EXPECT_NEAR(1.0 - (1.0 - h) * (1.0 - h), 0.4, 1e-15);
}

TEST(ToolMath, StableFractionsAreInverseNewstp) {
  std::vector<std::vector<double>> cases = {
      {0.5}, {0.3, 0.4}, {0.1, 0.2, 0.3, 0.4}, {0.9, 0.05, 0.5}, {1e-6, 1e-6, 1e-6}, {0.2, 0.7, 0.01, 0.99}};
  for (const auto& ob : cases) {
    const double o_b = composite_opacity(ob);
    const auto f = refine_fractions(ob);
    const auto newstp = paper_newstp(o_b, ob);
    for (std::size_t i = 0; i < ob.size(); ++i) EXPECT_NEAR(f[i], 1.0 / newstp[i], 1e-9 * f[i] + 1e-12);
    EXPECT_NEAR(f.back(), 1.0, 1e-12);
  }
}

TEST(ToolMath, PrintedB2CaseIsATypo) {
  // The paper prints newstp_B2 = stp_B2 (O_A - O_B1)(1 - O_B1); the general
  // formula divides by (1 - O_B1). Only the general one shares A exactly.
  const std::vector<double> ob = {0.4, 0.5};
  const double o_a = composite_opacity(ob);  // 0.7
  const double general = paper_newstp(o_a, ob)[1];
  const double printed = (1.0 / ob[1]) * (o_a - ob[0]) * (1.0 - ob[0]);
  EXPECT_NEAR(general, (1.0 / 0.5) * (0.7 - 0.4) / 0.6, 1e-12);
  EXPECT_GT(std::abs(general - printed), 0.1);
  // With the general step, B_1 and B_2 take all of A's S*O_A cells.
  const double s = 1000.0;
  const double b1 = s * o_a / paper_newstp(o_a, ob)[0];
  const double b2 = (s * o_a - b1) / general;
  EXPECT_NEAR(b1 + b2, s * o_a, 1e-9);
}

TEST(ToolMath, IntensifyFractionEdgeCases) {
  EXPECT_EQ(intensify_fraction(0.5, 0.5), 0.0);
  EXPECT_EQ(intensify_fraction(1.0, 1.0), 0.0);
  EXPECT_EQ(intensify_fraction(0.0, 1.0), 1.0);
  EXPECT_NEAR(intensify_fraction(0.2, 0.6), 0.5, 1e-15);
  EXPECT_EQ(refine_fractions(std::vector<double>{0.0, 0.0})[0], 0.0);
}

// The opacity and the transmittance are two sums: neither loses digits to
// the other. Opacities too small to change 1 - O in double (1e-17) are
// collected in the log domain and still add up; a long chain of moderate
// ones multiplies to the closed form; T + alpha = 1 to the rounding of n
// sums (the log-transmittance form did no better).
TEST(ExactCompositor, TinyOpacityChainsKeepTheirDigits) {
  struct Case {
    double o;
    int n;
  };
  for (const Case k : {Case{1e-17, 1000000}, Case{3e-13, 200000}, Case{1e-7, 10000000}, Case{0.02, 5000}}) {
    ExactCompositor c;
    for (int i = 0; i < k.n; ++i) c.add(glm::dvec3(0.5), k.o);
    const double log_t = k.n * std::log1p(-k.o);
    const double alpha = -std::expm1(log_t);
    EXPECT_NEAR(c.alpha(), alpha, 1e-9 * alpha + 1e-300) << k.o << " x " << k.n;
    EXPECT_NEAR(c.transmittance(), std::exp(log_t), 1e-9 * std::exp(log_t) + 1e-300) << k.o << " x " << k.n;
    EXPECT_NEAR(c.colour().g, 0.5 * alpha, 1e-9 * alpha + 1e-300) << k.o << " x " << k.n;
    // Each sum rounds about once per sample.
    EXPECT_NEAR(c.alpha() + c.transmittance(), 1.0, 4.0 * k.n * 0x1p-53 + 1e-15) << k.o << " x " << k.n;
  }
}
