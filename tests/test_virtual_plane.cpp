// Properties of the virtual plane and its three tools: after any sequence of
// edits a pixel equals the exact composite of the edited sample sequence
// within the carry policy's bound, the cells keep their invariants, and both
// layouts give identical images.
#include <gtest/gtest.h>
#include <glm/common.hpp>

#include <atomic>
#include <cmath>
#include <cstdlib>
#include <cstring>
#include <new>
#include <limits>
#include <random>
#include <tuple>
#include <vector>

#include "engine/compositor.h"
#include "engine/plane_impl.h"
#include "engine/search_path.h"
#include "engine/tool_math.h"
#include "engine/virtual_plane.h"

using namespace vplane::engine;

// Every heap allocation of this test program is counted, so that a test can
// show that an edit makes none. AddressSanitizer keeps its own operator new
// (and checks that new and delete pair up), so there the count is off and
// the tests that read it are skipped.
#if defined(__SANITIZE_ADDRESS__)
#define VPLANE_COUNTS_ALLOCATIONS 0
#elif defined(__has_feature)
#if __has_feature(address_sanitizer)
#define VPLANE_COUNTS_ALLOCATIONS 0
#endif
#endif
#ifndef VPLANE_COUNTS_ALLOCATIONS
#define VPLANE_COUNTS_ALLOCATIONS 1
#endif
namespace {
std::atomic<std::size_t> heap_allocations{0};
}
#if VPLANE_COUNTS_ALLOCATIONS
void* operator new(std::size_t n) {
  heap_allocations.fetch_add(1, std::memory_order_relaxed);
  if (void* p = std::malloc(n ? n : 1)) return p;
  throw std::bad_alloc();
}
void operator delete(void* p) noexcept { std::free(p); }
void operator delete(void* p, std::size_t) noexcept { std::free(p); }
#endif

namespace {

// The test's own model of one ray: the edited sample sequence.
struct Ray {
  std::vector<Sample> s;
};

// Colours as the cells hold them (8 bits): the carry bound is stated for
// those; 8-bit quantisation adds at most 1/510 against float colours.
glm::dvec4 exact_of(const std::vector<Sample>& s) {
  ExactCompositor c;
  for (const Sample& x : s) {
    glm::dvec3 q(quantize_channel(x.colour.r) / 255.0, quantize_channel(x.colour.g) / 255.0,
                 quantize_channel(x.colour.b) / 255.0);
    c.add(q, static_cast<float>(sanitize_opacity(x.opacity)));
  }
  return c.rgba();
}

double bound_of(const std::vector<Sample>& s, int cells) {
  double worst = 0.0;
  for (int ch = 0; ch < 3; ++ch) {
    double tv = 0.0;
    for (std::size_t j = 0; j < s.size(); ++j) {
      const double c = quantize_channel(s[j].colour[ch]) / 255.0;
      const double n = j + 1 < s.size() ? quantize_channel(s[j + 1].colour[ch]) / 255.0 : 0.0;
      tv += std::abs(c - n);
    }
    worst = std::max(worst, tv);
  }
  return worst / (2.0 * cells);
}

// Largest colour error of a pixel against the model, with its alpha error
// (bounded by 1/2N) scaled into the colour bound's units: the result is
// within the bound iff colour <= TV/2N and alpha <= 1/2N.
double pixel_error(const VirtualPlane& vp, int x, int y, const std::vector<Sample>& s) {
  const glm::vec4 p = vp.pixel(x, y);
  const glm::dvec4 e = exact_of(s);
  const int n = vp.cells_per_pixel();
  double err = 0.0;
  for (int ch = 0; ch < 3; ++ch) err = std::max(err, std::abs(double(p[ch]) - e[ch]));
  const double alpha_err = std::abs(double(p.a) - e.a);
  EXPECT_LE(alpha_err, 1.0 / (2.0 * n) + 1e-6) << "alpha beyond 1/2N";
  return err;
}

Sample random_sample(std::mt19937_64& rng, std::uint32_t id) {
  std::uniform_real_distribution<float> u(0.0f, 1.0f);
  std::uniform_int_distribution<int> kind(0, 9);
  double o;
  switch (kind(rng)) {
    case 0: o = 0.0; break;
    case 1: o = 1.0; break;
    case 2: o = 1e-9; break;  // below float epsilon: 1 - o rounds to 1 in float
    case 3: o = std::pow(10.0, -4.0 * u(rng)); break;
    default: o = u(rng) * 0.6; break;
  }
  return Sample{glm::vec3(u(rng), u(rng), u(rng)), o, static_cast<std::uint8_t>(kind(rng) % 4),
                id};
}

std::vector<Sample> random_ray(std::mt19937_64& rng, int n, std::uint32_t id_step = 16) {
  std::vector<Sample> s;
  for (int i = 0; i < n; ++i) s.push_back(random_sample(rng, static_cast<std::uint32_t>(i + 1) * id_step));
  return s;
}

using Config = std::tuple<Layout, PathKind, int>;

class PlaneProperty : public ::testing::TestWithParam<Config> {
 protected:
  PlaneConfig config(int w, int h, Policy pol = Policy::carry) const {
    auto [layout, path, k] = GetParam();
    return PlaneConfig{w, h, k, layout, pol, path};
  }
};

}  // namespace

TEST_P(PlaneProperty, FillMatchesExactWithinBound) {
  std::mt19937_64 rng(1234);
  const PlaneConfig cfg = config(8, 8);
  const int n_cells = cfg.rate * cfg.rate;
  for (int trial = 0; trial < 20; ++trial) {
    VirtualPlane vp(cfg);
    std::vector<Ray> rays(64);
    for (int i = 0; i < 64; ++i) {
      rays[i].s = random_ray(rng, 1 + static_cast<int>(rng() % 80));
      // Fill in two batches: appending later is the same as at once.
      const std::size_t half = rays[i].s.size() / 2;
      vp.fill(i % 8, i / 8, std::span(rays[i].s).subspan(0, half));
      vp.fill(i % 8, i / 8, std::span(rays[i].s).subspan(half));
    }
    ASSERT_EQ(vp.validate(), "");
    for (int i = 0; i < 64; ++i)
      ASSERT_LE(pixel_error(vp, i % 8, i / 8, rays[i].s), bound_of(rays[i].s, n_cells) + 1e-6)
          << "trial " << trial << " pixel " << i;
  }
}

