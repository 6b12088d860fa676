// The progressive schedule and what it rests on: refining a coarse image
// all the way to level 0 gives the direct level-0 image (vp within its
// rounding, sb within its 8-bit colours, exact equal); the region of
// interest goes first; an all-transparent transfer function takes no
// sample; a transfer-function change shows on the very next render; images
// and counters do not depend on the thread count.
#include <gtest/gtest.h>

#include <algorithm>
#include <cmath>
#include <random>

#include <tbb/global_control.h>

#include "datasets/phantom.h"
#include "datasets/transfer_function.h"
#include "engine/compositor.h"
#include "engine/progressive.h"
#include "engine/renderer.h"
#include "octree/pyramid.h"
#include "tests/worlds.h"

using namespace vplane;

namespace {

std::unique_ptr<engine::Scene> pyramid_scene(std::shared_ptr<datasets::Volume> v, const engine::Camera& cam,
                                             engine::SceneOptions o, int top,
                                             datasets::TransferFunction tf = datasets::TransferFunction::sloth_default()) {
  const octree::Pyramid p(v, top);
  std::vector<engine::LevelSpec> levels;
  for (int l = 0; l <= top; ++l) levels.push_back({p.level(l), 1 << l, std::string("L").append(std::to_string(l))});
  return std::make_unique<engine::Scene>(cam, std::move(levels), std::move(tf), o);
}

engine::SceneState at(int base) {
  engine::SceneState s;
  s.base = base;
  return s;
}

double max_diff(const std::vector<glm::vec4>& a, const std::vector<glm::vec4>& b) {
  double m = 0.0;
  for (std::size_t i = 0; i < a.size(); ++i)
    for (int c = 0; c < 4; ++c) m = std::max(m, double(std::abs(a[i][c] - b[i][c])));
  return m;
}

engine::RendererOptions plane(int rate) {
  engine::RendererOptions ro;
  ro.plane.rate = rate;
  return ro;
}

// The two cameras the segment tests take: parallel rays along z, one per
// voxel column, and a perspective view from in front and to the side.
engine::Camera test_camera(const datasets::Volume& v, bool perspective) {
  return perspective ? engine::Camera::perspective(v.dims(), v.spacing(), glm::dvec3(24, 12, -20), glm::dvec3(10, 9, 15),
                                                   glm::dvec3(0, 1, 0), 35.0, 20, 18)
                     : engine::Camera::ortho_z(v.dims(), v.spacing());
}

datasets::TransferFunction tf_from(const std::string& json) { return datasets::TransferFunction::parse(json, "test"); }

// Every class of the sloth's function with zero opacity.
datasets::TransferFunction clear_tf() {
  return tf_from(R"({"unit_distance": 1, "classes": [
    {"name": "soft", "range": [-900, 3072], "color": [1, 1, 1], "opacity": [[-900, 0], [3072, 0]]}]})");
}

// Makes the air visible too: a region every octree leaf of the shells'
// surroundings was transparent under before.
datasets::TransferFunction foggy_tf() {
  return tf_from(R"({"unit_distance": 1, "classes": [
    {"name": "air", "range": [-1100, -950], "color": [0.2, 0.4, 0.9], "opacity": [[-1100, 0.01], [-950, 0.01]]},
    {"name": "heart", "range": [150, 3072], "color": [0.95, 0.1, 0.1], "opacity": [[150, 0], [300, 0.3], [3072, 0.3]]}]})");
}

void check_progressive(const engine::Scene& sc, double termination) {
  const int top = sc.levels() - 1;
  const int n = 64;
  auto direct_exact = engine::make_renderer(engine::Method::exact, sc, at(0));
  auto direct_vp = engine::make_renderer(engine::Method::vp, sc, at(0), plane(8));
  engine::Counters c;
  direct_exact->render(c);
  direct_vp->render(c);
  for (auto m : {engine::Method::vp, engine::Method::sb, engine::Method::sb_array, engine::Method::exact}) {
    auto r = engine::make_renderer(m, sc, at(top), plane(8));
    engine::ProgressiveOptions po;
    po.batches = 5;
    po.roi = engine::Region{2, 2, 9, 7, nullptr};
    std::vector<int> passes;
    engine::ProgressiveHooks hooks;
    hooks.pass_done = [&](const engine::Renderer& rr, int level) {
      passes.push_back(level);
      EXPECT_EQ(rr.validate(), "");
    };
    const engine::ProgressiveResult res = engine::run_progressive(*r, po, hooks);
    SCOPED_TRACE(std::string(engine::method_name(m)));
    EXPECT_EQ(res.stopped_by, "level 0");
    EXPECT_EQ(res.level, 0);
    ASSERT_EQ(passes.size(), static_cast<std::size_t>(top + 1));
    for (int l = 0; l <= top; ++l) EXPECT_EQ(passes[static_cast<std::size_t>(l)], top - l);
    // The log: one point for the coarse image, then one per batch.
    ASSERT_FALSE(res.log.empty());
    for (std::size_t k = 1; k < res.log.size(); ++k) {
      EXPECT_GE(res.log[k].elapsed_s, res.log[k - 1].elapsed_s);
      EXPECT_GE(res.log[k].samples, res.log[k - 1].samples);
    }
    if (m != engine::Method::exact) {
      EXPECT_GT(res.log.size(), static_cast<std::size_t>(top + 1));
    }
    const auto img = r->image(), ex = direct_exact->image();
    if (m == engine::Method::vp) {
      // Against the direct level-0 vp image: the same samples with the
      // carry policy's counts, so equal up to 8-bit colour rounding. With
      // early termination the refined ray also keeps the fine samples
      // behind the point where a direct ray stops (the coarse ray went that
      // far): they hold at most the termination's share of the cells.
      const double slack = termination > 0.0 ? termination + 1.0 / n : 0.0;
      EXPECT_LE(max_diff(img, direct_vp->image()), 1.0 / 255.0 + 1e-6 + slack);
      if (termination == 0.0) {
        EXPECT_EQ(img, direct_vp->image());
      }
      // Against exact level 0: within the plane's bound, pixel by pixel.
      for (int y = 0; y < sc.height(); ++y)
        for (int x = 0; x < sc.width(); ++x) {
          std::vector<engine::Sample> s;
          engine::Counters wc;
          sc.walk(at(0), x, y, 0, 0.0, s, wc);
          const double bound = engine::carry_bound(std::span<const engine::Sample>(s), n) + 0.5 / 255.0 + 1e-5 + slack;
          const std::size_t i = static_cast<std::size_t>(y) * sc.width() + x;
          for (int ch = 0; ch < 3; ++ch) ASSERT_LE(std::abs(img[i][ch] - ex[i][ch]), bound) << x << "," << y;
          ASSERT_LE(std::abs(img[i].a - ex[i].a), 0.5 / n + 1e-6 + slack) << x << "," << y;
        }
    } else if (m == engine::Method::exact) {
      EXPECT_LE(max_diff(img, ex), 2e-6);
    } else {
      // The sample buffers: exact up to their 8-bit colours (tests/worlds.h).
      EXPECT_LE(sb_excess(img, ex), 0.0);
    }
  }
}

}  // namespace

