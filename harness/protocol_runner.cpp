#include "harness/protocol_runner.h"

#include <algorithm>
#include <limits>
#include <chrono>
#include <cstdio>
#include <filesystem>
#include <map>
#include <sstream>

#include <tbb/parallel_for.h>

#include "datasets/error.h"
#include "datasets/phantom.h"
#include "datasets/volume_io.h"
#include "harness/image_io.h"
#include "harness/interrupt.h"
#include "harness/run_info.h"
#include "harness/scene_setup.h"

namespace vplane::harness {

namespace {

namespace fs = std::filesystem;
using clock_type = std::chrono::steady_clock;

double since(clock_type::time_point t0) { return std::chrono::duration<double>(clock_type::now() - t0).count(); }

std::string resolve(const std::string& dir, const std::string& file) {
  const fs::path f(file);
  return f.is_absolute() || dir.empty() ? file : (fs::path(dir) / f).string();
}

void apply(engine::Renderer& r, const ResolvedStep& s, engine::Counters& c) {
  const std::string& op = s.step->op;
  if (op == "render")
    r.render(c);
  else if (op == "refine")
    r.refine(s.refinement, c);
  else
    r.edit(s.edit, c);
}

std::string fmt(double v) { return format_number(v); }

// Pixels of an approximate image outside the carry policy's bound of the
// exact one: samples(x, y, out) gives pixel (x, y)'s samples as its exact
// renderer composites them.
template <class Samples>
long long count_outside(const engine::Scene& scene, const std::vector<glm::vec4>& vp,
                        const std::vector<glm::vec4>& exact, int cells, Samples&& samples) {
  const int w = scene.width(), h = scene.height();
  const double slack = scene.options().termination > 0.0 ? scene.options().termination + 1.0 / cells : 0.0;
  std::vector<long long> per_row(static_cast<std::size_t>(h), 0);
  tbb::parallel_for(0, h, [&](int y) {
    std::vector<engine::Sample> s;
    for (int x = 0; x < w; ++x) {
      s.clear();
      samples(x, y, s);
      const double colour_bound = engine::carry_bound(s, cells) + 0.5 / 255.0 + slack + 1e-6;
      const double alpha_bound = 0.5 / cells + slack + 1e-6;
      const std::size_t i = static_cast<std::size_t>(y) * w + x;
      bool out = std::abs(vp[i].a - exact[i].a) > alpha_bound;
      for (int ch = 0; ch < 3; ++ch) out = out || std::abs(vp[i][ch] - exact[i][ch]) > colour_bound;
      per_row[static_cast<std::size_t>(y)] += out;
    }
  });
  long long n = 0;
  for (long long v : per_row) n += v;
  return n;
}


// The same for splat-vp at one ray point per pixel, from the exact splat's
// samples.
long long count_outside_bound_splat(const engine::Scene& scene, const engine::SceneState& state,
                                    const engine::SplatOptions& so, const std::vector<glm::vec4>& vp,
                                    const std::vector<glm::vec4>& exact, int cells) {
  if (so.zoom != 1) return -1;
  const engine::Splatter sp(scene, state.base, so);
  return count_outside(scene, vp, exact, cells, [&](int x, int y, std::vector<engine::Sample>& s) {
    engine::Counters c;
    sp.gather(state, x, y, 0, UINT32_MAX, 0.0, true, s, c);
  });
}

}  // namespace

long long count_outside_bound(const engine::Scene& scene, const engine::SceneState& state,
                              const std::vector<glm::vec4>& vp, const std::vector<glm::vec4>& exact, int cells) {
  return count_outside(scene, vp, exact, cells, [&](int x, int y, std::vector<engine::Sample>& s) {
    engine::Counters c;
    scene.walk(state, x, y, 0, 0.0, s, c);
  });
}

double MethodStep::median() const { return seconds.empty() ? 0.0 : harness::median(seconds); }
double MethodStep::min() const { return seconds.empty() ? 0.0 : *std::min_element(seconds.begin(), seconds.end()); }
double MethodStep::max() const { return seconds.empty() ? 0.0 : *std::max_element(seconds.begin(), seconds.end()); }

PairedRatio paired_ratio(const MethodStep& num, const MethodStep& den) {
  PairedRatio r;
  std::vector<double> q;
  for (std::size_t i = 0; i < std::min(num.seconds.size(), den.seconds.size()); ++i)
    if (den.seconds[i] > 0.0) q.push_back(num.seconds[i] / den.seconds[i]);
  if (q.empty()) return r;
  std::sort(q.begin(), q.end());
  // Quantiles by linear interpolation between order statistics.
  const auto at = [&](double f) {
    const double pos = f * double(q.size() - 1);
    const auto lo = static_cast<std::size_t>(pos);
    const std::size_t hi = std::min(lo + 1, q.size() - 1);
    return q[lo] + (q[hi] - q[lo]) * (pos - double(lo));
  };
  r.median = at(0.5);
  r.q1 = at(0.25);
  r.q3 = at(0.75);
  r.runs = q.size();
  return r;
}

const MethodStep* ProtocolRun::find(const std::string& step, const std::string& method) const {
  for (const auto& r : rows)
    if (r.step == step && r.method == method) return &r;
  return nullptr;
}

ProtocolRun run_protocol(const Protocol& p, const RunOptions& options) {
  const auto t_start = clock_type::now();
  ProtocolRun run;
  std::shared_ptr<const datasets::Volume> vol;
  if (p.phantom) {
    datasets::PhantomOptions po;
    po.kind = *datasets::phantom_kind_from_name(*p.phantom);
    po.scale = p.phantom_scale;
    po.seed = p.phantom_seed;
    po.labels = false;
    vol = std::make_shared<const datasets::Volume>(datasets::make_phantom(po).volume);
    run.volume_name = "phantom " + *p.phantom + " scale " + std::to_string(p.phantom_scale) + " seed " +
                      std::to_string(p.phantom_seed);
  } else {
    run.volume_name = resolve(p.dir, p.volume_file);
    vol = std::make_shared<const datasets::Volume>(datasets::read_volume(run.volume_name));
  }
  datasets::TransferFunction tf =
      p.tf_file ? datasets::TransferFunction::load(resolve(p.dir, *p.tf_file)) : datasets::TransferFunction::sloth_default();
  SceneSetup setup = make_scene(vol, std::move(tf), p.camera, p.steps[0].compress, p.scene, p.path);
  const engine::Scene& scene = *setup.scene;
  const std::vector<ResolvedStep> steps = resolve_steps(p, scene, setup.state);
  for (engine::Method m : p.methods) check_memory(scene, m, p.plane, p.sb_samples, p.path);
  if (!options.out.empty()) {
    std::error_code ec;
    fs::create_directories(options.out, ec);
    if (ec || !fs::is_directory(options.out)) throw datasets::InputError(options.out, "cannot create the output directory");
  }
  run.dims = vol->dims();
  run.width = scene.width();
  run.height = scene.height();
  run.camera = scene.camera().describe();
  run.level = scene.level(setup.state.base).name;
  std::fprintf(stderr, "protocol %s: %s, %s, %zu steps x %zu methods x %d runs\n", p.path.c_str(),
               run.volume_name.c_str(), run.camera.c_str(), steps.size(), p.methods.size(), p.runs);

  engine::RendererOptions ro;
  ro.plane = p.plane;
  ro.sb_samples = p.sb_samples;
  ro.vp_rays = p.vp_rays;
  std::vector<std::unique_ptr<engine::Renderer>> current(p.methods.size());
  // The truth of each family (exact for ray casting, splat-exact for
  // splatting): the listed method's image, or an untimed reference.
  std::map<engine::Method, std::unique_ptr<engine::Renderer>> references;
  for (std::size_t k = 0; k < steps.size(); ++k) {
    const ResolvedStep& s = steps[k];
    std::vector<MethodStep> rows(p.methods.size());
    // The protocol's runs, then more while the fastest method's timed
    // seconds are below the budget (RunOptions::min_step_seconds). Whether
    // a run is the last is decided before it, from the runs so far (the
    // fastest method's seconds plus its mean run), so that only the last
    // run's renderer is kept, in place of its source, as the protocol's
    // fixed runs always did: one renderer beside the sources at any time
    // (a scale-4 sample buffer is 1 GiB).
    const int cap = p.runs * std::max(1, options.max_runs_factor);
    const auto last_run = [&](int run_i) {
      const int after = run_i + 1;
      if (after < p.runs) return false;
      if (after >= cap) return true;
      double fastest = std::numeric_limits<double>::infinity();
      for (const MethodStep& r : rows) {
        double sum = 0.0;
        for (double x : r.seconds) sum += x;
        const double mean = r.seconds.empty() ? 0.0 : sum / double(r.seconds.size());
        fastest = std::min(fastest, sum + mean);
      }
      return fastest >= options.min_step_seconds;
    };
    bool last = false;
    for (int run_i = -options.warmup; !last && !interrupted(); ++run_i) {
      last = run_i >= 0 && last_run(run_i);
      for (std::size_t m = 0; m < p.methods.size() && !interrupted(); ++m) {
        std::unique_ptr<engine::Renderer> r =
            k == 0 ? engine::make_renderer(p.methods[m], scene, setup.state, ro) : current[m]->clone();
        engine::Counters c;
        const auto t0 = clock_type::now();
        apply(*r, s, c);
        const double secs = since(t0);
        if (run_i < 0) continue;  // warm-up
        rows[m].seconds.push_back(secs);
        rows[m].counters = c;
        if (last) current[m] = std::move(r);
      }
    }
    if (interrupted()) {  // this step is not whole: keep the finished ones only
      run.interrupted = true;
      for (std::size_t u = k; u < steps.size(); ++u) run.unfinished.push_back(steps[u].step->name);
      std::fprintf(stderr, "protocol: %s: stopping; finished %zu of %zu steps\n", interrupt_name(), k, steps.size());
      break;
    }
    struct Truth {
      std::vector<glm::vec4> image;
      const engine::SceneState* state = nullptr;
    };
    std::map<engine::Method, Truth> truths;
    for (engine::Method want : p.methods) {
      const engine::Method ref = engine::reference_method(want);
      if (truths.count(ref)) continue;
      Truth& t = truths[ref];
      const auto listed = std::find(p.methods.begin(), p.methods.end(), ref);
      if (listed != p.methods.end()) {
        const auto& r = current[static_cast<std::size_t>(listed - p.methods.begin())];
        t.image = r->image();
        t.state = &r->state();
      } else {
        auto& r = references[ref];
        if (k == 0) r = engine::make_renderer(ref, scene, setup.state, ro);
        engine::Counters c;
        apply(*r, s, c);
        t.image = r->image();
        t.state = &r->state();
      }
    }
    for (std::size_t m = 0; m < p.methods.size(); ++m) {
      MethodStep& row = rows[m];
      row.step = s.step->name;
      row.method = std::string(engine::method_name(p.methods[m]));
      std::vector<glm::vec4> img = current[m]->image();
      const Truth& t = truths.at(engine::reference_method(p.methods[m]));
      const std::vector<glm::vec4>& truth = t.image;
      const ImageError e = image_error(img, truth);
      row.rmse = e.rmse;
      row.max_abs = e.max_abs;
      row.bytes = current[m]->bytes();
      row.peak_rss = peak_rss_bytes();
      if (p.methods[m] == engine::Method::vp && p.plane.policy == engine::Policy::carry)
        row.outside_bound = count_outside_bound(scene, *t.state, img, truth, p.plane.rate * p.plane.rate);
      if (p.methods[m] == engine::Method::splat_vp && p.plane.policy == engine::Policy::carry)
        row.outside_bound = count_outside_bound_splat(scene, *t.state, ro.splat, img, truth, p.plane.rate * p.plane.rate);
      if (!options.out.empty()) {
        const std::string base = (fs::path(options.out) / (row.step + "-" + row.method)).string();
        write_image(base + ".exr", run.width, run.height, img);
        write_image(base + ".png", run.width, run.height, img);
        if (p.methods[m] == engine::Method::vp || p.methods[m] == engine::Method::splat_vp)
          write_image((fs::path(options.out) / (row.step + "-" + row.method + "-error.png")).string(), run.width,
                      run.height, error_image(img, truth, 16.0f));
      }
      std::fprintf(stderr, "protocol: [%6.1f s] step %zu/%zu %-16s %-8s median %.4f s, %llu samples, rmse %.5f\n",
                   since(t_start), k + 1, steps.size(), row.step.c_str(), row.method.c_str(), row.median(),
                   static_cast<unsigned long long>(row.counters.samples), row.rmse);
      if (options.keep_images) row.image = std::move(img);
      run.rows.push_back(std::move(row));
    }
    run.truth.push_back(truths.begin()->second.image);
  }
  return run;
}

std::string steps_csv(const ProtocolRun& run) {
  std::ostringstream o;
  o << "step,method,median_s,min_s,max_s,runs,samples,cells_written,bytes,rmse,max_abs_error,"
       "nodes_visited,skipped,continued,pixels,peak_rss,outside_bound\n";
  for (const MethodStep& r : run.rows)
    o << r.step << "," << r.method << "," << fmt(r.median()) << "," << fmt(r.min()) << "," << fmt(r.max()) << ","
      << r.seconds.size() << "," << r.counters.samples << "," << r.counters.cells_written << "," << r.bytes.total()
      << "," << fmt(r.rmse) << "," << fmt(r.max_abs) << "," << r.counters.nodes_visited << "," << r.counters.skipped
      << "," << r.counters.continued << "," << r.counters.pixels << "," << r.peak_rss << ","
      << (r.outside_bound < 0 ? std::string() : std::to_string(r.outside_bound)) << "\n";
  return o.str();
}

std::string steps_markdown(const Protocol& p, const ProtocolRun& run) {
  std::ostringstream md;
  md << "# Protocol " << fs::path(p.path).filename().string() << "\n\n"
     << "Volume: " << run.volume_name << " (" << datasets::to_string(run.dims) << "); camera " << run.camera
     << "; initial level " << run.level << "; virtual plane K = " << p.plane.rate << " ("
     << engine::layout_name(p.plane.layout) << ", " << engine::policy_name(p.plane.policy) << "); sample buffers keep "
     << (p.sb_samples == engine::Keep::all ? "every sample" : "the visible samples") << "; sample step " << p.scene.step
     << " voxel; early termination at T < " << p.scene.termination << " (vp: rays " << engine::vp_rays_name(p.vp_rays)
     << ")" << "; " << p.runs
     << " runs per step, median seconds.\n\n"
     << "| step | method | median s | min s | max s | samples | cells written | nodes visited | bytes | rmse | max error | pixels outside bound |\n"
     << "|---|---|---:|---:|---:|---:|---:|---:|---:|---:|---:|---:|\n";
  for (const MethodStep& r : run.rows)
    md << "| " << r.step << " | " << r.method << " | " << fmt(r.median()) << " | " << fmt(r.min()) << " | "
       << fmt(r.max()) << " | " << r.counters.samples << " | " << r.counters.cells_written << " | "
       << r.counters.nodes_visited << " | " << human_bytes(double(r.bytes.total())) << " | " << fmt(r.rmse) << " | "
       << fmt(r.max_abs) << " | " << (r.outside_bound < 0 ? std::string() : std::to_string(r.outside_bound)) << " |\n";
  bool header = false;
  for (const ProtocolStep& s : p.steps) {
    const MethodStep *vp = run.find(s.name, "vp"), *sb = run.find(s.name, "sb"), *sa = run.find(s.name, "sb-array");
    if (!vp || !sb) continue;
    if (!header) {
      md << "\nAcceleration of vp over the sample buffer, (t_sb - t_vp) / t_vp, as the paper's Table I:\n\n"
         << "| step | vp s | sb s | sb-array s | (sb - vp) / vp | (sb-array - vp) / vp |\n|---|---:|---:|---:|---:|---:|\n";
      header = true;
    }
    const double v = vp->median(), b = sb->median();
    md << "| " << s.name << " | " << fmt(v) << " | " << fmt(b) << " | " << (sa ? fmt(sa->median()) : "") << " | "
       << fmt(100.0 * (b - v) / v) << " % | " << (sa ? fmt(100.0 * (sa->median() - v) / v) + " %" : std::string())
       << " |\n";
  }
  return md.str();
}

}  // namespace vplane::harness