TEST_P(PlaneProperty, RandomEditSequencesStayWithinBound) {
  std::mt19937_64 rng(99);
  const PlaneConfig cfg = config(4, 4);
  const int n_cells = cfg.rate * cfg.rate;
  std::uniform_real_distribution<double> u(0.0, 1.0);
  for (int trial = 0; trial < 25; ++trial) {
    VirtualPlane vp(cfg);
    std::vector<Ray> rays(16);
    for (int i = 0; i < 16; ++i) {
      rays[i].s = random_ray(rng, 2 + static_cast<int>(rng() % 40), 1024);
      vp.fill(i % 4, i / 4, rays[i].s);
    }
    for (int step = 0; step < 30; ++step) {
      const int i = static_cast<int>(rng() % 16);
      auto& s = rays[i].s;
      const int x = i % 4, y = i / 4;
      const std::size_t a = rng() % s.size();
      const int tool = static_cast<int>(rng() % 5);
      if (tool == 0) {  // reduce
        const double o = s[a].opacity * u(rng) * (rng() % 4 == 0 ? 0.0 : 1.0);
        vp.reduce(x, y, s[a].id, o);
        s[a].opacity = static_cast<float>(o);
      } else if (tool == 1) {  // intensify, up to 1
        const double o = s[a].opacity + (1.0 - s[a].opacity) * (rng() % 4 == 0 ? 1.0 : u(rng));
        vp.intensify(x, y, s[a].id, o);
        s[a].opacity = static_cast<float>(o);
      } else if (tool == 2) {  // refine into 1..4 finer samples
        const std::uint32_t lo = a > 0 ? s[a - 1].id : 0;
        const std::uint32_t hi = a + 1 < s.size() ? s[a + 1].id : s[a].id + 1024;
        const int m = 1 + static_cast<int>(rng() % 4);
        if (hi - lo <= static_cast<std::uint32_t>(m + 1)) continue;
        std::vector<Sample> fine;
        for (int b = 0; b < m; ++b) fine.push_back(random_sample(rng, lo + 1 + b * ((hi - lo - 1) / m)));
        Replacement r{s[a].id, fine};
        vp.refine(x, y, std::span(&r, 1));
        s.erase(s.begin() + static_cast<std::ptrdiff_t>(a));
        s.insert(s.begin() + static_cast<std::ptrdiff_t>(a), fine.begin(), fine.end());
        if (s.empty()) continue;
      } else {  // a selective edit over the whole plane, by class
        Selection sel;
        sel.classes.set(static_cast<std::size_t>(rng() % 4));
        const double factor = tool == 3 ? u(rng) : 1.0 + 3.0 * u(rng);
        vp.scale_opacity(sel, factor);
        for (auto& r : rays)
          for (auto& smp : r.s)
            if (sel.takes_class(smp.class_id))
              smp.opacity = static_cast<float>(std::min(1.0, factor * double(static_cast<float>(smp.opacity))));
      }
      ASSERT_EQ(vp.validate(), "") << "trial " << trial << " step " << step;
      for (int k = 0; k < 16; ++k)
        ASSERT_LE(pixel_error(vp, k % 4, k / 4, rays[k].s), bound_of(rays[k].s, n_cells) + 1e-6)
            << "trial " << trial << " step " << step << " tool " << tool << " pixel " << k;
    }
  }
}

TEST_P(PlaneProperty, RefineAndRefineBackRestoresThePixel) {
  std::mt19937_64 rng(7);
  const PlaneConfig cfg = config(1, 1);
  for (int trial = 0; trial < 200; ++trial) {
    VirtualPlane vp(cfg);
    auto s = random_ray(rng, 10, 64);
    vp.fill(0, 0, s);
    const glm::vec4 before = vp.pixel(0, 0);
    const std::size_t a = rng() % s.size();
    std::vector<Sample> fine = {random_sample(rng, s[a].id), random_sample(rng, s[a].id + 1)};
    Replacement down{s[a].id, fine};
    vp.refine(0, 0, std::span(&down, 1));
    ASSERT_EQ(vp.validate(), "");
    // Back: the first fine sample becomes A again, the second goes.
    Sample back = s[a];
    std::vector<Replacement> up = {{fine[0].id, std::span(&back, 1)}, {fine[1].id, {}}};
    vp.refine(0, 0, up);
    ASSERT_EQ(vp.validate(), "");
    const double bound = bound_of(s, cfg.rate * cfg.rate);
    for (int ch = 0; ch < 4; ++ch) ASSERT_NEAR(vp.pixel(0, 0)[ch], before[ch], 2 * bound + 1e-6);
    ASSERT_LE(pixel_error(vp, 0, 0, s), bound + 1e-6);
  }
}

TEST_P(PlaneProperty, ReduceToZeroThenIntensifyBackRestoresThePixel) {
  std::mt19937_64 rng(11);
  const PlaneConfig cfg = config(1, 1);
  for (int trial = 0; trial < 200; ++trial) {
    VirtualPlane vp(cfg);
    auto s = random_ray(rng, 12);
    vp.fill(0, 0, s);
    const glm::vec4 before = vp.pixel(0, 0);
    const std::size_t a = rng() % s.size();
    vp.reduce(0, 0, s[a].id, 0.0);
    vp.intensify(0, 0, s[a].id, s[a].opacity);
    ASSERT_EQ(vp.validate(), "");
    for (int ch = 0; ch < 4; ++ch) ASSERT_NEAR(vp.pixel(0, 0)[ch], before[ch], 1e-6);  // carry: counts are a function of the sequence
  }
}

TEST_P(PlaneProperty, EditsLeaveCellsInFrontAndOutsideTheSelectionAlone) {
  std::mt19937_64 rng(5);
  const PlaneConfig cfg = config(6, 6);
  VirtualPlane vp(cfg);
  std::vector<std::vector<Sample>> rays(36);
  for (int i = 0; i < 36; ++i) {
    rays[i] = random_ray(rng, 30, 16);
    vp.fill(i % 6, i / 6, rays[i]);
  }
  const int n = cfg.rate * cfg.rate;
  std::vector<std::int64_t> before(36 * static_cast<std::size_t>(n));
  for (int i = 0; i < 36; ++i)
    for (int c = 0; c < n; ++c) before[static_cast<std::size_t>(i * n + c)] = vp.cell_owner(i % 6, i / 6, c);
  Selection sel;
  sel.x0 = 1, sel.x1 = 4, sel.y0 = 2, sel.y1 = 5;
  sel.id_lo = 16 * 10, sel.id_hi = 16 * 20;
  sel.classes.set(2);
  vp.scale_opacity(sel, 0.3);
  ASSERT_EQ(vp.validate(), "");
  for (int i = 0; i < 36; ++i) {
    const int x = i % 6, y = i / 6;
    const bool inside = x >= 1 && x < 4 && y >= 2 && y < 5;
    for (int c = 0; c < n; ++c) {
      const std::int64_t was = before[static_cast<std::size_t>(i * n + c)];
      const std::int64_t now = vp.cell_owner(x, y, c);
      if (!inside) {
        ASSERT_EQ(now, was) << "pixel outside the selection changed";
      } else if (was >= 0 && was < 16 * 10) {
        ASSERT_EQ(now, was) << "a cell of a sample in front of the depth range changed";
      }
    }
  }
}

INSTANTIATE_TEST_SUITE_P(
    LayoutsPathsRates, PlaneProperty,
    ::testing::Combine(::testing::Values(Layout::faithful, Layout::compact),
                       ::testing::Values(PathKind::scan, PathKind::bayer), ::testing::Values(2, 4, 8, 16)),
    [](const ::testing::TestParamInfo<Config>& i) {
      return std::string(layout_name(std::get<0>(i.param))) + "_" +
             std::string(path_kind_name(std::get<1>(i.param))) + "_K" + std::to_string(std::get<2>(i.param));
    });

