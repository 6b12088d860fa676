// What a reduction everywhere (issue: an edit 10 x faster than VTK's
// re-render) costs on the plane as it is, against bounds of a hot-record
// layout, on the same records of a real volume. The plane's pass reads and
// writes every record of every pixel, so its cost is the bytes it moves:
//
//  * renderer: the vp renderer's edit everywhere (the peer run's
//    reduction: the plane's pass, the rays it reopened, the image);
//  * plane: VirtualPlane::scale_region over the whole image, bands of 8
//    rows on both threads (what the vp renderer runs, without its rays);
//  * hot12: the same carry pass over a 12-byte record per sample
//    (opacity, class, colour, count, cumulative count), pixels in one
//    array, no ids and no stored products: the least a pass that keeps
//    counts and colour sums can touch;
//  * hot12+ids+products: the same with the ids moved along (4 bytes) and
//    a product written per record (8 bytes) in arrays of their own;
//  * read12: summing the hot array, the memory floor.
//
// The hot passes are bounds, not a plane: they keep no cells_written and
// no early exit past an unchanged prefix (a reduction everywhere has none).
// Each iteration works on a fresh copy (not timed). Medians of 9.
//   build/tests/bench_record_layouts
// VPLANE_BENCH_VOLUME (default Debian mricron-data's ch2.nii.gz) and
// VPLANE_BENCH_TF (default datasets/mri.tf.json under VPLANE_SOURCE_ROOT
// or the working directory); the classes skin, grey and white go to 0.
#include <benchmark/benchmark.h>

#include <chrono>
#include <cstdio>
#include <cstdlib>
#include <exception>
#include <memory>
#include <string>
#include <vector>

#include <tbb/blocked_range.h>
#include <tbb/global_control.h>
#include <tbb/parallel_for.h>

#include "datasets/transfer_function.h"
#include "datasets/volume_io.h"
#include "engine/renderer.h"
#include "engine/tool_math.h"
#include "engine/virtual_plane.h"

using namespace vplane;

