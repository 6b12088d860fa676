// The three renderers on one sampler, through seeded sequences of edits and
// refinements: sb and sb-array equal exact up to their 8-bit colours (and
// each other, and their visible-only variants, bit for bit), vp is within
// its rounding bound,
// pixels outside a selection do not change, edits sample the volume only
// where the method needs it, and images do not depend on the thread count.
#include <gtest/gtest.h>

#include <algorithm>
#include <cmath>
#include <random>

#include <tbb/global_control.h>

#include "datasets/materials.h"
#include "datasets/phantom.h"
#include "datasets/transfer_function.h"
#include "engine/renderer.h"
#include "engine/sample_buffer.h"
#include "tests/worlds.h"

using namespace vplane;

namespace {

struct World {
  std::unique_ptr<engine::Scene> scene;
  engine::SceneState base;
};

World make_world(std::shared_ptr<datasets::Volume> full, const engine::Camera& cam, engine::SceneOptions o) {
  auto coarse = std::make_shared<datasets::Volume>(datasets::compress_pairs(*full, 2));
  World w;
  w.scene = std::make_unique<engine::Scene>(cam, std::vector<engine::LevelSpec>{{full, 1, "full"}, {coarse, 2, "z/2"}},
                                            datasets::TransferFunction::sloth_default(), o);
  w.base.base = 1;
  return w;
}

int cls(const char* name) { return datasets::TransferFunction::sloth_default().find(name); }

// One step of a seeded sequence, applied to a renderer.
struct Step {
  bool refine = false;
  engine::OpacityEdit edit;
  engine::Refinement refinement;
};

std::vector<Step> random_steps(std::uint64_t seed, int w, int h, int n) {
  std::mt19937_64 rng(seed);
  std::vector<Step> steps;
  auto region = [&] {
    std::uniform_int_distribution<int> ux(0, w - 1), uy(0, h - 1);
    int x0 = ux(rng), x1 = ux(rng), y0 = uy(rng), y1 = uy(rng);
    if (x0 > x1) std::swap(x0, x1);
    if (y0 > y1) std::swap(y0, y1);
    return engine::Region{x0, y0, x1 + 1, y1 + 1, nullptr};
  };
  // The paper's four steps first, then random ones.
  Step red;
  red.edit.region = {0, h / 4, w, 3 * h / 4, nullptr};
  red.edit.classes.set(cls("skin")).set(cls("fat"));
  red.edit.factor = 0.0;
  Step inten;
  inten.edit.region = {w / 4, h / 4, 3 * w / 4, 3 * h / 4, nullptr};
  inten.edit.classes.set(cls("heart"));
  inten.edit.factor = 3.0;
  Step ref;
  ref.refine = true;
  ref.refinement.region = {w / 4, h / 4, 3 * w / 4, 3 * h / 4, nullptr};
  ref.refinement.key_lo = 0;
  ref.refinement.key_hi = 20;
  ref.refinement.level = 0;
  steps = {red, inten, ref};
  std::uniform_real_distribution<double> uf(0.0, 4.0);
  std::uniform_int_distribution<int> uc(0, 5), uk(0, 40);
  for (int i = 0; i < n; ++i) {
    Step s;
    if (i % 3 == 2) {
      s.refine = true;
      s.refinement.region = region();
      s.refinement.key_lo = static_cast<std::uint32_t>(uk(rng));
      s.refinement.key_hi = s.refinement.key_lo + 1 + static_cast<std::uint32_t>(uk(rng));
      s.refinement.level = 0;
    } else {
      s.edit.region = region();
      if (rng() % 2) s.edit.classes.set(static_cast<std::size_t>(uc(rng)));
      s.edit.factor = rng() % 4 == 0 ? 0.0 : uf(rng);
      if (rng() % 2) {
        s.edit.key_lo = static_cast<std::uint32_t>(uk(rng));
        s.edit.key_hi = s.edit.key_lo + 1 + static_cast<std::uint32_t>(uk(rng));
      }
    }
    steps.push_back(s);
  }
  return steps;
}

void apply(engine::Renderer& r, const Step& s, engine::Counters& c) {
  if (s.refine)
    r.refine(s.refinement, c);
  else
    r.edit(s.edit, c);
}

// The carry policy's bound for one pixel, from the exact samples of the
// same state: colour TV over 2N, plus half an 8-bit step.
double vp_bound(const engine::Scene& scene, const engine::SceneState& st, int x, int y, int n) {
  std::vector<engine::Sample> s;
  engine::Counters c;
  scene.walk(st, x, y, 0, 0.0, s, c);
  return engine::carry_bound(std::span<const engine::Sample>(s), n) + 0.5 / 255.0 + 1e-5;
}

void check_sequence(const World& w, const engine::RendererOptions& ro, std::uint64_t seed, double termination,
                    bool expect_continued = true) {
  const engine::Scene& sc = *w.scene;
  auto exact = engine::make_renderer(engine::Method::exact, sc, w.base);
  auto vp = engine::make_renderer(engine::Method::vp, sc, w.base, ro);
  // The same plane with rays walked to the scene's threshold and every
  // sample kept behind a full net: the images must not differ by a bit.
  engine::RendererOptions keep_all = ro, full = ro;
  keep_all.vp_rays = engine::VpRays::keep;
  full.vp_rays = engine::VpRays::full;
  auto vp_all = engine::make_renderer(engine::Method::vp, sc, w.base, keep_all);
  auto vp_full = engine::make_renderer(engine::Method::vp, sc, w.base, full);
  auto sb = engine::make_renderer(engine::Method::sb, sc, w.base);
  auto sa = engine::make_renderer(engine::Method::sb_array, sc, w.base);
  engine::RendererOptions visible;
  visible.sb_samples = engine::Keep::visible;
  auto sbv = engine::make_renderer(engine::Method::sb, sc, w.base, visible);
  auto sav = engine::make_renderer(engine::Method::sb_array, sc, w.base, visible);
  const std::vector<engine::Renderer*> all{exact.get(), vp.get(), vp_all.get(), vp_full.get(), sb.get(), sa.get(), sbv.get(), sav.get()};
  engine::Counters c;
  for (auto* r : all) r->render(c);
  const int n = ro.plane.rate * ro.plane.rate;
  const auto steps = random_steps(seed, sc.width(), sc.height(), 12);
  // The sequence must exercise what it claims to: covered pixels, edits
  // that change the image, refinements that touch pixels.
  std::size_t covered = 0, changed = 0, refined = 0, continued = 0;
  for (const auto& p : exact->image()) covered += p.a > 0.0f;
  EXPECT_GT(covered, exact->image().size() / 5);
  for (std::size_t k = 0; k <= steps.size(); ++k) {
    if (k > 0) {
      const Step& s = steps[k - 1];
      const auto before = vp->image();
      const auto exact_before = exact->image();
      for (auto* r : all) {
        engine::Counters ec;
        apply(*r, s, ec);
        if (r == vp.get() && s.refine) refined += ec.pixels;
        if (r == vp.get()) continued += ec.continued;
      }
      changed += exact->image() != exact_before;
      // vp pixels outside the selection are untouched, bit for bit.
      const auto after = vp->image();
      const engine::Region& g = s.refine ? s.refinement.region : s.edit.region;
      for (int y = 0; y < sc.height(); ++y)
        for (int x = 0; x < sc.width(); ++x)
          if (!g.contains(x, y, sc.width())) {
            const std::size_t i = static_cast<std::size_t>(y) * sc.width() + x;
            ASSERT_EQ(before[i], after[i]) << "step " << k << " pixel " << x << "," << y;
          }
    }
    ASSERT_EQ(vp->validate(), "") << "step " << k;
    ASSERT_EQ(vp_all->validate(), "") << "step " << k;
    ASSERT_EQ(vp_full->validate(), "") << "step " << k;
    ASSERT_EQ(vp->image(), vp_all->image()) << "dropping samples behind a full net changed the image at step " << k;
    ASSERT_EQ(vp_full->image(), vp_all->image()) << "stopping rays at a full net changed the image at step " << k;
    const auto e = exact->image(), v = vp->image(), b = sb->image(), a = sa->image();
    // The sample buffers' 8-bit colours: within 0.5/255 of exact times the
    // pixel's alpha, plus round-off (sb_excess, tests/worlds.h).
    EXPECT_LE(sb_excess(b, e), 0.0) << "sb step " << k;
    EXPECT_LE(sb_excess(a, e), 0.0) << "sb-array step " << k;
    EXPECT_EQ(b, a) << "sb and sb-array differ at step " << k;
    EXPECT_EQ(sbv->image(), b) << "sb with visible samples only differs at step " << k;
    EXPECT_EQ(sav->image(), b) << "sb-array with visible samples only differs at step " << k;
    if (k == steps.size()) {
      EXPECT_GE(changed, steps.size() / 3);
      EXPECT_GT(refined, 0u);
      if (termination > 0.0 && expect_continued) {
        EXPECT_GT(continued, 0u);
      }
    }
    if (ro.plane.policy != engine::Policy::carry) continue;
    const double slack = termination > 0.0 ? termination + 1.0 / n : 0.0;
    for (int y = 0; y < sc.height(); ++y)
      for (int x = 0; x < sc.width(); ++x) {
        const std::size_t i = static_cast<std::size_t>(y) * sc.width() + x;
        const double bound = vp_bound(sc, exact->state(), x, y, n) + slack;
        for (int ch = 0; ch < 3; ++ch)
          ASSERT_LE(std::abs(v[i][ch] - e[i][ch]), bound) << "step " << k << " pixel " << x << "," << y;
        ASSERT_LE(std::abs(v[i].a - e[i].a), 0.5 / n + 1e-6 + slack) << "step " << k << " pixel " << x << "," << y;
        // vp holds at least the samples exact composites (a ray reopened by
        // a reduction has been continued as far as exact goes).
        ASSERT_GE(v[i].a, e[i].a - 0.5 / n - 1e-6) << "step " << k << " pixel " << x << "," << y;
      }
  }
}

engine::RendererOptions plane(int rate, engine::Layout l = engine::Layout::compact,
                              engine::Policy p = engine::Policy::carry) {
  engine::RendererOptions ro;
  ro.plane.rate = rate;
  ro.plane.layout = l;
  ro.plane.policy = p;
  return ro;
}

}  // namespace