// The explicit net (faithful) and the compact layout agree in every count
// and pixel bit for bit; on the scan path both keep explicit cells and agree
// cell for cell. On the Bayer path the compact layout's runs are contiguous
// while the explicit net lets freed cells flow where they were, so only
// cells in front of the first edit, and the counts, are the same.
TEST(VirtualPlane, BothLayoutsGiveIdenticalImagesAndCells) {
  for (Policy pol : {Policy::carry, Policy::paper})
    for (PathKind path : {PathKind::scan, PathKind::bayer}) {
      std::mt19937_64 rng_a(42), rng_b(42);
      VirtualPlane f(PlaneConfig{5, 5, 8, Layout::faithful, pol, path});
      VirtualPlane c(PlaneConfig{5, 5, 8, Layout::compact, pol, path});
      std::vector<std::vector<Sample>> rays(25);
      for (int i = 0; i < 25; ++i) {
        rays[i] = random_ray(rng_a, 40, 64);
        f.fill(i % 5, i / 5, rays[i]);
        c.fill(i % 5, i / 5, rays[i]);
      }
      // Filling takes the first vacant cells in path order in both.
      for (int p = 0; p < 25; ++p)
        for (int cell = 0; cell < 64; ++cell)
          ASSERT_EQ(f.cell_owner(p % 5, p / 5, cell), c.cell_owner(p % 5, p / 5, cell));
      for (int step = 0; step < 40; ++step) {
        Selection sel;
        sel.classes.set(static_cast<std::size_t>(rng_b() % 4));
        sel.id_lo = static_cast<std::uint32_t>(rng_b() % 1000);
        const double factor = (rng_b() % 2) ? 0.5 : 2.5;
        f.scale_opacity(sel, factor);
        c.scale_opacity(sel, factor);
        const int i = static_cast<int>(rng_b() % 25);
        auto recs = f.samples(i % 5, i / 5);
        if (!recs.empty()) {
          const auto& r = recs[rng_b() % recs.size()];
          std::vector<Sample> fine = {random_sample(rng_b, r.id), random_sample(rng_b, r.id + 1)};
          Replacement rep{r.id, fine};
          const auto next = &r + 1;
          if (next == recs.data() + recs.size() || next->id > r.id + 1) {
            f.refine(i % 5, i / 5, std::span(&rep, 1));
            c.refine(i % 5, i / 5, std::span(&rep, 1));
          }
        }
        ASSERT_EQ(f.validate(), "");
        ASSERT_EQ(c.validate(), "");
        for (int p = 0; p < 25; ++p) {
          const glm::vec4 a = f.pixel(p % 5, p / 5), b = c.pixel(p % 5, p / 5);
          for (int ch = 0; ch < 4; ++ch) ASSERT_EQ(a[ch], b[ch]) << "pixel " << p;
          const auto rf = f.samples(p % 5, p / 5), rc = c.samples(p % 5, p / 5);
          ASSERT_EQ(rf.size(), rc.size());
          for (std::size_t j = 0; j < rf.size(); ++j) {
            ASSERT_EQ(rf[j].id, rc[j].id);
            ASSERT_EQ(rf[j].count, rc[j].count) << "pixel " << p << " sample " << j;
            ASSERT_EQ(rf[j].opacity, rc[j].opacity);
          }
          if (path == PathKind::scan)
            for (int cell = 0; cell < 64; ++cell)
              ASSERT_EQ(f.cell_owner(p % 5, p / 5, cell), c.cell_owner(p % 5, p / 5, cell));
        }
      }
    }
}

TEST(VirtualPlane, FogRendersWithCarryAndVanishesWithThePaperPolicy) {
  std::vector<Sample> fog;
  for (int i = 0; i < 1000; ++i) fog.push_back(Sample{glm::vec3(1.0f), 0.001, 0, static_cast<std::uint32_t>(i)});
  VirtualPlane carry(PlaneConfig{1, 1, 8, Layout::compact, Policy::carry, PathKind::bayer});
  VirtualPlane paper(PlaneConfig{1, 1, 8, Layout::compact, Policy::paper, PathKind::scan});
  carry.fill(0, 0, fog);
  paper.fill(0, 0, fog);
  const double exact = 1.0 - std::pow(0.999, 1000.0);  // 0.632
  EXPECT_NEAR(carry.pixel(0, 0).a, exact, 1.0 / 128 + 1e-6);
  EXPECT_NEAR(carry.pixel(0, 0).a, 40.0 / 64.0, 1e-7);
  EXPECT_EQ(paper.pixel(0, 0).a, 0.0f);
}

TEST(VirtualPlane, StiffAndExtremeCases) {
  const double nan = std::numeric_limits<double>::quiet_NaN();
  for (int k : {2, 64})
    for (Layout lay : {Layout::faithful, Layout::compact}) {
      VirtualPlane vp(PlaneConfig{3, 1, k, lay, Policy::carry, PathKind::bayer});
      // Pixel 0: an opaque sample, then more (already full).
      std::vector<Sample> s = {{glm::vec3(1, 0, 0), 1.0, 0, 1}, {glm::vec3(0, 1, 0), 0.5, 0, 2}};
      vp.fill(0, 0, s);
      EXPECT_EQ(vp.filled(0, 0), k * k);
      EXPECT_EQ(vp.pixel(0, 0), glm::vec4(1, 0, 0, 1));
      vp.intensify(0, 0, 1, 1.0);  // O' = O_A: no-op
      vp.reduce(0, 0, 1, 0.0);     // the second sample takes over
      EXPECT_NEAR(vp.pixel(0, 0).g, 0.5, 1.0 / (2 * k * k) + 1e-6);
      // Pixel 1: NaN, Inf and negative opacities are sanitised; zero opacity owns nothing.
      std::vector<Sample> bad = {{glm::vec3(1), nan, 0, 1}, {glm::vec3(1), -3.0, 0, 2},
                                 {glm::vec3(1), 0.0, 0, 3}, {glm::vec3(1), std::numeric_limits<double>::infinity(), 0, 4}};
      vp.fill(1, 0, bad);
      const glm::vec4 p = vp.pixel(1, 0);
      for (int ch = 0; ch < 4; ++ch) EXPECT_TRUE(std::isfinite(p[ch]));
      EXPECT_EQ(p.a, 1.0f);
      // Pixel 2 stays empty and unallocated.
      EXPECT_FALSE(vp.allocated(2, 0));
      EXPECT_EQ(vp.pixel(2, 0), glm::vec4(0.0f));
      EXPECT_EQ(vp.allocated_pixels(), 2u);
      EXPECT_EQ(vp.validate(), "");
    }
}

TEST(VirtualPlane, ChainOfAHundredThousandTinySamples) {
  std::vector<Sample> s;
  for (int i = 0; i < 100000; ++i) s.push_back(Sample{glm::vec3(0.5f), 2e-5, 0, static_cast<std::uint32_t>(i)});
  for (Layout lay : {Layout::faithful, Layout::compact}) {
    VirtualPlane vp(PlaneConfig{1, 1, 64, lay, Policy::carry, PathKind::bayer});
    vp.fill(0, 0, s);
    const double exact_a = -std::expm1(100000 * std::log1p(-double(2e-5f)));
    EXPECT_NEAR(vp.pixel(0, 0).a, exact_a, 1.0 / (2 * 4096) + 1e-6);
    vp.reduce(0, 0, 50000, 0.0);
    vp.intensify(0, 0, 99999, 1.0);
    EXPECT_EQ(vp.validate(), "");
    EXPECT_EQ(vp.pixel(0, 0).a, 1.0f);
  }
}

TEST(VirtualPlane, ReductionReportsTheRaysToContinue) {
  VirtualPlane vp(PlaneConfig{2, 1, 8, Layout::compact, Policy::carry, PathKind::bayer});
  std::vector<Sample> s = {{glm::vec3(1), 1.0, 3, 10}};
  vp.fill(0, 0, s);
  vp.fill(1, 0, s);
  Selection sel;
  sel.x1 = 1;
  sel.classes.set(3);
  EditStats st = vp.scale_opacity(sel, 0.25);
  ASSERT_EQ(st.continuations.size(), 1u);
  EXPECT_EQ(st.continuations[0].x, 0);
  EXPECT_EQ(st.continuations[0].vacant, 48);
  EXPECT_EQ(st.cells_written, 48u);
  EXPECT_EQ(vp.filled(1, 0), 64);
  // Continuing the ray fills what was freed, as one longer sequence.
  std::vector<Sample> more = {{glm::vec3(0.5f), 1.0, 1, 20}};
  vp.fill(0, 0, more);
  EXPECT_EQ(vp.filled(0, 0), 64);
  EXPECT_NEAR(vp.pixel(0, 0).r, 0.25 + 0.75 * 128.0 / 255.0, 1e-6);
}

