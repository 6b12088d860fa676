// Splatting (engine/splat.h): the footprint table, the id numbering, the
// splatted virtual plane against the exact splat composite at every frame,
// edits that touch only the selection, refinement against a direct fine
// splat, and seeded sequences of edits and refinements.
#include <gtest/gtest.h>

#include <algorithm>
#include <cmath>
#include <random>

#include <glm/geometric.hpp>
#include <tbb/global_control.h>

#include "datasets/transfer_function.h"
#include "engine/compositor.h"
#include "engine/renderer.h"
#include "engine/splat.h"
#include "tests/worlds.h"

using namespace vplane;

namespace {

struct World {
  std::unique_ptr<engine::Scene> scene;
  engine::SceneState base;
};

enum class Cam { ortho_z, ortho, persp };

// Depth key of the volume's centre on the central ray (keys count from the
// camera's t = 0, which differs between cameras).
std::uint32_t centre_key(const engine::Scene& s) {
  const engine::Ray r = s.camera().ray(s.width() / 2, s.height() / 2);
  return static_cast<std::uint32_t>(glm::dot(0.5 * s.camera().box() - r.origin, r.dir) / s.step_world());
}

World make_world(Cam kind, double termination, datasets::Dims d = {20, 18, 32}) {
  auto full = shells(7, d);
  auto coarse = std::make_shared<datasets::Volume>(datasets::compress_pairs(*full, 2));
  const glm::dvec3 sp(1.0);
  engine::Camera cam = kind == Cam::ortho_z ? engine::Camera::ortho_z(full->dims(), sp)
                       : kind == Cam::ortho ? engine::Camera::ortho(full->dims(), sp, {0.3, -0.2, 1.0}, {0, 1, 0}, 22, 20)
                                            : engine::Camera::perspective(full->dims(), sp, {10, 9, -40}, {10, 9, 16},
                                                                          {0, 1, 0}, 30.0, 22, 20);
  engine::SceneOptions o;
  o.termination = termination;
  World w;
  w.scene = std::make_unique<engine::Scene>(cam, std::vector<engine::LevelSpec>{{full, 1, "full"}, {coarse, 2, "z/2"}},
                                            datasets::TransferFunction::sloth_default(), o);
  w.base.base = 1;
  return w;
}

engine::RendererOptions options(int rate, int zoom) {
  engine::RendererOptions ro;
  ro.plane.rate = rate;
  ro.splat.zoom = zoom;
  return ro;
}

// The carry bound of every ray point, from the exact splat's samples of the
// same state (colour TV over 2N, half an 8-bit step), and the largest over
// the points of each pixel of an image at `zoom`.
std::vector<double> bounds(const engine::Splatter& sp, const engine::SceneState& st, int cells, int zoom) {
  const int f = sp.zoom() / zoom, w = sp.width() / f, h = sp.height() / f;
  std::vector<double> out(static_cast<std::size_t>(w) * h, 0.0);
  std::vector<engine::Sample> s;
  engine::Counters c;
  for (int y = 0; y < sp.height(); ++y)
    for (int x = 0; x < sp.width(); ++x) {
      s.clear();
      sp.gather(st, x, y, 0, UINT32_MAX, 0.0, true, s, c);
      double& b = out[static_cast<std::size_t>(y / f) * w + x / f];
      b = std::max(b, engine::carry_bound(std::span<const engine::Sample>(s), cells) + 0.5 / 255.0 + 1e-5);
    }
  return out;
}

void expect_within(const std::vector<glm::vec4>& v, const std::vector<glm::vec4>& e, const std::vector<double>& bound,
                   double alpha_bound, double slack, const std::string& what) {
  ASSERT_EQ(v.size(), e.size()) << what;
  for (std::size_t i = 0; i < v.size(); ++i) {
    for (int ch = 0; ch < 3; ++ch)
      ASSERT_LE(std::abs(v[i][ch] - e[i][ch]), bound[i] + slack) << what << " pixel " << i << " channel " << ch;
    ASSERT_LE(std::abs(v[i].a - e[i].a), alpha_bound + slack) << what << " pixel " << i;
  }
}

}  // namespace