TEST(Progressive, RefiningToLevel0GivesTheDirectLevel0Image) {
  auto v = shells(41, {24, 20, 36});
  engine::SceneOptions o;
  o.termination = 0.0;
  check_progressive(*pyramid_scene(v, engine::Camera::ortho_z(v->dims(), v->spacing()), o, 2), 0.0);
}

TEST(Progressive, WithEarlyTerminationAndPerspective) {
  auto v = shells(42, {22, 18, 30});
  engine::SceneOptions o;
  o.termination = 0.05;
  o.step = 0.75;
  const auto cam = engine::Camera::perspective(v->dims(), v->spacing(), glm::dvec3(24, 12, -20),
                                               glm::dvec3(10, 9, 15), glm::dvec3(0, 1, 0), 35.0, 20, 18);
  check_progressive(*pyramid_scene(v, cam, o, 3), o.termination);
}

TEST(Progressive, RegionOfInterestFirstThenLargestEstimates) {
  auto v = shells(43);
  engine::SceneOptions o;
  auto sc = pyramid_scene(v, engine::Camera::ortho_z(v->dims(), v->spacing()), o, 2);
  const int W = sc->width(), H = sc->height();
  const engine::Region roi{3, 4, 10, 9, nullptr};
  auto r = engine::make_renderer(engine::Method::vp, *sc, at(2), plane(4));
  engine::ProgressiveOptions po;
  po.roi = roi;
  po.batches = 4;  // 90 of the 360 pixels a batch; the region has 35
  int points = 0;
  std::vector<double> est(static_cast<std::size_t>(W * H), 0.0);
  std::vector<engine::Renderer::Contribution> cs;
  std::size_t positive = 0;
  engine::ProgressiveHooks hooks;
  hooks.stop = [&] {
    ++points;
    for (int y = 0; y < H; ++y)
      for (int x = 0; x < W; ++x) {
        const int l = sc->pixel_level(r->state(), x, y);
        const bool in = roi.contains(x, y, W);
        if (points == 2) {
          EXPECT_EQ(l, in ? 1 : 2) << x << "," << y;  // the region, one level finer
        }
        if (points == 3) {
          EXPECT_EQ(l, in ? 0 : 2) << x << "," << y;  // the region at level 0
        }
      }
    if (points == 3) {
      // The estimates the next batch is chosen by.
      for (int y = 0; y < H; ++y)
        for (int x = 0; x < W; ++x) {
          const double e = engine::pixel_estimate(*r, x, y, cs);
          est[static_cast<std::size_t>(y * W + x)] = e;
          if (roi.contains(x, y, W)) {
            EXPECT_EQ(e, 0.0);  // level 0: nothing left to gain
          }
          positive += e > 0.0;
        }
    }
    if (points == 4) {
      // The batch was the 90 largest estimates outside the region.
      double lo = 1e300, hi = -1.0;
      std::size_t moved = 0;
      for (int y = 0; y < H; ++y)
        for (int x = 0; x < W; ++x) {
          if (roi.contains(x, y, W)) continue;
          const double e = est[static_cast<std::size_t>(y * W + x)];
          if (sc->pixel_level(r->state(), x, y) == 1) {
            lo = std::min(lo, e);
            ++moved;
          } else {
            hi = std::max(hi, e);
          }
        }
      EXPECT_EQ(moved, 90u);
      EXPECT_GE(lo, hi);
      return true;
    }
    return false;
  };
  const auto res = engine::run_progressive(*r, po, hooks);
  EXPECT_EQ(res.stopped_by, "interrupted");
  EXPECT_EQ(res.log.size(), 4u);
  EXPECT_GT(positive, 100u);
}

// The estimate computed by hand on a ramp along z (v = 10 z, one class of
// constant opacity 0.05): the sample buffer's weights are O (1 - O)^j with
// O = 1 - 0.95^4 at level 2, each sample's leaf spans 8 voxels and its
// samples read one more on each side (a sampled range of 90, 80 at the
// faces), and what the ray leaves vacant counts with the first leaf's range.
TEST(Progressive, PixelEstimateByHand) {
  auto v = std::make_shared<datasets::Volume>(datasets::Dims{8, 8, 40}, 0.0f);
  for (std::int64_t z = 0; z < 40; ++z)
    for (std::int64_t y = 0; y < 8; ++y)
      for (std::int64_t x = 0; x < 8; ++x) v->at(x, y, z) = 10.0f * float(z);
  const auto tf = tf_from(R"({"unit_distance": 1, "classes": [
    {"name": "ramp", "range": [-1, 1000], "color": [1, 1, 1], "opacity": [[-1, 0.05], [1000, 0.05]]}]})");
  engine::SceneOptions o;
  o.termination = 0.0;
  auto sc = pyramid_scene(v, engine::Camera::ortho_z(v->dims(), v->spacing()), o, 2, tf);
  auto r = engine::make_renderer(engine::Method::sb, *sc, at(2), plane(4));
  engine::Counters c;
  r->render(c);
  const double opacity = double(static_cast<float>(1.0 - std::pow(0.95, 4.0)));
  double want = 0.0, t = 1.0;
  int n = 0;
  for (std::uint32_t key = 0; key < 40; key += 4, ++n) {
    const glm::dvec3 p = sc->sample_point(3, 3, key, 2);
    const auto leaf = static_cast<int>(std::floor(p.z - 0.5)) / 8;
    // The leaf's voxels and a one-voxel apron on each side (what a sample
    // and its gradient read), inside the volume.
    const int lo = std::max(8 * leaf - 1, 0), hi = std::min(8 * leaf + 8, 39);
    want += t * opacity * 10.0 * (hi - lo);
    t *= 1.0 - opacity;
  }
  ASSERT_EQ(n, 10);
  want += t * 80.0;  // vacant, times the first leaf's range (voxels 0 to 8)
  want *= 4 - 1;     // (2^L - 1)
  std::vector<engine::Renderer::Contribution> cs;
  EXPECT_NEAR(engine::pixel_estimate(*r, 3, 3, cs), want, 1e-4 * want);
  ASSERT_EQ(cs.size(), 10u);

  // At level 0 nothing is left to gain.
  r->refine_pixels(std::vector<std::uint32_t>{3 * 8 + 3}, 0, c);
  EXPECT_EQ(engine::pixel_estimate(*r, 3, 3, cs), 0.0);
}