TEST(SearchPath, IsAPermutation) {
  for (PathKind kind : {PathKind::scan, PathKind::bayer})
    for (int k = 2; k <= 64; ++k) {
      SearchPath p(k, kind);
      std::vector<int> seen(static_cast<std::size_t>(k * k), 0);
      for (int i = 0; i < k * k; ++i) ++seen[p.cell(i)];
      for (int i = 0; i < k * k; ++i) ASSERT_EQ(seen[static_cast<std::size_t>(i)], 1);
      for (int i = 0; i < k * k; ++i) ASSERT_EQ(p.position(p.cell(i)), i);
    }
}

TEST(SearchPath, AnyBayerRunSpreadsEvenlyOverFrames) {
  // A run of m consecutive positions puts floor(m/F) or ceil(m/F) cells in
  // each of the F frames of (K/2^l)^2 cells, for F = 4^l.
  for (int k : {4, 8, 16, 32}) {
    SearchPath p(k, PathKind::bayer);
    for (int frame = k / 2; frame >= 2; frame /= 2) {
      const int per = k / frame, frames = per * per;
      for (int start = 0; start < k * k; start += 3)
        for (int m = 1; start + m <= k * k; m += 5) {
          std::vector<int> cnt(static_cast<std::size_t>(frames), 0);
          for (int i = start; i < start + m; ++i) {
            const int c = p.cell(i);
            ++cnt[static_cast<std::size_t>((c / k) / frame * per + (c % k) / frame)];
          }
          for (int v : cnt) ASSERT_TRUE(v == m / frames || v == (m + frames - 1) / frames)
              << "K " << k << " frame " << frame << " start " << start << " m " << m;
        }
    }
  }
}

TEST(VirtualPlane, FaithfulCellIsThePapersStructure) {
  // 3 chars, int, char, 4 ints with natural alignment on this machine.
  EXPECT_EQ(sizeof(VirtualCell), 28u);
  EXPECT_EQ(sizeof(SampleRecord), 16u);
}

TEST(VirtualPlane, BytesCountOnlyCoveredPixels) {
  VirtualPlane c(PlaneConfig{100, 100, 8, Layout::compact, Policy::carry, PathKind::bayer});
  VirtualPlane f(PlaneConfig{100, 100, 8, Layout::faithful, Policy::carry, PathKind::bayer});
  std::vector<Sample> s = {{glm::vec3(1), 0.5, 0, 1}};
  c.fill(3, 4, s);
  f.fill(3, 4, s);
  VirtualPlane sc(PlaneConfig{100, 100, 8, Layout::compact, Policy::carry, PathKind::scan});
  sc.fill(3, 4, s);
  // The Bayer path keeps runs, not cells: one 16-byte record, its prefix
  // sum and the block header; the scan path 2 bytes a cell.
  EXPECT_EQ(c.bytes().cells, 0u);
  EXPECT_EQ(c.bytes().samples, sizeof(SampleRecord));
  EXPECT_EQ(sc.bytes().cells, 64u * 2u);
  EXPECT_EQ(f.bytes().cells, 64u * 28u);
  EXPECT_EQ(c.allocated_pixels(), 1u);
  EXPECT_EQ(sc.allocated_pixels(), 1u);
}

TEST(VirtualPlane, PaperPolicyToolsKeepCellInvariants) {
  std::mt19937_64 rng(3);
  for (PathKind path : {PathKind::scan, PathKind::bayer}) {
    VirtualPlane vp(PlaneConfig{4, 4, 8, Layout::faithful, Policy::paper, path});
    for (int i = 0; i < 16; ++i) vp.fill(i % 4, i / 4, random_ray(rng, 30, 64));
    for (int step = 0; step < 200; ++step) {
      Selection sel;
      sel.classes.set(static_cast<std::size_t>(rng() % 4));
      vp.scale_opacity(sel, (rng() % 2) ? 0.3 : 3.0);
      ASSERT_EQ(vp.validate(), "");
      for (int i = 0; i < 16; ++i) ASSERT_LE(vp.filled(i % 4, i / 4), 64);
    }
  }
}

TEST(VirtualPlane, BadIdsChangeNothing) {
  for (Layout lay : {Layout::faithful, Layout::compact}) {
    VirtualPlane vp(PlaneConfig{1, 1, 8, lay, Policy::carry, PathKind::bayer});
    std::vector<Sample> s = {{glm::vec3(1), 0.3, 0, 10}, {glm::vec3(1), 0.3, 0, 20}, {glm::vec3(1), 0.3, 0, 30}};
    vp.fill(0, 0, s);
    const glm::vec4 before = vp.pixel(0, 0);
    std::vector<Sample> back = {{glm::vec3(1), 0.5, 0, 40}, {glm::vec3(1), 0.5, 0, 35}};
    EXPECT_THROW(vp.fill(0, 0, back), std::invalid_argument);
    std::vector<Sample> huge = {{glm::vec3(1), 0.5, 0, 0x80000000u}};
    EXPECT_THROW(vp.fill(0, 0, huge), std::invalid_argument);
    // Adjacent replacements must not interleave: 10 -> {15}, 20 -> {12}.
    std::vector<Sample> f1 = {{glm::vec3(1), 0.2, 0, 15}}, f2 = {{glm::vec3(1), 0.2, 0, 12}};
    std::vector<Replacement> reps = {{10, f1}, {20, f2}};
    EXPECT_THROW(vp.refine(0, 0, reps), std::invalid_argument);
    EXPECT_EQ(vp.samples(0, 0).size(), 3u);
    EXPECT_EQ(vp.pixel(0, 0), before);
    EXPECT_EQ(vp.validate(), "");
  }
}

TEST(CarryTable, CountsExactlyAsCarryFilled) {
  std::mt19937_64 rng(5);
  for (int n : {4, 16, 64, 256, 4096}) {
    const vplane::engine::CarryTable t(n);
    std::uniform_real_distribution<double> u(-40.0, 0.0), unit(0.0, 1.0), small(0.0, 1e-6);
    for (int i = 0; i < 20000; ++i) {
      // Transmittances near 1, spread over many decades, and uniform.
      const double tr = i % 4 == 0 ? 1.0 - small(rng) : (i % 4 == 1 ? std::exp(u(rng)) : unit(rng));
      const int want = vplane::engine::carry_filled(tr, n);
      ASSERT_EQ(t.count(tr), want) << "n " << n << " t " << tr;
      const int below = std::max(0, want - static_cast<int>(rng() % 3));
      ASSERT_EQ(t.count_from(tr, below), want);
      // From any guess, right or wrong by any amount, on either side.
      const int guess = static_cast<int>(rng() % static_cast<std::uint64_t>(n + 1));
      ASSERT_EQ(t.count_near(tr, guess, below), want) << "n " << n << " guess " << guess;
      ASSERT_EQ(t.count_near(tr, below, below), want);
      ASSERT_EQ(t.count_near(tr, want, below), want);
      ASSERT_EQ(tr < t.full_below(), want == n) << "n " << n << " t " << tr;
      ASSERT_EQ(tr <= t.full_at(), want == n) << "n " << n << " t " << tr;
    }
    EXPECT_EQ(vplane::engine::carry_filled(t.full_below(), n), n - 1);
    EXPECT_EQ(vplane::engine::carry_filled(t.full_at(), n), n);
    // At every threshold and one ulp either side.
    for (int k = 1; k <= n; k += std::max(1, n / 64)) {
      const double target = 1.0 - (k - 0.5) / n;
      for (double tr : {target, std::nextafter(target, 0.0), std::nextafter(target, 1.0)})
        ASSERT_EQ(t.count(tr), vplane::engine::carry_filled(tr, n)) << "n " << n << " k " << k;
    }
    EXPECT_EQ(t.count(1.0), 0);
    EXPECT_EQ(t.count(0.0), n);
    // round(N (1 - t)) as it reads, away from ties.
    for (int i = 0; i < 1000; ++i) {
      const double tr = unit(rng);
      const double x = n * (1.0 - tr);
      if (std::abs(x - std::floor(x) - 0.5) < 1e-9) continue;
      ASSERT_EQ(t.count(tr), static_cast<int>(std::lround(x)));
    }
  }
}