TEST(Splat, FootprintIntegratesToOneAndSlicesSumToOne) {
  World w = make_world(Cam::ortho_z, 1e-4);
  engine::Splatter sp(*w.scene, 0, {});
  // Over the disc: 2 pi integral of r k(r^2) dr.
  double disc = 0.0;
  const double r = sp.options().radius;
  const int n = 20000;
  for (int i = 0; i < n; ++i) {
    const double q = (i + 0.5) * r / n;
    disc += 2.0 * M_PI * q * sp.footprint(q * q) * r / n;
  }
  EXPECT_NEAR(disc, 1.0, 2e-3);
  EXPECT_EQ(sp.footprint(r * r), 0.0);
  // A unit lattice of footprints sums to about one anywhere (a slab
  // absorbs as the ray caster's samples do).
  for (double ox : {0.0, 0.25, 0.5})
    for (double oy : {0.0, 0.3}) {
      double s = 0.0;
      for (int j = -3; j <= 3; ++j)
        for (int i = -3; i <= 3; ++i) s += sp.footprint((i - ox) * (i - ox) + (j - oy) * (j - oy));
      EXPECT_NEAR(s, 1.0, 0.03) << ox << "," << oy;  // the truncated Gaussian sums to 1.02 at the lattice points
    }
}

TEST(Splat, IdsDecodeAndIncreaseAlongEveryRay) {
  for (Cam cam : {Cam::ortho_z, Cam::ortho, Cam::persp}) {
    World w = make_world(cam, 0.0);
    engine::Splatter sp(*w.scene, 1, {2, 0.6, 1.6});
    engine::SceneState st = w.base;
    engine::Refinement r;
    r.region = {0, 0, w.scene->width() / 2, w.scene->height(), nullptr};
    r.key_lo = centre_key(*w.scene) - 11;
    r.key_hi = centre_key(*w.scene) + 9;
    r.level = 0;
    st.refinements.push_back(r);
    std::vector<engine::Sample> s;
    engine::Counters c;
    std::size_t samples = 0, fine = 0;
    for (int y = 0; y < sp.height(); ++y)
      for (int x = 0; x < sp.width(); ++x) {
        s.clear();
        sp.gather(st, x, y, 0, UINT32_MAX, 0.0, false, s, c);
        samples += s.size();
        for (std::size_t i = 0; i < s.size(); ++i) {
          if (i > 0) {
            ASSERT_LT(s[i - 1].id, s[i].id) << "point " << x << "," << y;
          }
          const auto v = sp.decode(s[i].id);
          ASSERT_EQ(v.id, s[i].id);
          fine += v.level == 0;
          const auto& d = w.scene->level(v.level).volume->dims();
          ASSERT_TRUE(v.index[0] >= 0 && v.index[0] < d.x && v.index[1] >= 0 && v.index[1] < d.y && v.index[2] >= 0 &&
                      v.index[2] < d.z);
          // A z/2 voxel's subtree is itself and its two children.
          ASSERT_EQ(v.span, v.level == 1 ? 3u : 1u);
          if (v.level == 0) {
            const auto parent = sp.decode(s[i].id - 1 - (s[i].id % 3 == 2 ? 1 : 0));
            ASSERT_EQ(parent.level, 1);
            ASSERT_EQ(parent.index[2], v.index[2] / 2);
            ASSERT_EQ(parent.index[0], v.index[0]);
          }
          ASSERT_LT(s[i].opacity, 1.0 + 1e-12);
          ASSERT_GT(s[i].opacity, 0.0);
        }
        // A continued gather from any id gives the tail.
        if (s.size() > 3) {
          std::vector<engine::Sample> t;
          sp.gather(st, x, y, s[2].id + 1, UINT32_MAX, 0.0, false, t, c);
          ASSERT_EQ(t.size(), s.size() - 3);
          for (std::size_t i = 0; i < t.size(); ++i) ASSERT_EQ(t[i].id, s[i + 3].id);
        }
      }
    EXPECT_GT(samples, 1000u);
    EXPECT_GT(fine, 100u);
  }
}