TEST(Renderers, SeededSequencesOrthoZWithoutTermination) {
  auto v = shells(1);
  engine::SceneOptions o;
  o.termination = 0.0;
  const World w = make_world(v, engine::Camera::ortho_z(v->dims(), v->spacing()), o);
  for (int k : {2, 8})
    for (auto l : {engine::Layout::compact, engine::Layout::faithful}) check_sequence(w, plane(k, l), 10 + k, 0.0);
}

TEST(Renderers, SeededSequencesWithEarlyTermination) {
  auto v = shells(2);
  engine::SceneOptions o;
  o.termination = 0.1;  // high, so that reductions reopen rays
  const World w = make_world(v, engine::Camera::ortho_z(v->dims(), v->spacing()), o);
  check_sequence(w, plane(8), 21, o.termination);
  check_sequence(w, plane(4, engine::Layout::compact, engine::Policy::paper), 22, o.termination);
  // The default threshold lies behind a full net (1e-4 < 1 / (2N)): vp's
  // rays stop where the net fills and edits drop what lies behind it.
  engine::SceneOptions d;
  const World wd = make_world(v, engine::Camera::ortho_z(v->dims(), v->spacing()), d);
  check_sequence(wd, plane(8), 23, d.termination, false);
  check_sequence(wd, plane(4), 24, d.termination, false);
  check_sequence(wd, plane(16, engine::Layout::faithful), 25, d.termination, false);
  // VTK's threshold (255/32767) lies between the full net at K = 8
  // (1/128) and its reserve (1/512): vp's rays walk past the scene's
  // threshold to the reserve, and the images stay those of the other ray
  // modes and within the bound of exact's, which stops at the threshold.
  engine::SceneOptions t;
  t.termination = 255.0 / 32767.0;
  const World wt = make_world(v, engine::Camera::ortho_z(v->dims(), v->spacing()), t);
  check_sequence(wt, plane(8), 26, t.termination, false);
  {
    // The same plane with rays to the scene's threshold: the stop is the
    // only difference, and the reserve's rays take more samples.
    engine::RendererOptions at_threshold = plane(8);
    at_threshold.vp_rays = engine::VpRays::threshold;
    auto e = engine::make_renderer(engine::Method::vp, *wt.scene, wt.base, at_threshold);
    auto p = engine::make_renderer(engine::Method::vp, *wt.scene, wt.base, plane(8));
    engine::Counters ce, cp;
    e->render(ce);
    p->render(cp);
    ASSERT_GT(ce.terminated, 0u);
    EXPECT_GT(cp.samples, ce.samples);
  }
}