TEST(Progressive, StopsAtTheBudgetAndAtTheTarget) {
  auto v = shells(44);
  engine::SceneOptions o;
  auto sc = pyramid_scene(v, engine::Camera::ortho_z(v->dims(), v->spacing()), o, 2);
  auto ref = engine::make_renderer(engine::Method::exact, *sc, at(0));
  engine::Counters c;
  ref->render(c);
  const auto truth = ref->image();
  auto r = engine::make_renderer(engine::Method::vp, *sc, at(2), plane(8));
  engine::ProgressiveOptions po;
  po.budget_s = 1e-12;
  auto res = engine::run_progressive(*r, po);
  EXPECT_EQ(res.stopped_by, "budget");
  EXPECT_EQ(res.log.size(), 1u);
  EXPECT_TRUE(std::isnan(res.log[0].rmse));
  // A target between the coarse image's error and zero stops on the way.
  auto rmse = [&](const engine::Renderer& rr) {
    const auto img = rr.image();
    double s = 0.0;
    for (std::size_t i = 0; i < img.size(); ++i)
      for (int ch = 0; ch < 4; ++ch) s += double(img[i][ch] - truth[i][ch]) * double(img[i][ch] - truth[i][ch]);
    return std::sqrt(s / double(4 * img.size()));
  };
  engine::ProgressiveHooks hooks;
  hooks.error = rmse;
  auto r2 = engine::make_renderer(engine::Method::vp, *sc, at(2), plane(8));
  po.budget_s = 1e9;
  po.target_rmse = 0.0;
  auto full = engine::run_progressive(*r2, po, hooks);
  ASSERT_GE(full.log.size(), 3u);
  const double first = full.log.front().rmse, last = full.log.back().rmse;
  EXPECT_LT(last, first);
  po.target_rmse = 0.5 * (first + last);
  auto r3 = engine::make_renderer(engine::Method::vp, *sc, at(2), plane(8));
  auto part = engine::run_progressive(*r3, po, hooks);
  EXPECT_EQ(part.stopped_by, "target");
  EXPECT_LE(part.log.back().rmse, po.target_rmse);
  EXPECT_LT(part.log.size(), full.log.size());
  // A target without an error measure is refused.
  auto r4 = engine::make_renderer(engine::Method::vp, *sc, at(2), plane(8));
  EXPECT_THROW(engine::run_progressive(*r4, po), std::invalid_argument);
}

TEST(Progressive, AllTransparentTransferFunctionTakesNoSample) {
  auto v = shells(45);
  engine::SceneOptions o;
  auto sc = pyramid_scene(v, engine::Camera::ortho_z(v->dims(), v->spacing()), o, 2, clear_tf());
  for (auto m : {engine::Method::exact, engine::Method::vp, engine::Method::sb, engine::Method::sb_array}) {
    auto r = engine::make_renderer(m, *sc, at(2), plane(8));
    const auto res = engine::run_progressive(*r, {});
    EXPECT_EQ(res.counters.samples, 0u) << engine::method_name(m);
    EXPECT_GT(res.counters.skipped, 0u);
    for (const auto& p : r->image()) ASSERT_EQ(p, glm::vec4(0.0f));
  }
}

TEST(Progressive, TransferFunctionChangeShowsOnTheNextRender) {
  auto v = shells(46);
  engine::SceneOptions o;
  const auto cam = engine::Camera::ortho(v->dims(), v->spacing(), glm::dvec3(0.3, -0.2, 1.0), glm::dvec3(0, 1, 0),
                                         22, 20, 1.2);
  auto sc = pyramid_scene(v, cam, o, 1);
  auto fresh = pyramid_scene(v, cam, o, 1, foggy_tf());
  for (auto m : {engine::Method::exact, engine::Method::vp, engine::Method::sb, engine::Method::sb_array}) {
    auto r = engine::make_renderer(m, *sc, at(0), plane(8));
    engine::Counters c1;
    r->render(c1);
    const auto before = r->image();
    sc->set_transfer_function(foggy_tf());
    engine::Counters c2, c3;
    r->render(c2);
    auto f = engine::make_renderer(m, *fresh, at(0), plane(8));
    f->render(c3);
    EXPECT_NE(r->image(), before) << engine::method_name(m);
    EXPECT_EQ(r->image(), f->image()) << engine::method_name(m);
    EXPECT_EQ(c2.samples, c3.samples);
    EXPECT_EQ(c2.skipped, c3.skipped);
    sc->set_transfer_function(datasets::TransferFunction::sloth_default());
  }
}

TEST(Progressive, ImagesAndCountersDoNotDependOnThreadsOrRuns) {
  auto v = shells(47, {30, 26, 40});
  engine::SceneOptions o;
  o.termination = 0.02;
  auto sc = pyramid_scene(v, engine::Camera::ortho_z(v->dims(), v->spacing()), o, 2);
  for (int variant = 0; variant < 3; ++variant) {
    const engine::Schedule schedule = variant == 0 ? engine::Schedule::pixels : engine::Schedule::segments;
    SCOPED_TRACE(variant == 0 ? "pixels" : variant == 1 ? "segments, bound order" : "segments, estimates first");
    engine::ProgressiveOptions po;
    po.schedule = schedule;
    po.estimate_first = variant == 2;
    // 1 thread, 2 threads, and 2 threads again (run to run).
    std::vector<glm::vec4> img[3], early[3];
    std::uint64_t samples[3], cells[3];
    std::size_t points[3];
    for (int k = 0; k < 3; ++k) {
      tbb::global_control gc(tbb::global_control::max_allowed_parallelism, static_cast<std::size_t>(k == 0 ? 1 : 2));
      auto r = engine::make_renderer(engine::Method::vp, *sc, at(2), plane(8));
      // An image on the way too: the order does not depend on the threads.
      engine::ProgressiveHooks hooks;
      int seen = 0;
      hooks.point = [&](const engine::Renderer& rr, const engine::AnytimePoint&) {
        if (++seen == 3) early[k] = rr.image();
      };
      const auto res = engine::run_progressive(*r, po, hooks);
      ASSERT_GE(seen, 3);
      img[k] = r->image();
      samples[k] = res.counters.samples;
      cells[k] = res.counters.cells_written;
      points[k] = res.log.size();
    }
    for (int k = 1; k < 3; ++k) {
      EXPECT_EQ(img[0], img[k]);
      EXPECT_EQ(early[0], early[k]);
      EXPECT_EQ(samples[0], samples[k]);
      EXPECT_EQ(cells[0], cells[k]);
      EXPECT_EQ(points[0], points[k]);
    }
  }
}