TEST(VirtualPlane, SelectionMaskMustCoverThePlane) {
  VirtualPlane vp(PlaneConfig{4, 3, 8, Layout::compact, Policy::carry, PathKind::bayer});
  std::vector<Sample> s = {{glm::vec3(1), 0.5, 3, 10}};
  vp.fill(1, 1, s);
  const std::vector<std::uint8_t> small(11, 1), right(12, 1);
  Selection bad;
  bad.mask = &small;
  EXPECT_THROW(vp.scale_opacity(bad, 0.5), std::invalid_argument);
  Selection good;
  good.mask = &right;
  EXPECT_EQ(vp.scale_opacity(good, 0.5).pixels, 1u);
}

// The default plane (compact layout, Bayer path, carry policy) edits without
// the heap: reductions and intensifications rewrite counts in the pixel's
// block, and a refinement takes a larger block from the plane's arena.
TEST(VirtualPlane, EditsAndRefinementsMakeNoHeapAllocation) {
  if (!VPLANE_COUNTS_ALLOCATIONS) GTEST_SKIP() << "allocations are not counted under AddressSanitizer";
  for (bool stop : {false, true}) {
    PlaneConfig cfg{16, 16, 8, Layout::compact, Policy::carry, PathKind::bayer};
    cfg.stop_at_full = stop;
    VirtualPlane vp(cfg);
    std::mt19937_64 rng(11);
    for (int p = 0; p < 256; ++p) vp.fill(p % 16, p / 16, random_ray(rng, 40, 16));
    Selection sel;
    sel.classes.set(1).set(2);
    sel.folded = fold_classes(sel.classes);
    // Warm-up: the first call of a thread may set up its scratch.
    vp.scale_pixel(0, 0, sel, 0.5);
    std::vector<Replacement> reps(1);
    std::vector<Sample> fine;
    std::size_t edited = 0, refined = 0;
    const std::size_t before = heap_allocations.load();
    for (int p = 1; p < 256; ++p) {
      edited += vp.scale_pixel(p % 16, p / 16, sel, p % 2 ? 0.3 : 2.5).pixels;
      const auto recs = vp.samples(p % 16, p / 16);
      if (recs.size() < 2) continue;
      // Refine the first sample into two at its own depth key and the next.
      const SampleRecord& r = recs[0];
      if (recs[1].id <= r.id + 1) continue;
      fine.assign({Sample{glm::vec3(0.5f), 0.2, 1, r.id}, Sample{glm::vec3(0.7f), 0.3, 2, r.id + 1}});
      reps[0] = Replacement{r.id, fine};
      refined += vp.refine(p % 16, p / 16, reps).pixels;
    }
    const std::size_t made = heap_allocations.load() - before;
    EXPECT_GT(edited, 100u);
    EXPECT_GT(refined, 100u);
    // Refinements grow blocks inside arena chunks: a chunk now and then
    // (64 KiB, doubling), never one a pixel; edits none at all.
    EXPECT_LE(made, 4u) << "stop_at_full " << stop;
    ASSERT_EQ(vp.validate(), "");
  }
}

// Refinement under the carry policy is the paper's newstp with the rounding
// carried: A's cells go to the B's, B_i the share f_i of what A still has,
// so that after B_i the filled count is round(N (1 - T)) of the merged ray.
TEST(VirtualPlane, RefinementCountsAreNewstpWithTheRoundingCarried) {
  std::mt19937_64 rng(12);
  for (Layout lay : {Layout::compact, Layout::faithful})
    for (int trial = 0; trial < 200; ++trial) {
      VirtualPlane vp(PlaneConfig{1, 1, 8, lay, Policy::carry, PathKind::bayer});
      std::vector<Sample> ray = random_ray(rng, 6, 16);
      vp.fill(0, 0, ray);
      const std::size_t a = rng() % ray.size();
      std::vector<Sample> fine;
      const int m = 1 + static_cast<int>(rng() % 5);
      for (int i = 0; i < m; ++i) fine.push_back(random_sample(rng, ray[a].id + static_cast<std::uint32_t>(i)));
      const Replacement rep{ray[a].id, fine};
      const int n = 64;
      vp.refine(0, 0, std::span(&rep, 1));
      ASSERT_EQ(vp.validate(), "");
      // The merged sequence, and its carry counts computed here.
      std::vector<double> o;
      for (std::size_t j = 0; j < ray.size(); ++j) {
        if (j == a)
          for (const Sample& f : fine) o.push_back(static_cast<float>(sanitize_opacity(f.opacity)));
        else
          o.push_back(static_cast<float>(sanitize_opacity(ray[j].opacity)));
      }
      const auto recs = vp.samples(0, 0);
      ASSERT_EQ(recs.size(), o.size());
      double l = 1.0;
      int prev = 0, given = 0;
      for (std::size_t j = 0; j < o.size(); ++j) {
        l *= 1.0 - o[j];
        const int c = carry_filled(l, n);
        ASSERT_EQ(recs[j].count, c - prev) << "sample " << j;
        if (j >= a && j < a + fine.size()) given += c - prev;
        prev = c;
      }
      // The B's hold A's cells brought to their composite opacity: within
      // one cell of what A held, scaled by the paper's intensify/reduce.
      std::vector<double> ob(o.begin() + static_cast<std::ptrdiff_t>(a), o.begin() + static_cast<std::ptrdiff_t>(a + fine.size()));
      const double front = a > 0 ? std::exp([&] { double s = 0; for (std::size_t j = 0; j < a; ++j) s += std::log1p(-o[j]); return s; }()) : 1.0;
      EXPECT_NEAR(given, n * front * composite_opacity(ob), 1.0) << "trial " << trial;
    }
}

TEST(VirtualPlane, ReductionsAndIntensificationsMakeNoHeapAllocation) {
  if (!VPLANE_COUNTS_ALLOCATIONS) GTEST_SKIP() << "allocations are not counted under AddressSanitizer";
  PlaneConfig cfg{16, 16, 8, Layout::compact, Policy::carry, PathKind::bayer};
  cfg.stop_at_full = true;
  VirtualPlane vp(cfg);
  std::mt19937_64 rng(13);
  for (int p = 0; p < 256; ++p) vp.fill(p % 16, p / 16, random_ray(rng, 40, 16));
  Selection sel;
  sel.classes.set(0).set(3);
  sel.folded = fold_classes(sel.classes);
  sel.id_lo = 100;
  // Pixel by pixel, then by region (the list of changed pixels keeps its capacity).
  std::vector<PixelChange> changed;
  changed.reserve(256);
  const std::size_t before = heap_allocations.load();
  std::size_t edited = 0, by_region = 0;
  for (int round = 0; round < 6; ++round)
    for (int p = 0; p < 256; ++p) edited += vp.scale_pixel(p % 16, p / 16, sel, round % 2 ? 0.2 : 3.0).pixels;
  for (int round = 0; round < 6; ++round) {
    changed.clear();
    by_region += vp.scale_region(sel, round % 2 ? 0.2 : 3.0, changed).pixels;
  }
  EXPECT_EQ(heap_allocations.load() - before, 0u);
  EXPECT_GT(edited, 500u);
  EXPECT_GT(by_region, 500u);
  ASSERT_EQ(vp.validate(), "");
}

