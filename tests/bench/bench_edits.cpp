// Microbenchmarks of the Table I edits at the renderer level, on the scale-1
// sloth with the protocol's regions (harness/cmd_table1.cpp): reduction,
// intensification and refinement for vp, sb and sb-array at K = 4, 8, 16.
// Each iteration edits a fresh clone of the state before the step (the
// clone is not timed), so every run measures the same edit. Reported: ns
// per touched pixel (pixels the edit changed or recomposited) and the
// touched pixels themselves; `vplane table1` gives the seconds of a step.
// VPLANE_BENCH_COLD=1 writes 64 MiB between clone and edit (caches as an
// interleaved protocol leaves them); VPLANE_BENCH_RAYS=full|threshold|keep
// picks vp's RendererOptions::vp_rays. results/bench_edits.md:
//   build/tests/bench_edits --benchmark_out=results/bench_edits.json --benchmark_out_format=json
//   harness/plots.py edits
#include <benchmark/benchmark.h>

#include <chrono>
#include <cmath>
#include <cstdio>
#include <cstdlib>
#include <string>
#include <map>
#include <memory>
#include <tuple>
#include <vector>

#include "datasets/phantom.h"
#include "datasets/transfer_function.h"
#include "engine/renderer.h"

using namespace vplane;

namespace {

struct World {
  std::shared_ptr<const datasets::Volume> full;
  std::unique_ptr<engine::Scene> scene;
  engine::SceneState base;
  engine::OpacityEdit reduce, intensify;
  engine::Refinement refine;
};

const World& world() {
  static const World w = [] {
    World v;
    datasets::PhantomOptions po;
    po.labels = false;
    v.full = std::make_shared<datasets::Volume>(datasets::make_phantom(po).volume);
    auto half = std::make_shared<datasets::Volume>(datasets::compress_pairs(*v.full, 2));
    const auto tf = datasets::TransferFunction::sloth_default();
    v.scene = std::make_unique<engine::Scene>(engine::Camera::ortho_z(v.full->dims(), v.full->spacing()),
                                              std::vector<engine::LevelSpec>{{v.full, 1, "full"}, {half, 2, "z/2"}},
                                              tf, engine::SceneOptions{});
    v.base.base = 1;
    const datasets::SlothGeometry g = datasets::sloth_geometry(1);
    const int h = v.scene->height();
    auto rect = [&](const datasets::Box& b) {
      return engine::Region{static_cast<int>(std::floor(b.lo.x)), h - static_cast<int>(std::ceil(b.hi.y)),
                            static_cast<int>(std::ceil(b.hi.x)), h - static_cast<int>(std::floor(b.lo.y)), nullptr};
    };
    v.reduce.region = rect(g.middle);
    for (int c = 0; c < tf.class_count(); ++c)
      if (tf.at(c).name != "bone" && tf.at(c).name != "heart") v.reduce.classes.set(static_cast<std::size_t>(c));
    v.reduce.factor = 0.0;
    v.intensify.region = rect(g.heart);
    v.intensify.classes.set(static_cast<std::size_t>(tf.find("heart")));
    v.intensify.factor = 3.0;
    v.refine.region = rect(g.heart);
    v.refine.key_lo = 0;
    v.refine.key_hi = static_cast<std::uint32_t>(std::floor(g.heart.lo.z));
    v.refine.level = 0;
    return v;
  }();
  return w;
}

enum Step { reduction, intensification, refinement };

// The renderer just before `step` (Table I's steps apply cumulatively),
// made once per (method, K, step).
const engine::Renderer& before(engine::Method m, int k, Step step) {
  static std::map<std::tuple<int, int, int>, std::unique_ptr<engine::Renderer>> cache;
  auto& r = cache[{static_cast<int>(m), k, step}];
  if (!r) {
    const World& w = world();
    engine::RendererOptions o;
    o.plane.rate = k;
    if (const char* e = std::getenv("VPLANE_BENCH_RAYS")) {
      const std::string v = e;
      if (v != "full" && v != "threshold" && v != "keep") {
        std::fprintf(stderr, "bench_edits: VPLANE_BENCH_RAYS must be full, threshold or keep, not '%s'\n", e);
        std::exit(2);
      }
      o.vp_rays = v == "full" ? engine::VpRays::full : v == "keep" ? engine::VpRays::keep : engine::VpRays::threshold;
    }
    r = engine::make_renderer(m, *w.scene, w.base, o);
    engine::Counters c;
    r->render(c);
    if (step > reduction) r->edit(w.reduce, c);
    if (step > intensification) r->edit(w.intensify, c);
  }
  return *r;
}

void BM_Edit(benchmark::State& st) {
  const auto m = static_cast<engine::Method>(st.range(0));
  const int k = static_cast<int>(st.range(1));
  const auto step = static_cast<Step>(st.range(2));
  const World& w = world();
  const engine::Renderer& b = before(m, k, step);
  std::uint64_t pixels = 0;
  double seconds = 0.0;
  // Cold caches, as a protocol that interleaves methods sees them: a
  // buffer larger than the last-level cache is written between clone and edit.
  const bool cold = std::getenv("VPLANE_BENCH_COLD") != nullptr;
  static std::vector<char> flush(cold ? std::size_t(64) << 20 : 0);
  for (auto _ : st) {
    auto r = b.clone();
    engine::Counters c;
    if (cold)
      for (std::size_t i = 0; i < flush.size(); i += 64) flush[i] = static_cast<char>(flush[i] + 1);
    const auto t0 = std::chrono::steady_clock::now();
    if (step == refinement)
      r->refine(w.refine, c);
    else
      r->edit(step == reduction ? w.reduce : w.intensify, c);
    const double dt = std::chrono::duration<double>(std::chrono::steady_clock::now() - t0).count();
    st.SetIterationTime(dt);
    seconds += dt;
    pixels = c.pixels;
  }
  st.counters["pixels"] = double(pixels);
  st.counters["ns/pixel"] = pixels ? seconds * 1e9 / (double(pixels) * double(st.iterations())) : 0.0;
  st.SetLabel(std::string(engine::method_name(m)) + (step == reduction ? " reduce" : step == intensification ? " intensify" : " refine"));
}

void args(benchmark::internal::Benchmark* b) {
  for (int step : {reduction, intensification, refinement})
    for (int k : {4, 8, 16})
      for (auto m : {engine::Method::vp, engine::Method::sb, engine::Method::sb_array})
        b->Args({static_cast<int>(m), k, step});
}

}  // namespace

BENCHMARK(BM_Edit)->Apply(args)->Unit(benchmark::kMicrosecond)->UseManualTime()->Iterations(15)->Repetitions(5)->ReportAggregatesOnly(true);

BENCHMARK_MAIN();