// The segment schedule (engine::front_bound): with a zero target and no
// homogeneous shortcut it ends at the full refinement's image, bit for bit
// (no early termination: every ray runs to its end in both).
TEST(ProgressiveSegments, ZeroTargetGivesTheFullRefinementsImage) {
  auto v = shells(51, {24, 20, 36});
  engine::SceneOptions o;
  o.termination = 0.0;
  auto sc = pyramid_scene(v, engine::Camera::ortho_z(v->dims(), v->spacing()), o, 2);
  for (auto m : {engine::Method::vp, engine::Method::sb, engine::Method::exact}) {
    SCOPED_TRACE(std::string(engine::method_name(m)));
   for (bool estimate_first : {false, true}) {
    SCOPED_TRACE(estimate_first ? "estimates first" : "bound order");
    auto full = engine::make_renderer(m, *sc, at(2), plane(8));
    auto seg = engine::make_renderer(m, *sc, at(2), plane(8));
    engine::ProgressiveOptions po;
    po.batches = 4;
    const auto rf = engine::run_progressive(*full, po);
    po.schedule = engine::Schedule::segments;
    po.skip_homogeneous = false;
    po.estimate_first = estimate_first;
    const auto rs = engine::run_progressive(*seg, po);
    if (estimate_first && m != engine::Method::exact) {  // exact renders whole levels
      EXPECT_GT(rs.segments_estimated, 0u);
    }
    EXPECT_EQ(rs.stopped_by, "level 0");
    EXPECT_EQ(seg->validate(), "");
    if (m != engine::Method::vp) {
      // exact re-renders; sb recomposites from its running transmittance,
      // so the order of insertions moves the float round-off.
      EXPECT_LE(max_diff(seg->image(), full->image()), 2e-6);
    } else {
      // The carry counts depend on the samples only: the same plane.
      EXPECT_EQ(seg->image(), full->image()) << max_diff(seg->image(), full->image());
      // Fronts stop where nothing behind can show: fewer samples.
      EXPECT_LE(rs.counters.samples, rf.counters.samples);
    }
   }
  }
}

// At every point of the log, for vp and sb, shaded, with early
// termination, parallel and perspective: each pixel's bound is at least
// its error against the exact level-0 image in every channel, and the
// logged rmse bound at least the measured rmse.
TEST(ProgressiveSegments, TheBoundIsNeverBelowTheMeasuredError) {
  auto v = shells(52, {22, 18, 30});
  for (int persp = 0; persp < 2; ++persp) {
    engine::SceneOptions o;
    o.termination = 0.01;
    const auto cam = test_camera(*v, persp != 0);
    auto sc = pyramid_scene(v, cam, o, 2);
    auto ref = engine::make_renderer(engine::Method::exact, *sc, at(0));
    engine::Counters c;
    ref->render(c);
    const auto truth = ref->image();
    for (auto m : {engine::Method::vp, engine::Method::sb})
      for (bool estimate_first : {false, true}) {
      SCOPED_TRACE(std::string(engine::method_name(m)) + (persp ? " perspective" : " ortho") +
                   (estimate_first ? ", estimates first" : ", bound order"));
      auto r = engine::make_renderer(m, *sc, at(2), plane(8));
      engine::ProgressiveOptions po;
      po.batches = 6;
      po.schedule = engine::Schedule::segments;
      po.estimate_first = estimate_first;
      // A region of interest first, with the estimates after it (ortho).
      if (estimate_first && !persp) po.roi = engine::Region{2, 2, 9, 7, nullptr};
      engine::ProgressiveHooks hooks;
      int checked = 0;
      hooks.error = [&](const engine::Renderer& rr) {
        const auto img = rr.image();
        double sq = 0.0;
        for (int y = 0; y < sc->height(); ++y)
          for (int x = 0; x < sc->width(); ++x) {
            const double b = engine::front_bound(rr, x, y).bound;
            const std::size_t i = static_cast<std::size_t>(y) * sc->width() + x;
            for (int ch = 0; ch < 4; ++ch) {
              const double e = std::abs(double(img[i][ch]) - truth[i][ch]);
              EXPECT_LE(e, b) << x << "," << y << " channel " << ch;
              sq += e * e;
            }
          }
        ++checked;
        return std::sqrt(sq / (4.0 * double(img.size())));
      };
      const auto res = engine::run_progressive(*r, po, hooks);
      EXPECT_GE(checked, 3);
      // The first image's point comes before the first bound, and the
      // estimate phase's points log none (it works from estimates): after
      // the first bound every point has one.
      ASSERT_GE(res.log.size(), 3u);
      std::size_t first = 1;
      if (estimate_first) {
        while (first < res.log.size() && std::isnan(res.log[first].bound)) ++first;
        EXPECT_GT(res.segments_estimated, 0u);
        EXPECT_GT(first, 1u);
      }
      ASSERT_LT(first + 1, res.log.size());
      for (std::size_t k = first; k < res.log.size(); ++k) EXPECT_GE(res.log[k].bound, res.log[k].rmse) << k;
      EXPECT_LE(res.log.back().bound, res.log[first].bound);
      if (!estimate_first) {
        EXPECT_LT(res.log.back().bound, res.log[first].bound);
      }
    }
  }
}

// A volume of one value: every segment inside it is homogeneous under the
// transfer function, so only those at its faces (partly outside) are
// refined, and the image is the exact level-0 one up to rounding.
TEST(ProgressiveSegments, HomogeneousSegmentsAreNeverRefined) {
  auto v = std::make_shared<datasets::Volume>(datasets::Dims{16, 16, 40}, 100.0f);
  engine::SceneOptions o;
  auto sc = pyramid_scene(v, engine::Camera::ortho_z(v->dims(), v->spacing()), o, 2);
  auto ref = engine::make_renderer(engine::Method::exact, *sc, at(0));
  engine::Counters c;
  ref->render(c);
  for (bool estimate_first : {false, true}) {
  SCOPED_TRACE(estimate_first ? "estimates first" : "bound order");
  auto r = engine::make_renderer(engine::Method::vp, *sc, at(2), plane(8));
  engine::ProgressiveOptions po;
  po.schedule = engine::Schedule::segments;
  po.estimate_first = estimate_first;
  const auto res = engine::run_progressive(*r, po);
  EXPECT_GT(res.homogeneous, 0u);
  for (int y = 0; y < sc->height(); ++y)
    for (int x = 0; x < sc->width(); ++x) {
      const engine::FrontBound b = engine::front_bound(*r, x, y);
      EXPECT_EQ(b.largest, 0.0) << x << "," << y;
      EXPECT_GT(b.homogeneous, 0u);
    }
  // Each ray's front went no further than its first segment (the one at
  // the face), and the estimates took no other segment.
  EXPECT_LE(res.segments_refined, static_cast<std::uint64_t>(sc->width()) * sc->height());
  EXPECT_LE(res.segments_estimated, static_cast<std::uint64_t>(sc->width()) * sc->height());
  EXPECT_LE(max_diff(r->image(), ref->image()), 1.0 / 64 + 1.0 / 255);
  }
}