// The region edit is the per-pixel edit over the selection's rectangle and
// mask: the same records (counts, opacities, the samples it drops) in every
// pixel, the same totals, and the pixels it changed listed once each with
// what they report on their own. Every layout, path and policy, with and
// without stop_at_full.
TEST(VirtualPlane, RegionEditEqualsThePixelEdits) {
  std::mt19937_64 rng(31);
  const int w = 12, h = 9;
  for (Layout lay : {Layout::faithful, Layout::compact})
    for (PathKind path : {PathKind::scan, PathKind::bayer})
      for (Policy pol : {Policy::carry, Policy::paper})
        for (bool stop : {false, true}) {
          PlaneConfig cfg{w, h, 4, lay, pol, path};
          cfg.stop_at_full = stop;
          VirtualPlane a(cfg);
          for (int p = 0; p < w * h; ++p)
            if (p % 7 != 3) a.fill(p % w, p / w, random_ray(rng, 1 + static_cast<int>(rng() % 30), 16));
          VirtualPlane b = a.clone();
          std::vector<std::uint8_t> mask(static_cast<std::size_t>(w * h));
          for (auto& m : mask) m = rng() % 4 != 0;
          for (int round = 0; round < 4; ++round) {
            Selection sel;
            sel.x0 = 1 + round % 2;
            sel.y0 = round % 3;
            sel.x1 = w - round;
            sel.y1 = h - 1;
            sel.mask = round % 2 ? &mask : nullptr;
            sel.classes.set(static_cast<std::size_t>(round % 4));
            if (round == 3) sel.classes.set(70);  // a class above 63 folds onto bit 6
            sel.id_lo = round == 2 ? 64 : 0;
            sel.folded = fold_classes(sel.classes);
            const double factor = round % 2 ? 0.3 : 2.5;
            std::vector<PixelChange> changed;
            const EditStats ra = a.scale_region(sel, factor, changed);
            EditStats rb;
            std::vector<PixelChange> expect;
            for (int y = sel.y0; y < sel.y1; ++y)
              for (int x = sel.x0; x < sel.x1; ++x) {
                if (sel.mask && !mask[static_cast<std::size_t>(y * w + x)]) continue;
                const EditStats st = b.scale_pixel(x, y, sel, factor);
                rb += st;
                if (st.pixels > 0 || st.dropped_from != UINT32_MAX)
                  expect.push_back({x, y, st.pixels > 0, st.reopened > 0, st.dropped_from});
              }
            ASSERT_EQ(ra.pixels, rb.pixels);
            ASSERT_EQ(ra.samples, rb.samples);
            ASSERT_EQ(ra.cells_written, rb.cells_written);
            ASSERT_EQ(ra.reopened, rb.reopened);
            ASSERT_EQ(changed.size(), expect.size());
            for (std::size_t i = 0; i < changed.size(); ++i) {
              EXPECT_EQ(changed[i].x, expect[i].x);
              EXPECT_EQ(changed[i].y, expect[i].y);
              EXPECT_EQ(changed[i].edited, expect[i].edited);
              EXPECT_EQ(changed[i].reopened, expect[i].reopened);
              EXPECT_EQ(changed[i].dropped_from, expect[i].dropped_from);
            }
            for (int p = 0; p < w * h; ++p) {
              const auto sa = a.samples(p % w, p / w), sb = b.samples(p % w, p / w);
              ASSERT_EQ(sa.size(), sb.size());
              for (std::size_t j = 0; j < sa.size(); ++j) {
                ASSERT_EQ(sa[j].id, sb[j].id);
                ASSERT_EQ(sa[j].opacity, sb[j].opacity);
                ASSERT_EQ(sa[j].count, sb[j].count);
              }
              ASSERT_EQ(a.pixel(p % w, p / w), b.pixel(p % w, p / w));
              ASSERT_EQ(a.transmittance(p % w, p / w), b.transmittance(p % w, p / w));
            }
            ASSERT_EQ(a.validate(), "");
          }
        }
}

// validate() catches each invariant broken behind the interface, with a
// message that names it, and a clone taken before stays valid. Both
// layouts, both paths, both policies.
TEST(VirtualPlane, ValidateNamesEachBrokenInvariant) {
  using vplane::engine::PlaneTesting;
  using C = vplane::engine::plane_detail::Corruption;
  struct Case {
    C what;
    const char* name;
  };
  const Case cases[] = {{C::count, "count"}, {C::owner, "owner"}, {C::link, "link"}, {C::opacity, "opacity"},
                        {C::transmittance, "transmittance"}};
  std::mt19937_64 rng(41);
  for (Layout lay : {Layout::faithful, Layout::compact})
    for (PathKind path : {PathKind::scan, PathKind::bayer})
      for (Policy pol : {Policy::carry, Policy::paper})
        for (const Case& c : cases) {
          const bool runs = lay == Layout::compact && path == PathKind::bayer;
          // What each layout can have broken, and the words validate() must use.
          std::string want;
          switch (c.what) {
            case C::count: want = runs ? "sample count differs from its run" : "sample count differs from its cells"; break;
            case C::owner:
              if (runs && pol == Policy::paper) continue;  // the paper's counts are not a function of the opacities
              want = runs ? "count differs from the carry policy's" : "cell owned by an unknown sample";
              break;
            case C::link:
              if (lay != Layout::faithful) continue;
              want = "links";
              break;
            case C::opacity:
              want = runs ? "prefix transmittance differs" : pol == Policy::carry ? "count differs from the carry policy's"
                                                                                  : "pixel transmittance differs";
              break;
            case C::transmittance:
              want = runs ? "prefix transmittance differs" : "pixel transmittance differs";
              break;
          }
          VirtualPlane vp(PlaneConfig{2, 2, 4, lay, pol, path});
          // Rays of opaque samples, so that several own cells.
          for (int p = 0; p < 4; ++p) {
            std::vector<Sample> s;
            for (int i = 0; i < 8; ++i)
              s.push_back(Sample{glm::vec3(0.2f * (i % 5)), 0.2 + 0.05 * (rng() % 4), static_cast<std::uint8_t>(i % 3),
                                 static_cast<std::uint32_t>(16 * (i + 1))});
            vp.fill(p % 2, p / 2, s);
          }
          ASSERT_EQ(vp.validate(), "");
          const VirtualPlane before = vp.clone();
          ASSERT_TRUE(PlaneTesting::corrupt(vp, 1, 1, c.what))
              << layout_name(lay) << " " << path_kind_name(path) << " " << policy_name(pol) << " " << c.name;
          const std::string e = vp.validate();
          EXPECT_NE(e.find("pixel (1, 1)"), std::string::npos) << e;
          EXPECT_NE(e.find(want), std::string::npos)
              << layout_name(lay) << " " << path_kind_name(path) << " " << policy_name(pol) << " " << c.name << ": " << e;
          EXPECT_EQ(before.validate(), "");
        }
}