TEST(Renderers, SeededSequencesOrthoAndPerspective) {
  auto v = shells(3);
  engine::SceneOptions o;
  o.termination = 0.05;
  o.step = 0.75;
  const World a = make_world(v, engine::Camera::ortho(v->dims(), v->spacing(), glm::dvec3(0.4, -0.3, 1.0),
                                                      glm::dvec3(0, 1, 0), 24, 20, 1.3), o);
  check_sequence(a, plane(8), 31, o.termination);
  const World b = make_world(v, engine::Camera::perspective(v->dims(), v->spacing(), glm::dvec3(22, 12, -22),
                                                            glm::dvec3(10, 9, 16), glm::dvec3(0, 1, 0), 35.0, 22, 20), o);
  check_sequence(b, plane(8, engine::Layout::faithful), 32, o.termination);
}

TEST(Renderers, RefiningEverythingReproducesADirectFineRender) {
  auto v = shells(4);
  engine::SceneOptions o;
  o.termination = 0.0;
  const World w = make_world(v, engine::Camera::ortho_z(v->dims(), v->spacing()), o);
  engine::Refinement all;
  all.region = {0, 0, w.scene->width(), w.scene->height(), nullptr};
  all.level = 0;
  engine::SceneState fine;  // base 0: the full data from the start
  auto direct = engine::make_renderer(engine::Method::exact, *w.scene, fine);
  engine::Counters c;
  direct->render(c);
  for (auto m : {engine::Method::vp, engine::Method::sb, engine::Method::sb_array}) {
    auto r = engine::make_renderer(m, *w.scene, w.base, plane(8));
    r->render(c);
    r->refine(all, c);
    const auto img = r->image(), ref = direct->image();
    if (m == engine::Method::vp) {
      for (int y = 0; y < w.scene->height(); ++y)
        for (int x = 0; x < w.scene->width(); ++x) {
          const std::size_t i = static_cast<std::size_t>(y) * w.scene->width() + x;
          const double bound = vp_bound(*w.scene, fine, x, y, 64);
          for (int ch = 0; ch < 3; ++ch) ASSERT_LE(std::abs(img[i][ch] - ref[i][ch]), bound) << x << "," << y;
          ASSERT_LE(std::abs(img[i].a - ref[i].a), 0.5 / 64 + 1e-6) << x << "," << y;
        }
    } else {
      EXPECT_LE(sb_excess(img, ref), 0.0) << engine::method_name(m);
    }
  }
}