// Segments refined out of order (refine_segments), in seeded random
// batches, parallel and perspective, with and without early termination:
// after each batch every method's image is that of a direct render of the
// same state (exact equal, sb within its 8-bit colours of exact, vp within
// its rounding of the direct vp render and within the carry bound of
// exact), and the structures stay valid.
TEST(ProgressiveSegments, OutOfOrderSegmentsMatchTheDirectRenderOfTheirState) {
  auto v = shells(55, {22, 18, 30});
  std::mt19937 rng(7);
  for (int persp = 0; persp < 2; ++persp)
    for (double termination : {0.0, 0.01}) {
      engine::SceneOptions o;
      o.termination = termination;
      const auto cam = test_camera(*v, persp != 0);
      auto sc = pyramid_scene(v, cam, o, 2);
      const int w = sc->width(), h = sc->height();
      const auto f_max = static_cast<std::uint32_t>(sc->factor(2));
      // Seeded batches of spans, each inside its pixel's ray.
      std::vector<std::vector<engine::Renderer::SegmentRefinement>> batches(3);
      for (auto& b : batches)
        for (int k = 0; k < w * h / 2; ++k) {
          const auto p = static_cast<std::uint32_t>(rng() % static_cast<unsigned>(w * h));
          const std::uint32_t first = sc->first_key(static_cast<int>(p % w), static_cast<int>(p / w));
          const std::uint32_t lo = first + f_max * static_cast<std::uint32_t>(rng() % 12);
          b.push_back({p, lo, lo + f_max * (1 + static_cast<std::uint32_t>(rng() % 3))});
        }
      for (auto m : {engine::Method::vp, engine::Method::sb, engine::Method::sb_array, engine::Method::exact}) {
        SCOPED_TRACE(std::string(engine::method_name(m)) + (persp ? " perspective" : " ortho") + " termination " +
                     std::to_string(termination));
        auto r = engine::make_renderer(m, *sc, at(2), plane(8));
        engine::Counters c;
        r->render(c);
        // The same refinements as one-pixel Refinement records: a state
        // that does not go through fine_bits.
        engine::SceneState records = at(2);
        for (const auto& b : batches) {
          const std::uint64_t before = c.samples;
          r->refine_segments(b, c);
          EXPECT_GT(c.samples, before);
          EXPECT_EQ(r->validate(), "");
          for (const auto& q : b) {
            const int x = static_cast<int>(q.pixel % w), y = static_cast<int>(q.pixel / w);
            records.refinements.push_back({engine::Region{x, y, x + 1, y + 1, nullptr}, q.lo, q.hi, 0});
          }
          auto ex = engine::make_renderer(engine::Method::exact, *sc, r->state());
          auto by_records = engine::make_renderer(engine::Method::exact, *sc, records);
          engine::Counters ec;
          ex->render(ec);
          by_records->render(ec);
          EXPECT_EQ(ex->image(), by_records->image()) << max_diff(ex->image(), by_records->image());
          const auto img = r->image(), exi = ex->image();
          if (m == engine::Method::exact) {
            EXPECT_LE(max_diff(img, exi), 2e-6);
          } else if (m == engine::Method::vp) {
            auto direct = engine::make_renderer(engine::Method::vp, *sc, r->state(), plane(8));
            direct->render(ec);
            // The refined plane may keep fine samples behind the point where
            // a direct ray stops (the coarse ray went that far).
            const double slack = termination > 0.0 ? termination + 1.0 / 64 : 0.0;
            EXPECT_LE(max_diff(img, direct->image()), 1.0 / 255.0 + 1e-6 + slack);
            if (termination == 0.0) {
              EXPECT_EQ(img, direct->image());
            }
            for (int y = 0; y < h; ++y)
              for (int x = 0; x < w; ++x) {
                std::vector<engine::Sample> s;
                engine::Counters wc;
                sc->walk(r->state(), x, y, 0, 0.0, s, wc);
                const double bound =
                    engine::carry_bound(std::span<const engine::Sample>(s), 64) + 0.5 / 255.0 + 1e-5 + slack;
                const std::size_t i = static_cast<std::size_t>(y) * w + x;
                for (int ch = 0; ch < 3; ++ch) ASSERT_LE(std::abs(img[i][ch] - exi[i][ch]), bound) << x << "," << y;
              }
          } else {
            EXPECT_LE(sb_excess(img, exi), 0.0);
          }
        }
      }
    }
}

// Every segment of every pixel out of order gives the image of the fronts
// taken to the rays' ends (vp bit for bit without early termination: the
// carry counts depend on the samples only).
TEST(ProgressiveSegments, AllSegmentsOutOfOrderGiveTheFullFrontsImage) {
  auto v = shells(56, {20, 18, 28});
  engine::SceneOptions o;
  o.termination = 0.0;
  auto sc = pyramid_scene(v, engine::Camera::ortho_z(v->dims(), v->spacing()), o, 2);
  const int w = sc->width(), h = sc->height();
  const auto f_max = static_cast<std::uint32_t>(sc->factor(2));
  for (auto m : {engine::Method::vp, engine::Method::sb, engine::Method::exact}) {
    SCOPED_TRACE(std::string(engine::method_name(m)));
    auto a = engine::make_renderer(m, *sc, at(2), plane(8));
    auto b = engine::make_renderer(m, *sc, at(2), plane(8));
    engine::Counters c;
    a->render(c);
    b->render(c);
    std::vector<engine::Renderer::FrontRefinement> fronts;
    std::vector<engine::Renderer::SegmentRefinement> odd, even;
    for (int p = 0; p < w * h; ++p) {
      const std::uint32_t first = sc->first_key(p % w, p / w), end = first + 8 * f_max;
      fronts.push_back({static_cast<std::uint32_t>(p), end});
      // Back segments first, then the ones between them.
      for (std::uint32_t k = first; k < end; k += f_max)
        ((k - first) / f_max % 2 ? odd : even).push_back({static_cast<std::uint32_t>(p), k, k + f_max});
    }
    a->refine_fronts(fronts, c);
    b->refine_segments(odd, c);
    b->refine_segments(even, c);
    EXPECT_EQ(b->validate(), "");
    if (m == engine::Method::vp) {
      EXPECT_EQ(a->image(), b->image()) << max_diff(a->image(), b->image());
    } else {
      EXPECT_LE(max_diff(a->image(), b->image()), 2e-6);
    }
  }
}