// The splatted plane against the exact splat composite, at frame K (the
// scene's size) and at the finer frames, from one plane.
TEST(Splat, PlaneMatchesExactSplatAtEveryFrame) {
  for (Cam cam : {Cam::ortho_z, Cam::ortho, Cam::persp}) {
    World w = make_world(cam, 0.0);
    const int K = 8, zoom = 4;  // nets of 2 x 2 cells; frames 8, 4, 2
    auto vp = engine::make_renderer(engine::Method::splat_vp, *w.scene, w.base, options(K, zoom));
    auto ex = engine::make_renderer(engine::Method::splat_exact, *w.scene, w.base, options(K, zoom));
    engine::Counters c;
    vp->render(c);
    ex->render(c);
    ASSERT_EQ(vp->validate(), "");
    ASSERT_EQ(vp->max_zoom(), zoom);
    engine::Splatter sp(*w.scene, 1, options(K, zoom).splat);
    const std::size_t bytes = vp->bytes().total();
    for (int z : {1, 2, 4}) {
      const auto v = vp->image_at(z), e = ex->image_at(z);
      ASSERT_EQ(v.size(), static_cast<std::size_t>(w.scene->width() * z) * w.scene->height() * z);
      // A pixel of a frame averages nets of 4 cells: each within half a
      // cell of its points' opacity.
      expect_within(v, e, bounds(sp, w.base, K * K / (zoom * zoom), z), 0.5 / 4 + 1e-6, 0.0,
                    "camera " + std::to_string(int(cam)) + " zoom " + std::to_string(z));
      EXPECT_EQ(vp->bytes().total(), bytes) << "taking a frame holds no extra bytes";
    }
    EXPECT_EQ(vp->image(), vp->image_at(1));
    EXPECT_THROW(vp->image_at(3), std::invalid_argument);
    // The same K at zoom 1: one 8 x 8 net per pixel, within 1/128 in alpha.
    auto vp1 = engine::make_renderer(engine::Method::splat_vp, *w.scene, w.base, options(K, 1));
    auto ex1 = engine::make_renderer(engine::Method::splat_exact, *w.scene, w.base, options(K, 1));
    vp1->render(c);
    ex1->render(c);
    engine::Splatter sp1(*w.scene, 1, {});
    expect_within(vp1->image(), ex1->image(), bounds(sp1, w.base, K * K, 1), 0.5 / 64 + 1e-6, 0.0, "zoom 1");
    // The plane's cells: at most one K x K net per pixel at every zoom
    // (nets are allocated where footprints land).
    const std::size_t most = static_cast<std::size_t>(w.scene->width()) * w.scene->height() * K * K * 2;
    EXPECT_LE(vp->bytes().part("cells"), most);
    EXPECT_LE(vp1->bytes().part("cells"), most);
    EXPECT_NEAR(double(vp->bytes().part("cells")), double(vp1->bytes().part("cells")), 0.05 * double(most));
  }
}

TEST(Splat, ExactSplatOfASlabAbsorbsLikeTheRayCaster) {
  // A uniform block: its interior pixels composite about as the ray
  // caster's samples do (the footprints of a slice sum to about one).
  auto v = std::make_shared<datasets::Volume>(datasets::Dims{16, 16, 12}, -1000.0f);
  for (std::int64_t z = 2; z < 10; ++z)
    for (std::int64_t y = 0; y < 16; ++y)
      for (std::int64_t x = 0; x < 16; ++x) v->at(x, y, z) = -100.0f;  // fat
  engine::SceneOptions o;
  o.shading.enabled = false;
  o.termination = 0.0;
  engine::Scene scene(engine::Camera::ortho_z(v->dims(), glm::dvec3(1.0)), {{v, 1, "full"}},
                      datasets::TransferFunction::sloth_default(), o);
  engine::SceneState st;
  auto ex = engine::make_renderer(engine::Method::exact, scene, st);
  auto sx = engine::make_renderer(engine::Method::splat_exact, scene, st);
  engine::Counters c;
  ex->render(c);
  sx->render(c);
  const auto a = ex->image(), b = sx->image();
  for (int y = 4; y < 12; ++y)
    for (int x = 4; x < 12; ++x) {
      const std::size_t i = static_cast<std::size_t>(y) * 16 + x;
      EXPECT_NEAR(b[i].a, a[i].a, 0.03 * a[i].a) << x << "," << y;
      EXPECT_GT(a[i].a, 0.05f);
    }
}