TEST(Renderers, EditsSampleTheVolumeOnlyWhereTheMethodNeedsIt) {
  auto v = shells(5);
  engine::SceneOptions o;
  o.termination = 0.0;  // no ray stops early: nothing to continue
  const World w = make_world(v, engine::Camera::ortho_z(v->dims(), v->spacing()), o);
  const int W = w.scene->width(), H = w.scene->height();
  for (auto m : {engine::Method::vp, engine::Method::sb, engine::Method::sb_array}) {
    auto r = engine::make_renderer(m, *w.scene, w.base, plane(8));
    engine::Counters c0;
    r->render(c0);
    EXPECT_GT(c0.samples, 0u);
    engine::OpacityEdit e;
    e.region = {0, 0, W, H, nullptr};
    e.classes.set(cls("skin"));
    e.factor = 0.0;
    engine::Counters c1;
    r->edit(e, c1);
    // Only continued rays sample (vp with VpRays::full stops its rays where
    // the net is full, and continues those the reduction reopens).
    EXPECT_LE(c1.samples + c1.skipped, c1.continued * static_cast<std::uint64_t>(v->dims().z)) << engine::method_name(m);
    EXPECT_GT(c1.pixels, 0u);
    e.factor = 2.5;
    e.classes.reset();
    e.classes.set(cls("heart"));
    engine::Counters c2;
    r->edit(e, c2);
    EXPECT_EQ(c2.samples, 0u);  // an intensification never continues a ray
    if (m == engine::Method::vp) {
      EXPECT_GT(c2.cells_written, 0u);
    } else {
      EXPECT_GT(c2.nodes_visited, 0u);
    }
    // Refinement samples the full data inside the refined segments only:
    // at most (pixels in region) x (keys in the depth range).
    engine::Refinement f;
    f.region = {2, 3, 12, 9, nullptr};
    f.key_lo = 4;
    f.key_hi = 14;
    f.level = 0;
    engine::Counters c3;
    r->refine(f, c3);
    EXPECT_GT(c3.samples, 0u);
    EXPECT_LE(c3.samples + c3.skipped, 10u * 6u * 10u + c3.continued * static_cast<std::uint64_t>(v->dims().z))
        << engine::method_name(m);
  }
  // With early termination, a reduction continues exactly the rays whose
  // pixels it reopened, from where they stopped.
  engine::SceneOptions t;
  t.termination = 1e-2;
  const World wt = make_world(v, engine::Camera::ortho_z(v->dims(), v->spacing()), t);
  for (auto m : {engine::Method::vp, engine::Method::sb}) {
    auto r = engine::make_renderer(m, *wt.scene, wt.base, plane(8));
    engine::Counters c0;
    r->render(c0);
    ASSERT_GT(c0.terminated, 0u);
    engine::OpacityEdit e;
    e.region = {0, 0, W, H, nullptr};
    e.factor = 0.0;
    e.classes.set(cls("skin")).set(cls("fat")).set(cls("soft"));
    engine::Counters c1;
    r->edit(e, c1);
    EXPECT_GT(c1.continued, 0u) << engine::method_name(m);
    EXPECT_LE(c1.continued, c0.terminated);
    EXPECT_GT(c1.samples, 0u);
    EXPECT_LT(c1.samples + c1.skipped, c0.samples + c0.skipped);  // only behind the recorded ends
  }
}