// The estimator's cell means, by hand: a volume of one value has no
// gradient, so every cell holds that value's opacity and its colour lit
// flat (ambient + diffuse), or unlit without shading; cells of a
// transparent value hold nothing.
TEST(ProgressiveSegments, EstimatorCellMeansByHand) {
  for (int shaded = 0; shaded < 2; ++shaded) {
    auto v = std::make_shared<datasets::Volume>(datasets::Dims{12, 10, 16}, 100.0f);
    for (std::int64_t z = 0; z < 4; ++z)
      for (std::int64_t y = 0; y < 10; ++y)
        for (std::int64_t x = 0; x < 12; ++x) v->at(x, y, z) = -1000.0f;  // air in front
    engine::SceneOptions o;
    o.shading.enabled = shaded != 0;
    auto sc = pyramid_scene(v, engine::Camera::ortho_z(v->dims(), v->spacing()), o, 2);
    const engine::SegmentEstimator est(*sc, 4, 1);
    const auto s = sc->tf().lookup(100.0f);
    const double a = engine::correct_opacity(s.opacity, sc->opacity_ratio(0));
    ASSERT_GT(a, 0.0);
    const double light = shaded ? o.shading.ambient + o.shading.diffuse : 1.0;
    // A cell well inside the body (no face within one voxel of it).
    const glm::vec4 m = est.at(glm::dvec3(6.0, 5.0, 10.0));
    EXPECT_NEAR(m.a, a, 1e-6);
    for (int c = 0; c < 3; ++c) EXPECT_NEAR(m[c], a * std::min(1.0, double(s.colour[c]) * light), 1e-6);
    EXPECT_EQ(est.at(glm::dvec3(6.0, 5.0, 1.5)), glm::vec4(0.0f));
  }
}

// The estimator's composite of a key range, which walks the cells in runs
// from one division per axis per ray, against the per-sample composite of
// at() at each key's position: the same within float rounding, and the
// same count of samples in cells that hold something, for rays along the
// grid (their samples sit on cell faces) and perspective rays, ranges
// within one cell, across cells and past the volume's faces.
TEST(ProgressiveSegments, EstimatorCompositeEqualsItsCellsSampleBySample) {
  // The composite of at() at keys [i0, i1] of the ray o + t d, one sample
  // at a time; `visible` counts the samples in cells that hold something.
  auto by_samples = [](const engine::SegmentEstimator& est, const glm::dvec3& o, const glm::dvec3& d, double step,
                       std::uint32_t i0, std::uint32_t i1, int& visible) {
    glm::vec4 want(0.0f);
    float te = 1.0f;
    visible = 0;
    for (std::uint32_t i = i0; i <= i1; ++i) {
      const glm::vec4& m = est.at(o + d * ((double(i) + 0.5) * step));
      if (!(m.a > 0.0f)) continue;
      ++visible;
      want += te * m;
      te *= 1.0f - m.a;
    }
    return want;
  };
  auto v = shells(57, {22, 18, 30});
  for (int persp = 0; persp < 2; ++persp) {
    SCOPED_TRACE(persp ? "perspective" : "ortho");
    const auto cam = test_camera(*v, persp != 0);
    auto sc = pyramid_scene(v, cam, {}, 2);
    const engine::SegmentEstimator est(*sc, 4, 1);
    const double step = sc->step_world();
    std::mt19937 rng(11u + static_cast<unsigned>(persp));
    int checked = 0, visible_total = 0;
    for (int y = 0; y < sc->height(); ++y)
      for (int x = 0; x < sc->width(); ++x) {
        const engine::Ray ray = sc->camera().ray(x, y);
        if (!ray.hits()) continue;
        const auto cells = est.ray_cells(ray.origin, ray.dir, step);
        const auto last = static_cast<std::uint32_t>(std::ceil(ray.t1 / step)) + 4;
        for (int trial = 0; trial < 3; ++trial) {
          const std::uint32_t i0 = std::uniform_int_distribution<std::uint32_t>(0, last)(rng);
          const std::uint32_t i1 = i0 + std::uniform_int_distribution<std::uint32_t>(0, 17)(rng);
          int visible = -1;
          const glm::vec4 got = est.composite(cells, i0, i1, visible);
          int want_visible = 0;
          const glm::vec4 want = by_samples(est, ray.origin, ray.dir, step, i0, i1, want_visible);
          ASSERT_EQ(visible, want_visible) << x << "," << y << " keys " << i0 << ".." << i1;
          for (int c = 0; c < 4; ++c) ASSERT_NEAR(got[c], want[c], 2e-5f) << x << "," << y << " channel " << c;
          ++checked;
          visible_total += visible;
        }
      }
    EXPECT_GT(checked, 500);
    EXPECT_GT(visible_total, 1000);  // the ranges met matter
  }
  // Rays along -z and -x with every sample on a voxel centre (integer cell
  // coordinates, a face at every fourth): the walk down an axis against
  // at(), keys spanning several cells.
  auto sc = pyramid_scene(v, engine::Camera::ortho_z(v->dims(), v->spacing()), {}, 2);
  const engine::SegmentEstimator est(*sc, 4, 1);
  int visible_total = 0;
  for (const glm::dvec3 d : {glm::dvec3(0, 0, -1), glm::dvec3(-1, 0, 0)})
    for (int a = 1; a < 12; ++a) {
      // From 3 voxels past the far face, one voxel a step: key i's sample
      // has cell coordinate 32 - i along z (24 - i along x), a whole number.
      const glm::dvec3 o = d.z < 0 ? glm::dvec3(a + 0.5, 7.5, 33.0) : glm::dvec3(22.0 + 3.0, a + 0.5, 9.5);
      for (std::uint32_t i0 = 0; i0 < 20; i0 += 3) {
        const std::uint32_t i1 = i0 + 13;
        int visible = -1;
        const glm::vec4 got = est.composite(est.ray_cells(o, d, 1.0), i0, i1, visible);
        int want_visible = 0;
        const glm::vec4 want = by_samples(est, o, d, 1.0, i0, i1, want_visible);
        ASSERT_EQ(visible, want_visible) << "d " << d.x << "," << d.z << " a " << a << " keys " << i0 << ".." << i1;
        for (int c = 0; c < 4; ++c) ASSERT_NEAR(got[c], want[c], 2e-5f) << "channel " << c;
        visible_total += visible;
      }
    }
  EXPECT_GT(visible_total, 500);
}