// The carry policy's colour error, computed here without the plane: with
// F_j = 1 - T_j (the product of (1 - O) multiplied here), c_j = round(N F_j)
// and d_j = c_j / N - F_j, the plane's colour minus the exact composite of
// the same 8-bit colours is sum_j d_j (C_j - C_{j+1}) (Abel summation),
// which the plane must reproduce to float rounding. Its absolute value is
// at most sum_j |d_j| |C_j - C_{j+1}|, which is at most carry_bound =
// TV / 2N (checked against the total variation summed here). Rays of random
// colours (large TV) and of smooth colours (TV near C, where the bound is
// C / 2N and bites).
// The paper's policy against a model written from its text, not from the
// plane: a sample of fraction f of c candidate cells takes floor(c f);
// filling, each sample takes its share of the vacant cells; a reduction of A
// from O to O' keeps floor(n_A O' / O) and the freed cells flow through the
// samples behind, each taking its share of what still flows, the rest
// vacant; an intensification takes q = (O' - O) / (1 - O) of every later
// sample's cells and of the vacant ones; a refinement brings A to the fine
// samples' composite opacity that way, then B_i takes
// f_i = o_i / (1 - prod_{j >= i} (1 - o_j)) of A's cells still to give
// (the last takes the rest). Seeded random sequences on both layouts and
// paths, K = 4 and 8: every count, every filled total and every pixel
// equal after every step, and every pixel within the floor-loss bound of
// the exact composite.
namespace paper_model {
struct Rec {
  std::uint32_t id;
  float o;
  int count;
  glm::dvec3 rgb;  // as the plane keeps it: 8 bits a channel
};
int share(int c, double f) {
  if (!(f > 0.0) || c <= 0) return 0;
  if (f >= 1.0) return c;
  return std::min(c, static_cast<int>(std::floor(c * f + 1e-9)));
}
struct Pixel {
  int n;
  std::vector<Rec> r;
  int filled() const {
    int f = 0;
    for (const Rec& q : r) f += q.count;
    return f;
  }
  void fill(const Sample& s) {
    const float o = static_cast<float>(s.opacity);
    r.push_back({s.id, o, share(n - filled(), o),
                 glm::dvec3(std::lround(s.colour.r * 255.0), std::lround(s.colour.g * 255.0), std::lround(s.colour.b * 255.0))});
  }
  void reduce(std::size_t a, float o) {
    const double was = r[a].o;
    r[a].o = o;
    const int have = r[a].count;
    if (have == 0) return;
    const int keep = was > 0.0 ? share(have, double(o) / was) : 0;
    int pool = have - keep;
    r[a].count = keep;
    for (std::size_t j = a + 1; j < r.size() && pool > 0; ++j) {
      const int t = share(pool, r[j].o);
      r[j].count += t;
      pool -= t;
    }
  }
  void intensify(std::size_t a, float o) {
    const double was = r[a].o;
    r[a].o = o;
    const double q = was >= 1.0 || !(o > was) ? 0.0 : std::clamp((double(o) - was) / (1.0 - was), 0.0, 1.0);
    int got = share(n - filled(), q);
    for (std::size_t j = a + 1; j < r.size(); ++j) {
      const int t = share(r[j].count, q);
      r[j].count -= t;
      got += t;
    }
    r[a].count += got;
  }
  void set(std::size_t a, float o) {
    if (o < r[a].o) reduce(a, o);
    else if (o > r[a].o) intensify(a, o);
  }
  void refine(std::size_t a, const std::vector<Sample>& fine) {
    std::vector<double> ob;
    double t = 1.0;
    for (const Sample& s : fine) {
      ob.push_back(static_cast<float>(s.opacity));
      t *= 1.0 - ob.back();
    }
    set(a, static_cast<float>(1.0 - t));
    int m = r[a].count;
    std::vector<Rec> b;
    for (std::size_t i = 0; i < fine.size(); ++i) {
      double suffix = 1.0;
      for (std::size_t j = i; j < fine.size(); ++j) suffix *= 1.0 - ob[j];
      const int take = i + 1 == fine.size() ? m : share(m, ob[i] / (1.0 - suffix));
      m -= take;
      const Sample& s = fine[i];
      b.push_back({s.id, static_cast<float>(s.opacity), take,
                   glm::dvec3(std::lround(s.colour.r * 255.0), std::lround(s.colour.g * 255.0), std::lround(s.colour.b * 255.0))});
    }
    r.erase(r.begin() + static_cast<std::ptrdiff_t>(a));
    r.insert(r.begin() + static_cast<std::ptrdiff_t>(a), b.begin(), b.end());
  }
};
}  // namespace paper_model

TEST(VirtualPlane, PaperPolicyCountsAreThePapersFormulas) {
  std::uniform_real_distribution<double> u(0.02, 0.7);
  for (Layout layout : {Layout::faithful, Layout::compact})
    for (PathKind path : {PathKind::scan, PathKind::bayer})
      for (int k : {4, 8}) {
        SCOPED_TRACE(std::string(layout_name(layout)) + " " + std::string(path_kind_name(path)) + " K" + std::to_string(k));
        std::mt19937_64 rng(900 + k);
        VirtualPlane plane(PlaneConfig{1, 1, k, layout, Policy::paper, path});
        paper_model::Pixel model{k * k, {}};
        std::vector<Sample> ray;
        for (int i = 0; i < 12; ++i) {
          Sample s{glm::vec3(u(rng), u(rng), u(rng)), u(rng), static_cast<std::uint8_t>(i % 4), static_cast<std::uint32_t>(64 * (i + 1))};
          ray.push_back(s);
          model.fill(s);
        }
        plane.fill(0, 0, ray);
        for (int step = 0; step <= 60; ++step) {
          const auto recs = plane.samples(0, 0);
          ASSERT_EQ(recs.size(), model.r.size()) << "step " << step;
          glm::dvec3 sum(0.0);
          for (std::size_t j = 0; j < recs.size(); ++j) {
            ASSERT_EQ(recs[j].id, model.r[j].id) << "step " << step;
            ASSERT_EQ(int(recs[j].count), model.r[j].count) << "step " << step << " record " << j;
            sum += double(model.r[j].count) * model.r[j].rgb;
          }
          ASSERT_EQ(plane.filled(0, 0), model.filled());
          const glm::vec4 px = plane.pixel(0, 0);
          const double n = double(k * k);
          for (int ch = 0; ch < 3; ++ch) ASSERT_NEAR(px[ch], sum[ch] / (255.0 * n), 1e-6);
          ASSERT_NEAR(px.a, model.filled() / n, 1e-6);
          ASSERT_EQ(plane.validate(), "");
          // The floor-loss bound against the exact composite of the same
          // opacities and 8-bit colours. A floor only ever takes fewer cells
          // than the exact share, so the net never holds more cells than
          // the exact composite. Filling, the vacant cells v obey
          // v_k < v_{k-1} (1 - o_k) + 1, so the deficit is below one cell a
          // sample: N alpha_exact - filled < R, the records held. The paper's
          // edits move deficits through the same shares (factors at most
          // 1) and make new ones: the bound R is what this test states for
          // them too, and seeded sequences keep it (worst deficit 0.35 R
          // over these 8 x 61 steps). A channel is within R cells of the
          // largest colour.
          {
            double t = 1.0, cmax = 0.0;
            glm::dvec3 exact(0.0);
            for (const auto& q : model.r) {
              exact += t * double(q.o) * q.rgb / 255.0;
              t *= 1.0 - double(q.o);
              for (int ch = 0; ch < 3; ++ch) cmax = std::max(cmax, q.rgb[ch] / 255.0);
            }
            const double bound = double(model.r.size()) / n;
            EXPECT_LE(px.a, 1.0 - t + 1e-6) << "step " << step;
            EXPECT_GT(px.a, 1.0 - t - bound) << "step " << step;
            for (int ch = 0; ch < 3; ++ch)
              EXPECT_NEAR(px[ch], exact[ch], bound * cmax + 1e-6) << "step " << step << " channel " << ch;
          }
          if (step == 60) break;
          const unsigned op = static_cast<unsigned>(rng() % 3);
          // Refinements in front, where the cells are; edits there half the time.
          const bool front = op == 2 || rng() % 2;
          const std::size_t a = front ? rng() % std::min<std::size_t>(4, recs.size()) : rng() % recs.size();
          const std::uint32_t id = recs[a].id;
          switch (op) {
            case 0: {
              const float o = static_cast<float>(model.r[a].o * u(rng));
              plane.reduce(0, 0, id, o);
              model.reduce(a, o);
              break;
            }
            case 1: {
              const float o = static_cast<float>(model.r[a].o + (1.0 - model.r[a].o) * u(rng));
              plane.intensify(0, 0, id, o);
              model.intensify(a, o);
              break;
            }
            default: {  // up to 3 fine samples between the neighbours
              const std::uint32_t lo = a > 0 ? recs[a - 1].id + 1 : 0;
              const std::uint32_t hi = a + 1 < recs.size() ? recs[a + 1].id : id + 64;
              if (hi - lo < 3) break;
              std::vector<Sample> fine;
              for (std::uint32_t f = lo + static_cast<std::uint32_t>(rng() % 2); f < hi && fine.size() < 3; f += 1 + static_cast<std::uint32_t>(rng() % 3))
                fine.push_back(Sample{glm::vec3(u(rng), u(rng), u(rng)), u(rng), 1, f});
              const Replacement rep{id, fine};
              plane.refine(0, 0, std::span<const Replacement>(&rep, 1));
              model.refine(a, fine);
              break;
            }
          }
        }
      }
}