TEST(Renderers, ImagesAreIdenticalForOneAndTwoThreads) {
  auto v = shells(6);
  engine::SceneOptions o;
  const World w = make_world(v, engine::Camera::perspective(v->dims(), v->spacing(), glm::dvec3(-20, 30, -30),
                                                            glm::dvec3(10, 9, 16), glm::dvec3(0, 1, 0), 40.0, 40, 36), o);
  const auto steps = random_steps(61, 40, 36, 6);
  for (auto m : {engine::Method::exact, engine::Method::vp, engine::Method::sb, engine::Method::sb_array}) {
    std::vector<std::vector<glm::vec4>> imgs[2];
    std::uint64_t samples[2] = {0, 0};
    for (int t = 0; t < 2; ++t) {
      tbb::global_control gc(tbb::global_control::max_allowed_parallelism, static_cast<std::size_t>(t + 1));
      auto r = engine::make_renderer(m, *w.scene, w.base, plane(8));
      engine::Counters c;
      r->render(c);
      imgs[t].push_back(r->image());
      for (const Step& s : steps) {
        apply(*r, s, c);
        imgs[t].push_back(r->image());
      }
      samples[t] = c.samples;
    }
    EXPECT_EQ(samples[0], samples[1]);
    for (std::size_t k = 0; k < imgs[0].size(); ++k) ASSERT_EQ(imgs[0][k], imgs[1][k]) << engine::method_name(m) << " step " << k;
  }
}

TEST(Renderers, TheSampleBufferHoldsEverySampleAlongTheRay) {
  auto v = shells(8);
  engine::SceneOptions o;
  o.termination = 0.0;
  const World w = make_world(v, engine::Camera::ortho_z(v->dims(), v->spacing()), o);
  const std::size_t pixels = static_cast<std::size_t>(w.scene->width()) * w.scene->height();
  for (auto keep : {engine::Keep::all, engine::Keep::visible}) {
    engine::RendererOptions ro;
    ro.sb_samples = keep;
    auto sb = engine::make_renderer(engine::Method::sb, *w.scene, w.base, ro);
    engine::Counters c;
    sb->render(c);
    // The paper's Samplenode {3 chars, float, int, next}, the class in the
    // padding: 24 bytes with 64-bit pointers.
    EXPECT_EQ(sb->bytes().part("bytes per node"), sizeof(engine::NodeList::Node));
    EXPECT_EQ(sizeof(engine::NodeList::Node), sizeof(void*) == 8 ? 24u : 16u);
    const std::size_t nodes = sb->bytes().part("nodes by sizeof") / sizeof(engine::NodeList::Node);
    // Coarse level: 32 / 2 samples along every ray; visible ones only: as composited.
    if (keep == engine::Keep::all) {
      EXPECT_EQ(nodes, pixels * 16);
    } else {
      EXPECT_EQ(nodes, c.composited);
    }
    // An edit walks every node of every ray in the region.
    engine::OpacityEdit e;
    e.region = {0, 0, 4, 4, nullptr};
    e.factor = 0.5;
    engine::Counters ec;
    sb->edit(e, ec);
    if (keep == engine::Keep::all) {
      EXPECT_EQ(ec.nodes_visited, 16u * 16u);
    }
    EXPECT_EQ(ec.samples, 0u);
  }
}