// The estimates of a group of pixels, which share one walk of the cells
// where their rays meet the cells alike, against each pixel's own walk:
// the same segments, errors and costs, bit for bit, for every method that
// keeps samples, on parallel rays along z (where a group of one cell's
// columns shares a walk) and perspective ones (where none does), before
// and after fronts and segments moved to level 0 in some pixels.
TEST(ProgressiveSegments, GroupEstimatesEqualEachPixelsOwn) {
  auto v = shells(91, {22, 18, 30});
  for (int persp = 0; persp < 2; ++persp) {
    SCOPED_TRACE(persp ? "perspective" : "ortho-z");
    const auto cam = test_camera(*v, persp != 0);
    engine::SceneOptions o;
    auto sc = pyramid_scene(v, cam, o, 2);
    const engine::SegmentEstimator est(*sc);
    const int w = sc->width(), h = sc->height(), side = est.cell_side();
    for (engine::Method m : {engine::Method::vp, engine::Method::sb}) {
      SCOPED_TRACE(engine::method_name(m));
      auto r = engine::make_renderer(m, *sc, at(2), plane(8));
      engine::Counters c;
      r->render(c);
      for (int round = 0; round < 2; ++round) {
        SCOPED_TRACE(round ? "after some refinements" : "first image");
        if (round == 1) {
          std::mt19937 rng(7);
          std::vector<engine::Renderer::FrontRefinement> fronts;
          std::vector<engine::Renderer::SegmentRefinement> segs;
          for (std::uint32_t p = 0; p < static_cast<std::uint32_t>(w * h); ++p) {
            if (rng() % 7 == 0) fronts.push_back({p, static_cast<std::uint32_t>(4 * (1 + rng() % 6))});
            else if (rng() % 5 == 0) {
              const auto lo = static_cast<std::uint32_t>(4 * (rng() % 8));
              segs.push_back({p, lo, lo + 4});
            }
          }
          r->refine_fronts(fronts, c);
          r->refine_segments(segs, c);
        }
        const engine::FrontBounder bounder(*sc, 2);
        std::size_t pixels = 0, walks = 0, estimates = 0;
        std::vector<std::uint32_t> group;
        std::vector<std::vector<engine::SegmentEstimate>> outs;
        std::vector<engine::SegmentEstimate> own;
        for (int y0 = 0; y0 < h; y0 += side)
          for (int x0 = 0; x0 < w; x0 += side) {
            group.clear();
            for (int y = y0; y < std::min(h, y0 + side); ++y)
              for (int x = x0; x < std::min(w, x0 + side); ++x) group.push_back(static_cast<std::uint32_t>(y * w + x));
            walks += bounder.estimates(*r, group, true, est, outs);
            ASSERT_EQ(outs.size(), group.size());
            for (std::size_t i = 0; i < group.size(); ++i) {
              const int x = static_cast<int>(group[i]) % w, y = static_cast<int>(group[i]) / w;
              own.clear();
              bounder.estimates(*r, x, y, true, est, own);
              ASSERT_EQ(outs[i].size(), own.size()) << x << "," << y;
              for (std::size_t j = 0; j < own.size(); ++j) {
                EXPECT_EQ(outs[i][j].key, own[j].key) << x << "," << y;
                EXPECT_EQ(outs[i][j].error, own[j].error) << x << "," << y;
                EXPECT_EQ(outs[i][j].cost, own[j].cost) << x << "," << y;
              }
              estimates += own.size();
              pixels += sc->pixel_level(r->state(), x, y) == 2 && sc->camera().ray(x, y).hits();
            }
          }
        EXPECT_GT(estimates, 0u);
        // In the first image parallel rays along z share: about one walk per
        // column of cells (a group split by a cell face walks twice), where
        // each perspective ray walks alone. (Pixels whose fronts moved walk
        // alone, or with those whose fronts are where theirs is.)
        if (persp)
          EXPECT_EQ(walks, pixels);
        else if (round == 0)
          EXPECT_LT(walks * 4, pixels);
      }
    }
  }
}

TEST(ProgressiveSegments, RefineFrontsAndSegmentsRejectBadInput) {
  auto v = shells(54);
  auto sc = pyramid_scene(v, engine::Camera::ortho_z(v->dims(), v->spacing()), {}, 2);
  auto r = engine::make_renderer(engine::Method::vp, *sc, at(2), plane(4));
  engine::Counters c;
  r->render(c);
  const auto outside = static_cast<std::uint32_t>(sc->width() * sc->height());
  const std::vector<engine::Renderer::FrontRefinement> off{{outside, 4}};
  EXPECT_THROW(r->refine_fronts(off, c), std::invalid_argument);
  const std::vector<engine::Renderer::FrontRefinement> odd{{0, 3}};
  EXPECT_THROW(r->refine_fronts(odd, c), std::invalid_argument);
  using S = engine::Renderer::SegmentRefinement;
  const std::vector<S> s_off{{outside, 0, 4}}, s_odd{{0, 0, 3}}, s_empty{{0, 4, 4}}, s_past{{0, 0, 1u << 30}};
  // A good span before a bad one: refused whole, the state as it was.
  const std::uint32_t first = sc->first_key(0, 0);
  const std::vector<S> s_mixed{{0, first, first + 4}, {1, 0, 1u << 30}};
  const engine::SceneState before = r->state();
  const auto image = r->image();
  for (const auto* bad : {&s_off, &s_odd, &s_empty, &s_past, &s_mixed})
    EXPECT_THROW(r->refine_segments(*bad, c), std::invalid_argument);
  EXPECT_EQ(r->state().fine_bits, before.fine_bits);
  EXPECT_EQ(r->image(), image);
  EXPECT_EQ(r->validate(), "");
}

TEST(TransferFunctionRange, RampsClassesAndGaps) {
  const auto tf = tf_from(R"({"unit_distance": 1, "classes": [
    {"name": "a", "range": [0, 10], "color": [1, 0, 0], "opacity": [[2, 0.1], [6, 0.5]]},
    {"name": "b", "range": [20, 30], "color": [0, 0, 1], "opacity": [[20, 0.2], [30, 0.2]]}]})");
  auto r = tf.range(3, 5);
  EXPECT_FLOAT_EQ(r.opacity_lo, 0.2f);
  EXPECT_FLOAT_EQ(r.opacity_hi, 0.4f);
  EXPECT_FALSE(r.constant);
  r = tf.range(6.5f, 9);  // the held end of the ramp
  EXPECT_FLOAT_EQ(r.opacity_lo, 0.5f);
  EXPECT_FLOAT_EQ(r.opacity_hi, 0.5f);
  EXPECT_TRUE(r.constant);
  r = tf.range(5, 25);  // a, the gap, b
  EXPECT_EQ(r.opacity_lo, 0.0f);
  EXPECT_FLOAT_EQ(r.opacity_hi, 0.5f);
  EXPECT_EQ(r.colour_lo, glm::vec3(0, 0, 0));
  EXPECT_EQ(r.colour_hi, glm::vec3(1, 0, 1));
  r = tf.range(12, 18);  // the gap only
  EXPECT_EQ(r.opacity_hi, 0.0f);
  EXPECT_TRUE(r.constant);
  r = tf.range(std::numeric_limits<float>::quiet_NaN(), 1);  // unknown: everything
  EXPECT_EQ(r.opacity_lo, 0.0f);
  EXPECT_FLOAT_EQ(r.opacity_hi, 0.5f);
}