// With a footprint radius of half a voxel, an ortho-z point at a voxel
// column's centre sees only that column: refining the whole image to the
// full data gives the direct full-data splat exactly.
TEST(Splat, RefinementReproducesADirectFineSplat) {
  World w = make_world(Cam::ortho_z, 0.0);
  engine::RendererOptions ro = options(8, 1);
  ro.splat.radius = 0.5;
  ro.splat.sigma = 0.3;
  auto vp = engine::make_renderer(engine::Method::splat_vp, *w.scene, w.base, ro);
  auto ex = engine::make_renderer(engine::Method::splat_exact, *w.scene, w.base, ro);
  engine::SceneState fine;
  fine.base = 0;
  auto direct = engine::make_renderer(engine::Method::splat_exact, *w.scene, fine, ro);
  engine::Counters c;
  vp->render(c);
  ex->render(c);
  direct->render(c);
  engine::Refinement r;
  r.region = {0, 0, w.scene->width(), w.scene->height(), nullptr};
  r.level = 0;
  vp->refine(r, c);
  ex->refine(r, c);
  EXPECT_EQ(ex->image(), direct->image());
  engine::Splatter sp(*w.scene, 0, ro.splat);
  expect_within(vp->image(), direct->image(), bounds(sp, fine, 64, 1), 0.5 / 64 + 1e-6, 0.0, "refined vp");
  ASSERT_EQ(vp->validate(), "");
}

// Seeded sequences of reductions, intensifications and refinements (by
// class, region and depth): splat-vp stays within its bound of splat-exact,
// and ray points outside each selection keep their cells bit for bit.
TEST(Splat, SeededEditSequencesStayWithinTheBound) {
  const auto skin = datasets::TransferFunction::sloth_default().find("skin");
  const auto heart = datasets::TransferFunction::sloth_default().find("heart");
  for (Cam cam : {Cam::ortho_z, Cam::persp})
    for (double term : {0.0, 1e-4}) {
      World w = make_world(cam, term);
      const int K = 8, zoom = 2;
      auto vp = engine::make_renderer(engine::Method::splat_vp, *w.scene, w.base, options(K, zoom));
      auto ex = engine::make_renderer(engine::Method::splat_exact, *w.scene, w.base, options(K, zoom));
      engine::Counters c;
      vp->render(c);
      ex->render(c);
      engine::Splatter sp(*w.scene, 1, options(K, zoom).splat);
      std::mt19937_64 rng(11 + static_cast<int>(cam));
      const int W = w.scene->width(), H = w.scene->height();
      const int kc = static_cast<int>(centre_key(*w.scene));
      std::uniform_int_distribution<int> ux(0, W - 1), uy(0, H - 1), uk(kc - 16, kc + 16), ul(1, 30);
      std::size_t changed = 0, refined = 0;
      for (int k = 0; k < 10; ++k) {
        int x0 = ux(rng), x1 = ux(rng), y0 = uy(rng), y1 = uy(rng);
        if (x0 > x1) std::swap(x0, x1);
        if (y0 > y1) std::swap(y0, y1);
        const engine::Region g{x0, y0, x1 + 1, y1 + 1, nullptr};
        const auto before = vp->image_at(zoom), exact_before = ex->image();
        // Points holding no sample an edit selects (by region, class and
        // depth) must keep their cells.
        std::vector<char> untouched;
        engine::Counters ec;
        if (k % 3 == 2) {
          engine::Refinement r;
          r.region = g;
          r.key_lo = static_cast<std::uint32_t>(uk(rng));
          r.key_hi = r.key_lo + static_cast<std::uint32_t>(ul(rng));
          r.level = 0;
          vp->refine(r, ec);
          refined += ec.pixels;
          ex->refine(r, c);
        } else {
          engine::OpacityEdit e;
          e.region = g;
          if (k % 3 == 0) e.classes.set(static_cast<std::size_t>(k % 2 ? heart : skin));
          e.factor = k == 0 ? 0.0 : k % 2 ? 3.0 : 0.4;
          if (k == 4) e.key_lo = static_cast<std::uint32_t>(kc - 6), e.key_hi = static_cast<std::uint32_t>(kc + 10);
          std::vector<engine::Sample> held;
          for (int y = 0; y < H * zoom; ++y)
            for (int x = 0; x < W * zoom; ++x) {
              held.clear();
              engine::Counters gc;
              sp.gather(vp->state(), x, y, 0, UINT32_MAX, 0.0, term > 0.0, held, gc);
              bool any = false;
              const engine::Ray ray = sp.ray(x, y);
              for (const auto& h : held) any = any || e.selects(x / zoom, y / zoom, W, h.class_id, sp.key(ray, sp.decode(h.id)));
              untouched.push_back(!any);
            }
          vp->edit(e, ec);
          ex->edit(e, c);
        }
        changed += ex->image() != exact_before;
        const auto after = vp->image_at(zoom);
        std::size_t kept = 0;
        for (int y = 0; y < H * zoom; ++y)
          for (int x = 0; x < W * zoom; ++x) {
            const std::size_t i = static_cast<std::size_t>(y) * W * zoom + x;
            if (!g.contains(x / zoom, y / zoom, W)) {
              ASSERT_EQ(before[i], after[i]) << "step " << k;
            } else if (!untouched.empty() && untouched[i]) {
              ASSERT_EQ(before[i], after[i]) << "step " << k << ": a point without selected samples changed";
              ++kept;
            }
          }
        if (k == 3) {
          EXPECT_GT(kept, 0u) << "the class edit should leave some points of its region alone";
        }
        ASSERT_EQ(vp->validate(), "") << "step " << k;
        const int n = K * K / (zoom * zoom);
        const double slack = term > 0.0 ? term + 1.0 / n : 0.0;
        expect_within(vp->image_at(zoom), ex->image_at(zoom), bounds(sp, ex->state(), n, zoom), 0.5 / n + 1e-6, slack,
                      "step " + std::to_string(k));
      }
      EXPECT_GE(changed, 5u);
      EXPECT_GT(refined, 0u);
    }
}