namespace {

using clock_type = std::chrono::steady_clock;
constexpr int cells = 64;  // K = 8

struct Hot {
  float opacity;
  std::uint8_t class_id, r, g, b;
  std::uint16_t count, slot;
};
static_assert(sizeof(Hot) == 12);
struct HotPixel {
  std::uint32_t offset, size;
  std::uint16_t filled;
  std::uint32_t sum[3];
};

struct World {
  int width = 0, height = 0;
  std::unique_ptr<engine::Scene> scene;
  std::unique_ptr<engine::Renderer> renderer;
  engine::OpacityEdit edit;
  std::unique_ptr<engine::VirtualPlane> plane;
  std::bitset<256> classes;
  std::uint64_t folded = 0;
  std::vector<HotPixel> pixels;
  std::vector<Hot> hot;
  std::vector<std::uint32_t> ids;
  std::vector<double> products;
};

std::string env_or(const char* name, const std::string& fallback) {
  const char* v = std::getenv(name);
  return v && *v ? std::string(v) : fallback;
}

const World& world() {
  static const World w = [] {
    World v;
    const std::string file = env_or("VPLANE_BENCH_VOLUME", "/usr/share/mricron/templates/ch2.nii.gz");
    const std::string tf_file = env_or("VPLANE_BENCH_TF", env_or("VPLANE_SOURCE_ROOT", ".") + "/datasets/mri.tf.json");
    std::shared_ptr<const datasets::Volume> vol;
    datasets::TransferFunction tf = datasets::TransferFunction::sloth_default();
    try {
      vol = std::make_shared<const datasets::Volume>(datasets::read_volume(file, {}, std::string("density")));
      tf = datasets::TransferFunction::load(tf_file);
    } catch (const std::exception& e) {  // one line naming the file and the problem
      std::fprintf(stderr, "bench_record_layouts: %s\n", e.what());
      std::exit(1);
    }
    for (const char* name : {"skin", "grey", "white"}) {
      const int c = tf.find(name);
      if (c < 0) {
        std::fprintf(stderr, "bench_record_layouts: %s: no class '%s'\n", tf_file.c_str(), name);
        std::exit(1);
      }
      v.classes.set(static_cast<std::size_t>(c));
    }
    v.folded = engine::fold_classes(v.classes);
    v.scene = std::make_unique<engine::Scene>(engine::Camera::ortho_z(vol->dims(), vol->spacing()),
                                              std::vector<engine::LevelSpec>{{vol, 1, "full"}}, tf, engine::SceneOptions{});
    const engine::Scene& scene = *v.scene;
    const engine::SceneState state;
    v.renderer = engine::make_renderer(engine::Method::vp, scene, state, engine::RendererOptions{});
    engine::Counters rc;
    v.renderer->render(rc);
    v.edit.region = engine::Region{0, 0, scene.width(), scene.height(), nullptr};
    v.edit.classes = v.classes;
    v.edit.factor = 0.0;
    v.width = scene.width();
    v.height = scene.height();
    engine::PlaneConfig pc;
    pc.width = v.width;
    pc.height = v.height;
    pc.stop_at_full = true;
    // The vp renderer's walk: to a quarter of the full net's transmittance.
    const double stop = std::max(std::exp(scene.stop_log_t()), engine::CarryTable(cells).full_below() * engine::full_reserve);
    v.plane = std::make_unique<engine::VirtualPlane>(pc);
    tbb::parallel_for(0, v.height, [&](int y) {
      std::vector<engine::Sample> s;
      engine::Counters c;
      for (int x = 0; x < v.width; ++x) {
        s.clear();
        scene.walk_to(state, x, y, 0, 1.0, stop, s, c);
        if (!s.empty()) v.plane->fill(x, y, s);
      }
    });
    v.pixels.resize(static_cast<std::size_t>(v.width) * v.height);
    for (int y = 0; y < v.height; ++y)
      for (int x = 0; x < v.width; ++x) {
        HotPixel& p = v.pixels[static_cast<std::size_t>(y) * v.width + x];
        p = HotPixel{static_cast<std::uint32_t>(v.hot.size()), 0, 0, {0, 0, 0}};
        double t = 1.0;
        for (const engine::SampleRecord& r : v.plane->samples(x, y)) {
          v.hot.push_back({r.opacity, r.class_id, r.rgb[0], r.rgb[1], r.rgb[2], r.count, r.slot});
          v.ids.push_back(r.id);
          t = engine::absorb(t, r.opacity);
          v.products.push_back(t);
          p.filled = r.slot;
          for (int ch = 0; ch < 3; ++ch) p.sum[ch] += std::uint32_t(r.count) * r.rgb[ch];
          ++p.size;
        }
      }
    return v;
  }();
  return w;
}

// The carry pass of a reduction to 0 over one hot pixel; with `Cold`, ids
// follow the records and a product is written per record.
template <bool Cold>
void reduce_hot(const World& w, HotPixel& p, Hot* hot, std::uint32_t* ids, double* products) {
  Hot* r = hot + p.offset;
  std::uint32_t* id = ids + p.offset;
  double* tr = products + p.offset;
  double t = 1.0;
  int prev = 0;
  std::uint32_t out = 0;
  std::int32_t d[3] = {0, 0, 0};
  for (std::uint32_t j = 0; j < p.size; ++j) {
    Hot e = r[j];
    if ((w.folded >> (e.class_id & 63)) & 1) {
      d[0] -= e.count * e.r;
      d[1] -= e.count * e.g;
      d[2] -= e.count * e.b;
      continue;
    }
    t = engine::absorb(t, e.opacity);
    const int c = engine::carry_filled(t, cells);
    const int dc = (c - prev) - int(e.count);
    d[0] += dc * e.r;
    d[1] += dc * e.g;
    d[2] += dc * e.b;
    e.count = static_cast<std::uint16_t>(c - prev);
    e.slot = static_cast<std::uint16_t>(c);
    prev = c;
    if constexpr (Cold) {
      id[out] = id[j];
      tr[out] = t;
    }
    r[out++] = e;
    if (c == cells) {
      for (std::uint32_t k = j + 1; k < p.size; ++k) {
        d[0] -= r[k].count * r[k].r;
        d[1] -= r[k].count * r[k].g;
        d[2] -= r[k].count * r[k].b;
        if (r[k].slot == cells) break;
      }
      break;
    }
  }
  p.size = out;
  p.filled = static_cast<std::uint16_t>(prev);
  for (int ch = 0; ch < 3; ++ch) p.sum[ch] += static_cast<std::uint32_t>(d[ch]);
}

void rows(int height, auto&& f) {
  tbb::parallel_for(tbb::blocked_range<int>(0, height, 8), [&](const tbb::blocked_range<int>& r) { f(r.begin(), r.end()); });
}

void BM_Layout(benchmark::State& st) {
  tbb::global_control gc(tbb::global_control::max_allowed_parallelism, 2);
  const World& w = world();
  const int which = static_cast<int>(st.range(0));
  std::vector<glm::vec4> image(w.pixels.size());
  const double to_colour = 1.0 / (255.0 * cells), to_alpha = 1.0 / cells;
  for (auto _ : st) {
    double seconds = 0.0;
    if (which == 4) {
      auto r = w.renderer->clone();
      engine::Counters c;
      const auto t0 = clock_type::now();
      r->edit(w.edit, c);
      seconds = std::chrono::duration<double>(clock_type::now() - t0).count();
    } else if (which == 0) {
      engine::VirtualPlane v = w.plane->clone();
      const auto t0 = clock_type::now();
      rows(w.height, [&](int y0, int y1) {
        thread_local std::vector<engine::PixelChange> changed;
        changed.clear();
        engine::Selection sel;
        sel.classes = w.classes;
        sel.folded = w.folded;
        sel.y0 = y0;
        sel.y1 = y1;
        sel.x1 = w.width;
        v.scale_region(sel, 0.0, changed);
      });
      seconds = std::chrono::duration<double>(clock_type::now() - t0).count();
    } else if (which == 3) {
      const std::vector<Hot> hot = w.hot;
      std::vector<std::uint64_t> sums(1024, 0);
      const auto t0 = clock_type::now();
      tbb::parallel_for(tbb::blocked_range<std::size_t>(0, hot.size(), std::size_t(1) << 16),
                        [&](const tbb::blocked_range<std::size_t>& r) {
                          std::uint64_t s = 0;
                          for (std::size_t i = r.begin(); i < r.end(); ++i) s += hot[i].count + hot[i].class_id;
                          sums[(r.begin() >> 16) & 1023] += s;
                        });
      seconds = std::chrono::duration<double>(clock_type::now() - t0).count();
      benchmark::DoNotOptimize(sums.data());
    } else {
      std::vector<HotPixel> px = w.pixels;
      std::vector<Hot> hot = w.hot;
      std::vector<std::uint32_t> ids = w.ids;
      std::vector<double> products = w.products;
      const auto t0 = clock_type::now();
      rows(w.height, [&](int y0, int y1) {
        for (int y = y0; y < y1; ++y)
          for (int x = 0; x < w.width; ++x) {
            const std::size_t i = static_cast<std::size_t>(y) * w.width + x;
            HotPixel& p = px[i];
            if (!p.size) continue;
            if (which == 1)
              reduce_hot<false>(w, p, hot.data(), ids.data(), products.data());
            else
              reduce_hot<true>(w, p, hot.data(), ids.data(), products.data());
            image[i] = glm::vec4(float(p.sum[0] * to_colour), float(p.sum[1] * to_colour), float(p.sum[2] * to_colour),
                                 float(p.filled * to_alpha));
          }
      });
      seconds = std::chrono::duration<double>(clock_type::now() - t0).count();
    }
    st.SetIterationTime(seconds);
  }
  st.counters["records"] = double(w.hot.size());
  st.SetLabel(which == 4 ? "renderer" : which == 0 ? "plane" : which == 1 ? "hot12" : which == 2 ? "hot12+ids+products" : "read12");
}

}  // namespace

BENCHMARK(BM_Layout)->DenseRange(0, 4)->Unit(benchmark::kMillisecond)->UseManualTime()->Iterations(9)->Repetitions(3)->ReportAggregatesOnly(true);

BENCHMARK_MAIN();