TEST(Progressive, RefinePixelsRejectsBadInput) {
  auto v = shells(48);
  auto sc = pyramid_scene(v, engine::Camera::ortho_z(v->dims(), v->spacing()), {}, 1);
  auto r = engine::make_renderer(engine::Method::vp, *sc, at(1), plane(4));
  engine::Counters c;
  r->render(c);
  const std::uint32_t bad[] = {static_cast<std::uint32_t>(sc->width() * sc->height())};
  EXPECT_THROW(r->refine_pixels(bad, 0, c), std::invalid_argument);
  const std::uint32_t ok[] = {0, 0, 5};
  EXPECT_THROW(r->refine_pixels(ok, 7, c), std::invalid_argument);
  r->refine_pixels(ok, 0, c);  // a pixel listed twice is refined once
  EXPECT_EQ(r->validate(), "");
  engine::ProgressiveOptions po;
  po.batches = 0;
  auto r2 = engine::make_renderer(engine::Method::vp, *sc, at(1), plane(4));
  EXPECT_THROW(engine::run_progressive(*r2, po), std::invalid_argument);
}

TEST(Progressive, MaySelectIsFalseOnlyWhereNoSampleHasTheClasses) {
  auto v = shells(49, {24, 20, 30});
  engine::SceneOptions o;
  o.termination = 0.0;
  const auto cam = engine::Camera::ortho(v->dims(), v->spacing(), glm::dvec3(0.2, 0.3, 1.0), glm::dvec3(0, 1, 0),
                                         26, 22, 1.3);
  auto sc = pyramid_scene(v, cam, o, 2);
  std::mt19937_64 rng(7);
  std::size_t no = 0, yes = 0;
  const auto tf = datasets::TransferFunction::sloth_default();
  for (int trial = 0; trial < 400; ++trial) {
    std::bitset<256> classes;
    classes.set(static_cast<std::size_t>(rng() % static_cast<std::uint64_t>(tf.class_count())));
    if (rng() % 3 == 0) classes.set(static_cast<std::size_t>(rng() % static_cast<std::uint64_t>(tf.class_count())));
    const auto lo = static_cast<std::uint32_t>(rng() % 40), hi = lo + 1 + static_cast<std::uint32_t>(rng() % 40);
    const int x = static_cast<int>(rng() % static_cast<std::uint64_t>(sc->width()));
    const int y = static_cast<int>(rng() % static_cast<std::uint64_t>(sc->height()));
    const bool may = sc->may_select(x, y, classes, lo, hi);
    bool has = false;
    for (int l = 0; l < sc->levels(); ++l) {
      std::vector<engine::Sample> s;
      engine::Counters c;
      sc->walk_range(at(l), x, y, lo, hi, s, c);
      for (const auto& smp : s) has = has || classes.test(smp.class_id);
    }
    if (!may) {
      ++no;
      EXPECT_FALSE(has) << x << "," << y << " keys " << lo << ".." << hi;
    } else {
      yes += has;
    }
  }
  EXPECT_GT(no, 20u);   // the query does rule pixels out
  EXPECT_GT(yes, 20u);  // and finds the ones that hold the classes
  EXPECT_TRUE(sc->may_select(0, 0, {}, 0, 10));  // no class selected = every class
}

// The tools after a progressive run, as the viewer applies them: a
// reduction to 0 (cells reopen, rays continue), an intensification and a
// refinement on the plane the segments schedule left, vp and sb, with early
// termination. Each edit gives the exact image of the edited scene within
// the structure's own bound, and the plane stays valid.
TEST(ProgressiveSegments, EditsAfterTheScheduleMatchExact) {
  datasets::PhantomOptions ph; ph.labels = false;
  auto v = std::make_shared<datasets::Volume>(datasets::make_phantom(ph).volume);
  engine::SceneOptions o;
  // Levels 0..3 with leaves as wide as level 0's, as the viewer builds them.
  const octree::Pyramid p(v, 3);
  std::vector<engine::LevelSpec> levels;
  for (int l = 0; l <= 3; ++l) levels.push_back({p.level(l), 1 << l, "L" + std::to_string(l), std::max(2, o.brick >> l)});
  auto sc = std::make_unique<engine::Scene>(engine::Camera::ortho_z(v->dims(), v->spacing()), std::move(levels),
                                            datasets::TransferFunction::sloth_default(), o);
  for (auto m : {engine::Method::vp, engine::Method::sb}) {
    SCOPED_TRACE(std::string(engine::method_name(m)));
    auto r = engine::make_renderer(m, *sc, at(3), plane(8));
    engine::ProgressiveOptions po;
    po.batches = 4;
    po.schedule = engine::Schedule::segments;
    ASSERT_EQ(engine::run_progressive(*r, po).stopped_by, "level 0");
    EXPECT_EQ(r->validate(), "");
    engine::OpacityEdit reduce;
    reduce.region = {0, 68, 128, 132, nullptr};
    reduce.factor = 0.0;
    reduce.classes.set(static_cast<std::size_t>(sc->tf().find("skin")));
    reduce.classes.set(static_cast<std::size_t>(sc->tf().find("fat")));
    reduce.classes.set(static_cast<std::size_t>(sc->tf().find("soft")));
    engine::OpacityEdit intensify;
    intensify.region = {6, 4, 34, 30, nullptr};
    intensify.factor = 3.0;
    engine::Counters c;
    for (const engine::OpacityEdit* e : {&reduce, &intensify}) {
      ASSERT_NO_THROW(r->edit(*e, c));
      EXPECT_EQ(r->validate(), "");
      engine::SceneState st;
      st.edits = r->state().edits;
      auto exact = engine::make_renderer(engine::Method::exact, *sc, st);
      exact->render(c);
      const auto img = r->image(), truth = exact->image();
      for (int y = 0; y < sc->height(); ++y)
        for (int x = 0; x < sc->width(); ++x) {
          const std::size_t i = static_cast<std::size_t>(y) * sc->width() + x;
          const double b = r->rounding_bound(x, y) + o.termination + 1.0 / 64 + 1e-6;
          for (int ch = 0; ch < 4; ++ch) ASSERT_LE(std::abs(img[i][ch] - truth[i][ch]), b) << x << "," << y << " ch " << ch;
        }
    }
  }
}