// Progressive refinement pixel by pixel is the same as one refinement of
// those pixels' whole rays, for both splatting renderers and both layouts.
TEST(Splat, RefiningListedPixelsEqualsARefinementOfThem) {
  World w = make_world(Cam::ortho, 1e-4);
  for (engine::Layout layout : {engine::Layout::compact, engine::Layout::faithful}) {
    engine::RendererOptions ro = options(8, 2);
    ro.plane.layout = layout;
    for (engine::Method m : {engine::Method::splat_vp, engine::Method::splat_exact}) {
      auto a = engine::make_renderer(m, *w.scene, w.base, ro), b = engine::make_renderer(m, *w.scene, w.base, ro);
      engine::Counters c;
      a->render(c);
      b->render(c);
      std::vector<std::uint32_t> all;
      for (int i = 0; i < w.scene->width() * w.scene->height(); ++i) all.push_back(static_cast<std::uint32_t>(i));
      a->refine_pixels(all, 0, c);
      engine::Refinement r;
      r.region = {0, 0, w.scene->width(), w.scene->height(), nullptr};
      r.level = 0;
      b->refine(r, c);
      EXPECT_EQ(a->image_at(2), b->image_at(2)) << engine::method_name(m);
      EXPECT_EQ(a->validate(), "");
      EXPECT_THROW(a->refine_pixels(std::vector<std::uint32_t>{1u << 30}, 0, c), std::invalid_argument);
    }
  }
}

TEST(Splat, ImagesDoNotDependOnTheThreadCount) {
  World w = make_world(Cam::persp, 1e-4);
  std::vector<glm::vec4> img[2];
  for (int t : {1, 2}) {
    tbb::global_control gc(tbb::global_control::max_allowed_parallelism, static_cast<std::size_t>(t));
    auto vp = engine::make_renderer(engine::Method::splat_vp, *w.scene, w.base, options(8, 2));
    engine::Counters c;
    vp->render(c);
    engine::Refinement r;
    r.region = {2, 2, 12, 12, nullptr};
    r.level = 0;
    vp->refine(r, c);
    img[t - 1] = vp->image_at(2);
  }
  EXPECT_EQ(img[0], img[1]);
}

TEST(Splat, BadOptionsThrow) {
  World w = make_world(Cam::ortho_z, 1e-4);
  EXPECT_THROW(engine::make_renderer(engine::Method::splat_vp, *w.scene, w.base, options(8, 3)), std::invalid_argument);
  EXPECT_THROW(engine::make_renderer(engine::Method::splat_vp, *w.scene, w.base, options(8, 8)), std::invalid_argument);
  EXPECT_THROW(engine::Splatter(*w.scene, 1, {0, 0.6, 1.6}), std::invalid_argument);
  EXPECT_THROW(engine::Splatter(*w.scene, 1, {1, 0.6, 0.2}), std::invalid_argument);
  // An eye inside the box.
  auto full = shells(7);
  engine::Scene inside(engine::Camera::perspective(full->dims(), glm::dvec3(1.0), {10, 9, 16}, {10, 9, 30}, {0, 1, 0},
                                                   40.0, 16, 16),
                       {{full, 1, "full"}}, datasets::TransferFunction::sloth_default(), {});
  EXPECT_THROW(engine::Splatter(inside, 0, {}), std::invalid_argument);
}