TEST(CarryBound, TheErrorIsTheAbelSumOfTheCountsRounding) {
  std::mt19937_64 rng(43);
  std::uniform_real_distribution<float> u(0.0f, 1.0f);
  for (Layout lay : {Layout::faithful, Layout::compact})
    for (int k : {4, 8, 16})
      for (int trial = 0; trial < 60; ++trial) {
        const int n = k * k;
        std::vector<Sample> ray = random_ray(rng, 1 + static_cast<int>(rng() % 40), 16);
        const bool smooth = trial % 2 == 1;
        if (smooth) {  // one colour, drifting slowly: TV about the colour itself
          const glm::vec3 c0(u(rng), u(rng), u(rng));
          for (std::size_t i = 0; i < ray.size(); ++i)
            ray[i].colour = glm::clamp(c0 + glm::vec3(0.002f * static_cast<float>(i)), 0.0f, 1.0f);
        }
        VirtualPlane vp(PlaneConfig{1, 1, k, lay, Policy::carry, PathKind::bayer});
        vp.fill(0, 0, ray);
        const glm::vec4 px = vp.pixel(0, 0);
        double t = 1.0;
        std::vector<double> d;
        std::vector<glm::dvec3> col;
        glm::dvec3 exact(0.0);
        for (const Sample& s : ray) {
          const float o = static_cast<float>(sanitize_opacity(s.opacity));
          const glm::dvec3 c(quantize_channel(s.colour.r) / 255.0, quantize_channel(s.colour.g) / 255.0,
                             quantize_channel(s.colour.b) / 255.0);
          exact += c * (t * double(o));
          t *= 1.0 - double(o);
          const double f = 1.0 - t;
          d.push_back(std::floor(n * f + 0.5) / n - f);
          col.push_back(c);
        }
        for (int ch = 0; ch < 3; ++ch) {
          double abel = 0.0, sharp = 0.0, tv = 0.0;
          for (std::size_t j = 0; j < col.size(); ++j) {
            const double next = j + 1 < col.size() ? col[j + 1][ch] : 0.0;
            abel += d[j] * (col[j][ch] - next);
            sharp += std::abs(d[j]) * std::abs(col[j][ch] - next);
            tv += std::abs(col[j][ch] - next);
            ASSERT_LE(std::abs(d[j]), 0.5 / n + 1e-12);
          }
          const double err = double(px[ch]) - exact[ch];
          // The plane's colour is a float: 2^-24 relative, plus the sums here.
          ASSERT_NEAR(err, abel, 1e-6) << layout_name(lay) << " K " << k << " trial " << trial << " ch " << ch;
          ASSERT_LE(sharp, tv / (2.0 * n) + 1e-12);
          ASSERT_LE(std::abs(abel), sharp + 1e-12);
          if (ch == 0) {
            double worst = 0.0;
            for (int c2 = 0; c2 < 3; ++c2) {
              double tv2 = 0.0;
              for (std::size_t j = 0; j < col.size(); ++j)
                tv2 += std::abs(col[j][c2] - (j + 1 < col.size() ? col[j + 1][c2] : 0.0));
              worst = std::max(worst, tv2);
            }
            ASSERT_NEAR(vplane::engine::carry_bound(vp.samples(0, 0), n), worst / (2.0 * n), 1e-12);
            ASSERT_NEAR(vplane::engine::carry_bound(std::span<const Sample>(ray), n), worst / (2.0 * n), 1e-12);
          }
          if (smooth) ASSERT_LE(tv, 1.2);  // the bound bites: at most 0.6 / N
        }
        ASSERT_NEAR(double(px.a), 1.0 - t + d.back(), 1e-6);
      }
}

// The kept image multiplies by reciprocals (plane_detail::PixelScale)
// instead of dividing: every colour sum and filled count a plane of any K
// can hold gives the float the division gives.
TEST(PixelScale, EqualsTheDivisionForEverySumAndK) {
  for (int k = 2; k <= 64; ++k) {
    const int n = k * k;
    const plane_detail::PixelScale scale(n);
    std::uint32_t sum[3];
    for (std::uint32_t s = 0; s <= 255u * std::uint32_t(n); ++s) {
      sum[0] = sum[1] = sum[2] = s;
      const int filled = static_cast<int>(s % std::uint32_t(n + 1));
      const glm::vec4 p = scale(sum, filled);
      ASSERT_EQ(p.r, static_cast<float>(s / (255.0 * n))) << "K = " << k << ", sum " << s;
      ASSERT_EQ(p.a, static_cast<float>(filled / double(n))) << "K = " << k << ", filled " << filled;
    }
  }
}

// The fill quantizes the three channels in SSE2 lanes (quantize_rgb), other
// callers one channel at a time (quantize_channel): both must give
// lround(255 c) of the float product, 0 for NaN and c <= 0, 255 for
// c >= 1. Checked on every
// float within 4096 ulps of each rounding boundary (n + 1/2) / 255 and of
// each level n / 255, on 2^20 random bit patterns (NaN, Inf, negatives,
// huge values among them) and on the special values.
TEST(Quantize, LanesAndScalarEqualLroundOfTheProduct) {
  const auto reference = [](float c) -> int {
    if (!(c > 0.0f)) return 0;
    if (c >= 1.0f) return 255;
    return static_cast<int>(std::lround(static_cast<double>(c * 255.0f)));
  };
  std::size_t checked = 0;
  const auto check = [&](float a, float b, float c) {
    std::uint8_t rgb[3];
    quantize_rgb(glm::vec3(a, b, c), rgb);
    const float v[3] = {a, b, c};
    for (int ch = 0; ch < 3; ++ch) {
      ASSERT_EQ(int(quantize_channel(v[ch])), reference(v[ch])) << "c = " << v[ch];
      ASSERT_EQ(int(rgb[ch]), reference(v[ch])) << "channel " << ch << ", c = " << v[ch];
    }
    ++checked;
  };
  const auto next = [](float x, int k) {
    for (; k > 0; --k) x = std::nextafter(x, 2.0f);
    for (; k < 0; ++k) x = std::nextafter(x, -2.0f);
    return x;
  };
  for (int n = 0; n <= 255; ++n)
    for (const double centre : {(n + 0.5) / 255.0, n / 255.0}) {
      float x = next(static_cast<float>(centre), -4096);
      for (int k = 0; k <= 8192; ++k, x = std::nextafter(x, 2.0f)) check(x, next(x, 1), next(x, -1));
    }
  std::mt19937 rng(7);
  for (int i = 0; i < (1 << 20); ++i) {
    float v[3];
    for (float& f : v) {
      const std::uint32_t bits = rng();
      std::memcpy(&f, &bits, sizeof f);
    }
    check(v[0], v[1], v[2]);
  }
  const float inf = std::numeric_limits<float>::infinity(), nan = std::numeric_limits<float>::quiet_NaN();
  check(nan, inf, -inf);
  check(-0.0f, 0.0f, 1.0f);
  check(std::numeric_limits<float>::denorm_min(), std::numeric_limits<float>::max(), -nan);
  EXPECT_EQ(checked, std::size_t(256) * 2 * 8193 + (std::size_t(1) << 20) + 3);
}