TEST(Renderers, SampleBufferEditsReachTheNodesBehindTermination) {
  // An intensification makes rays terminate sooner; it still applies to
  // the nodes behind, so a reduction that reopens the rays composites
  // them with the opacities exact has.
  auto v = shells(9);
  engine::SceneOptions o;
  o.termination = 0.05;
  const World w = make_world(v, engine::Camera::ortho_z(v->dims(), v->spacing()), o);
  const int W = w.scene->width(), H = w.scene->height();
  auto exact = engine::make_renderer(engine::Method::exact, *w.scene, w.base);
  auto sb = engine::make_renderer(engine::Method::sb, *w.scene, w.base);
  auto sa = engine::make_renderer(engine::Method::sb_array, *w.scene, w.base);
  engine::Counters c;
  for (auto* r : {exact.get(), sb.get(), sa.get()}) r->render(c);
  EXPECT_EQ(sa->bytes().part("bytes per node"), sizeof(engine::NodeArray::Node));
  EXPECT_EQ(sizeof(engine::NodeArray::Node), 12u);
  engine::OpacityEdit up;
  up.region = {0, 0, W, H, nullptr};
  up.factor = 4.0;
  engine::OpacityEdit down = up;
  down.factor = 0.25;
  down.key_lo = 6;  // behind where the intensified rays stop, some of them
  std::uint64_t continued = 0;
  for (const auto& e : {up, down, down}) {
    engine::Counters ec;
    for (auto* r : {exact.get(), sb.get(), sa.get()}) r->edit(e, ec);
    continued += ec.continued;
    EXPECT_LE(sb_excess(sb->image(), exact->image()), 0.0);
    EXPECT_EQ(sb->image(), sa->image());
  }
  EXPECT_GT(continued, 0u);
}

TEST(Renderers, EmptySpaceCostsNoCellsAndCloneIsIndependent) {
  auto v = shells(7, {24, 20, 16});
  const World w = make_world(v, engine::Camera::ortho_z(v->dims(), v->spacing()), {});
  auto r = engine::make_renderer(engine::Method::vp, *w.scene, w.base, plane(8));
  engine::Counters c;
  r->render(c);
  const auto img = r->image();
  std::size_t covered = 0;
  for (const auto& p : img) covered += p.a > 0.0f;
  // The default plane keeps no cells (runs of the Bayer path), and records
  // for covered pixels only: 16 bytes a sample.
  std::size_t cells = 0, samples = 0, composited = 0;
  for (const auto& [name, b] : r->bytes().parts) {
    if (name == "cells") cells = b;
    if (name == "samples") samples = b;
  }
  for (int y = 0; y < w.scene->height(); ++y)
    for (int x = 0; x < w.scene->width(); ++x) {
      std::vector<engine::Renderer::Contribution> cs;
      r->contributions(x, y, cs);
      composited += cs.size();
      if (img[static_cast<std::size_t>(y) * w.scene->width() + x].a == 0.0f) EXPECT_TRUE(cs.empty());
    }
  EXPECT_EQ(cells, 0u);
  EXPECT_EQ(samples, composited * sizeof(engine::SampleRecord));
  EXPECT_GT(covered, 0u);
  // The explicit net: 2 bytes a cell, 64 a pixel, for covered pixels only.
  auto scan_opts = plane(8);
  scan_opts.plane.path = engine::PathKind::scan;
  auto s = engine::make_renderer(engine::Method::vp, *w.scene, w.base, scan_opts);
  s->render(c);
  for (const auto& [name, b] : s->bytes().parts)
    if (name == "cells") cells = b;
  EXPECT_EQ(cells, covered * 64 * 2);
  auto copy = r->clone();
  engine::OpacityEdit e;
  e.region = {0, 0, 24, 20, nullptr};
  e.factor = 0.0;
  copy->edit(e, c);
  EXPECT_EQ(r->image(), img);
  for (const auto& p : copy->image()) EXPECT_EQ(p, glm::vec4(0.0f));
  EXPECT_THROW(r->edit(engine::OpacityEdit{{0, 0, 25, 20, nullptr}, {}, 0, UINT32_MAX, 0.5}, c), std::invalid_argument);
  engine::Refinement bad;
  bad.region = {0, 0, 4, 4, nullptr};
  bad.level = 1;  // not finer than the base
  EXPECT_THROW(r->refine(bad, c), std::invalid_argument);
}
