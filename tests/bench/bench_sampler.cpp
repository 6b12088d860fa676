// Microbenchmark of the sampler every renderer shares (engine/scene.h): ns
// per volume sample of a whole first render (a new renderer each iteration)
// of the scale-1 sloth by exact, and by vp at K = 8 on the same sampler
// (what the plane's fill adds), ortho-z,
// one-voxel step, at the full level and at z/2, shaded and unshaded, on 1
// and 2 threads, with the gradient bricks and without them (six trilinear
// lookups per shaded sample, SceneOptions::gradient_bricks = false), side by
// side in one run. A sample is a position interpolated and classified
// (Counters::samples); ns per sample is the render's wall time times the
// threads over the samples, so it is comparable across thread counts.
//   build/tests/bench_sampler --benchmark_out=results/bench_sampler.json --benchmark_out_format=json
// VPLANE_BENCH_VOLUME=FILE renders that volume (any format `vplane info`
// reads, its density grid) with the same transfer function instead of the
// sloth, e.g. the MRI template of Debian's mricron-data; VPLANE_BENCH_TF=FILE
// with the transfer function of that file (e.g. datasets/mri.tf.json).
#include <benchmark/benchmark.h>

#include <chrono>
#include <cstdio>
#include <cstdlib>
#include <exception>
#include <memory>
#include <vector>

#include <tbb/global_control.h>

#include "datasets/phantom.h"
#include "datasets/transfer_function.h"
#include "datasets/volume_io.h"
#include "engine/renderer.h"

using namespace vplane;

namespace {

std::shared_ptr<const datasets::Volume> sloth() {
  static const auto v = [] {
    if (const char* file = std::getenv("VPLANE_BENCH_VOLUME"); file && *file) {
      try {
        return std::make_shared<const datasets::Volume>(datasets::read_volume(file, {}, std::string("density")));
      } catch (const std::exception& e) {  // one line naming the file and the problem, not an abort
        std::fprintf(stderr, "bench_sampler: VPLANE_BENCH_VOLUME: %s\n", e.what());
        std::exit(1);
      }
    }
    datasets::PhantomOptions po;
    po.labels = false;
    return std::make_shared<const datasets::Volume>(datasets::make_phantom(po).volume);
  }();
  return v;
}

const datasets::TransferFunction& transfer_function() {
  static const auto tf = [] {
    if (const char* file = std::getenv("VPLANE_BENCH_TF"); file && *file) {
      try {
        return datasets::TransferFunction::load(file);
      } catch (const std::exception& e) {
        std::fprintf(stderr, "bench_sampler: VPLANE_BENCH_TF: %s\n", e.what());
        std::exit(1);
      }
    }
    return datasets::TransferFunction::sloth_default();
  }();
  return tf;
}

void render_bench(benchmark::State& st, engine::Method method) {
  const int level = static_cast<int>(st.range(0));
  const bool shaded = st.range(1) != 0;
  const int threads = static_cast<int>(st.range(2));
  const bool bricks = st.range(3) != 0;
  tbb::global_control gc(tbb::global_control::max_allowed_parallelism, static_cast<std::size_t>(threads));
  const auto full = sloth();
  auto half = std::make_shared<const datasets::Volume>(datasets::compress_pairs(*full, 2));
  engine::SceneOptions so;
  so.shading.enabled = shaded;
  so.gradient_bricks = bricks;
  const engine::Scene scene(engine::Camera::ortho_z(full->dims(), full->spacing()),
                            {{full, 1, "full"}, {half, 2, "z/2"}}, transfer_function(), so);
  engine::SceneState state;
  state.base = level;
  auto r = engine::make_renderer(method, scene, state, {});
  std::uint64_t samples = 0;
  double seconds = 0.0;
  {
    engine::Counters warm;
    r->render(warm);
  }
  for (auto _ : st) {
    engine::Counters c;
    // A fresh renderer each time, as a first render (vp's plane is new).
    auto fresh = engine::make_renderer(method, scene, state, {});
    const auto t0 = std::chrono::steady_clock::now();
    fresh->render(c);
    const double dt = std::chrono::duration<double>(std::chrono::steady_clock::now() - t0).count();
    st.SetIterationTime(dt);
    seconds += dt;
    samples = c.samples;
  }
  st.counters["samples"] = double(samples);
  st.counters["ns/sample"] = samples ? seconds * threads * 1e9 / (double(samples) * double(st.iterations())) : 0.0;
  st.SetLabel(std::string(engine::method_name(method)) + " " + (level == 0 ? "full" : "z/2") + (shaded ? " shaded" : " unshaded") + " " +
              std::to_string(threads) + (threads == 1 ? " thread" : " threads") +
              (shaded ? bricks ? ", bricks" : ", six lookups" : ""));
}

void args(benchmark::internal::Benchmark* b) {
  for (int level : {0, 1})
    for (int threads : {1, 2}) {
      b->Args({level, 1, threads, 1});
      b->Args({level, 1, threads, 0});
      b->Args({level, 0, threads, 1});
    }
}

void BM_ExactRender(benchmark::State& st) { render_bench(st, engine::Method::exact); }
// The virtual plane's first render (K = 8) on the same sampler: what the
// plane adds to the walk.
void BM_VpRender(benchmark::State& st) { render_bench(st, engine::Method::vp); }

void vp_args(benchmark::internal::Benchmark* b) {
  for (int level : {0, 1}) b->Args({level, 1, 2, 1});
}

}  // namespace

BENCHMARK(BM_VpRender)->Apply(vp_args)->Unit(benchmark::kMillisecond)->UseManualTime()->Iterations(5)->Repetitions(3)->ReportAggregatesOnly(true);
BENCHMARK(BM_ExactRender)->Apply(args)->Unit(benchmark::kMillisecond)->UseManualTime()->Iterations(5)->Repetitions(3)->ReportAggregatesOnly(true);

BENCHMARK_MAIN();
