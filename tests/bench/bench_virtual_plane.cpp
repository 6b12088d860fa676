// Microbenchmarks of the virtual plane: fill and each tool, for K in
// {2, 4, 8, 16, 32} and both layouts. Rates are reported per sample and per
// cell written, so layouts and rates compare on one scale.
#include <benchmark/benchmark.h>

#include <random>
#include <vector>

#include "engine/virtual_plane.h"

using namespace vplane::engine;

namespace {

constexpr int side = 32;     // pixels per image side
constexpr int ray_len = 64;  // samples per ray, as the compressed sloth's depth

std::vector<Sample> ray(std::mt19937_64& rng) {
  std::uniform_real_distribution<float> u(0.0f, 1.0f);
  std::vector<Sample> s;
  for (int i = 0; i < ray_len; ++i)
    s.push_back(Sample{glm::vec3(u(rng), u(rng), u(rng)), 0.08 * u(rng), static_cast<std::uint8_t>(i % 4),
                       static_cast<std::uint32_t>(i + 1) * 4});
  return s;
}

VirtualPlane filled_plane(Layout layout, int k, const std::vector<std::vector<Sample>>& rays) {
  VirtualPlane vp(PlaneConfig{side, side, k, layout, Policy::carry, PathKind::bayer});
  for (int p = 0; p < side * side; ++p) vp.fill(p % side, p / side, rays[static_cast<std::size_t>(p)]);
  return vp;
}

std::vector<std::vector<Sample>> rays() {
  std::mt19937_64 rng(1);
  std::vector<std::vector<Sample>> r;
  for (int p = 0; p < side * side; ++p) r.push_back(ray(rng));
  return r;
}

void report(benchmark::State& st, std::size_t samples, std::size_t cells) {
  st.counters["samples/s"] = benchmark::Counter(double(samples), benchmark::Counter::kIsRate);
  st.counters["cells/s"] = benchmark::Counter(double(cells), benchmark::Counter::kIsRate);
}

void BM_Fill(benchmark::State& st) {
  const auto layout = static_cast<Layout>(st.range(0));
  const int k = static_cast<int>(st.range(1));
  const auto r = rays();
  std::size_t samples = 0, cells = 0;
  for (auto _ : st) {
    VirtualPlane vp(PlaneConfig{side, side, k, layout, Policy::carry, PathKind::bayer});
    for (int p = 0; p < side * side; ++p) cells += vp.fill(p % side, p / side, r[static_cast<std::size_t>(p)]);
    samples += std::size_t(side) * side * ray_len;
    benchmark::DoNotOptimize(vp);
  }
  report(st, samples, cells);
}

// factor < 1: reduction; > 1: intensification; of one class in every pixel.
template <int Tenths>
void BM_Scale(benchmark::State& st) {
  const auto layout = static_cast<Layout>(st.range(0));
  const int k = static_cast<int>(st.range(1));
  const auto r = rays();
  std::size_t samples = 0, cells = 0;
  Selection sel;
  sel.classes.set(1);
  for (auto _ : st) {
    st.PauseTiming();
    VirtualPlane vp = filled_plane(layout, k, r);
    st.ResumeTiming();
    const EditStats e = vp.scale_opacity(sel, Tenths / 10.0);
    samples += e.samples;
    cells += e.cells_written;
  }
  report(st, samples, cells);
}

void BM_Refine(benchmark::State& st) {
  const auto layout = static_cast<Layout>(st.range(0));
  const int k = static_cast<int>(st.range(1));
  const auto r = rays();
  std::size_t samples = 0, cells = 0;
  // Every pixel: samples 16..31 each refined into two half-spacing samples.
  std::vector<std::vector<Sample>> fine;
  for (int i = 16; i < 32; ++i) {
    const std::uint32_t id = static_cast<std::uint32_t>(i + 1) * 4;
    fine.push_back({Sample{glm::vec3(0.5f), 0.03, 1, id}, Sample{glm::vec3(0.7f), 0.05, 1, id + 2}});
  }
  std::vector<Replacement> reps;
  for (int i = 16; i < 32; ++i)
    reps.push_back({static_cast<std::uint32_t>(i + 1) * 4, fine[static_cast<std::size_t>(i - 16)]});
  for (auto _ : st) {
    st.PauseTiming();
    VirtualPlane vp = filled_plane(layout, k, r);
    st.ResumeTiming();
    for (int p = 0; p < side * side; ++p) {
      const EditStats e = vp.refine(p % side, p / side, reps);
      samples += e.samples;
      cells += e.cells_written;
    }
  }
  report(st, samples, cells);
}

void args(benchmark::internal::Benchmark* b) {
  for (int layout : {0, 1})
    for (int k : {2, 4, 8, 16, 32}) b->Args({layout, k});
  b->ArgNames({"layout(0=faithful,1=compact)", "K"})->Unit(benchmark::kMillisecond);
}

}  // namespace

BENCHMARK(BM_Fill)->Apply(args);
BENCHMARK(BM_Scale<5>)->Name("BM_Reduce")->Apply(args);
BENCHMARK(BM_Scale<25>)->Name("BM_Intensify")->Apply(args);
BENCHMARK(BM_Refine)->Apply(args);
BENCHMARK_MAIN();
