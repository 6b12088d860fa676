// vplane protocol: runs an exploration protocol (harness/protocol.h) on
// every listed method side by side, each step timed over repeated runs from
// the same state, and writes per step and method the image, the counters
// and the error against the exact image of the same step.
#include <algorithm>
#include <chrono>
#include <cstdio>
#include <filesystem>
#include <map>
#include <sstream>

#include "datasets/atomic_file.h"
#include "datasets/error.h"
#include "datasets/phantom.h"
#include "datasets/volume_io.h"
#include "harness/commands.h"
#include "harness/image_io.h"
#include "harness/protocol.h"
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

struct Row {
  std::string step, method;
  std::vector<double> seconds;
  engine::Counters counters;
  std::size_t bytes = 0;
  std::string bytes_parts;
  double rmse = 0.0, max_abs = 0.0;
  std::size_t peak_rss = 0;
  double median() const {
    std::vector<double> s = seconds;
    std::sort(s.begin(), s.end());
    const std::size_t n = s.size();
    return n % 2 ? s[n / 2] : 0.5 * (s[n / 2 - 1] + s[n / 2]);
  }
};

void apply(engine::Renderer& r, const ResolvedStep& s, engine::Counters& c) {
  const std::string& op = s.step->op;
  if (op == "render")
    r.render(c);
  else if (op == "refine")
    r.refine(s.refinement, c);
  else
    r.edit(s.edit, c);
}

std::string fmt(double v) {
  char b[32];
  std::snprintf(b, sizeof b, "%.6g", v);
  return b;
}

}  // namespace

int cmd_protocol(Args& args) {
  args.accept({"out", "runs"});
  if (args.help()) {
    std::printf(
        "usage: vplane protocol FILE.json [--out DIR] [--runs N]\n\n"
        "Runs an exploration protocol (README, \"Protocols\") on every listed method: the\n"
        "steps apply cumulatively; each step is timed N times from the same state (median,\n"
        "min, max). Writes DIR/STEP-METHOD.exr and .png, DIR/STEP-vp-error.png (|vp - exact|\n"
        "x 16), DIR/steps.csv and DIR/steps.md. DIR defaults to the protocol's \"out\",\n"
        "relative to the protocol file.\n");
    return 0;
  }
  if (args.positional().size() != 1) throw datasets::InputError(args.command(), "expects one protocol file");
  Protocol p = load_protocol(args.positional()[0]);
  if (args.get("runs")) p.runs = static_cast<int>(args.get_int("runs", 5, 1, 1000));
  std::string out;
  if (auto o = args.get("out"))
    out = *o;
  else if (p.out)
    out = resolve(p.dir, *p.out);
  else
    throw datasets::InputError(p.path, "no output directory: give --out DIR or \"out\" in the protocol");

  const auto t_start = clock_type::now();
  // The volume: a file (relative to the protocol) or a phantom.
  std::shared_ptr<const datasets::Volume> vol;
  std::string vol_name;
  if (p.phantom) {
    datasets::PhantomOptions po;
    po.kind = *datasets::phantom_kind_from_name(*p.phantom);
    po.scale = p.phantom_scale;
    po.seed = p.phantom_seed;
    po.labels = false;
    vol = std::make_shared<const datasets::Volume>(datasets::make_phantom(po).volume);
    vol_name = "phantom " + *p.phantom + " scale " + std::to_string(p.phantom_scale) + " seed " + std::to_string(p.phantom_seed);
  } else {
    vol_name = resolve(p.dir, p.volume_file);
    vol = std::make_shared<const datasets::Volume>(datasets::read_volume(vol_name));
  }
  datasets::TransferFunction tf =
      p.tf_file ? datasets::TransferFunction::load(resolve(p.dir, *p.tf_file)) : datasets::TransferFunction::sloth_default();
  SceneSetup setup = make_scene(vol, std::move(tf), p.camera, p.steps[0].compress, p.scene, p.path);
  const engine::Scene& scene = *setup.scene;
  const std::vector<ResolvedStep> steps = resolve_steps(p, scene, setup.state);
  for (engine::Method m : p.methods) check_memory(scene, m, p.plane, p.sb_samples, p.path);
  std::error_code ec;
  fs::create_directories(out, ec);
  if (ec || !fs::is_directory(out)) throw datasets::InputError(out, "cannot create the output directory");
  const int w = scene.width(), h = scene.height();
  std::fprintf(stderr, "protocol %s: %s, %s, %zu steps x %zu methods x %d runs\n", p.path.c_str(), vol_name.c_str(),
               scene.camera().describe().c_str(), steps.size(), p.methods.size(), p.runs);

  engine::RendererOptions ro;
  ro.plane = p.plane;
  ro.sb_samples = p.sb_samples;
  std::vector<std::unique_ptr<engine::Renderer>> current(p.methods.size());
  // The truth for the errors, untimed, when exact is not among the methods.
  const bool has_exact = std::find(p.methods.begin(), p.methods.end(), engine::Method::exact) != p.methods.end();
  std::unique_ptr<engine::Renderer> reference;
  std::vector<Row> rows;
  for (std::size_t k = 0; k < steps.size(); ++k) {
    const ResolvedStep& s = steps[k];
    std::vector<Row> step_rows(p.methods.size());
    // Runs interleave the methods, so that drift of the machine hits all alike.
    for (int run = 0; run < p.runs; ++run)
      for (std::size_t m = 0; m < p.methods.size(); ++m) {
        std::unique_ptr<engine::Renderer> r =
            k == 0 ? engine::make_renderer(p.methods[m], scene, setup.state, ro) : current[m]->clone();
        engine::Counters c;
        const auto t0 = clock_type::now();
        apply(*r, s, c);
        step_rows[m].seconds.push_back(since(t0));
        step_rows[m].counters = c;
        if (run + 1 == p.runs) current[m] = std::move(r);
      }
    std::vector<glm::vec4> truth;
    if (has_exact) {
      for (std::size_t m = 0; m < p.methods.size(); ++m)
        if (p.methods[m] == engine::Method::exact) truth = current[m]->image();
    } else {
      if (k == 0) reference = engine::make_renderer(engine::Method::exact, scene, setup.state);
      engine::Counters c;
      apply(*reference, s, c);
      truth = reference->image();
    }
    for (std::size_t m = 0; m < p.methods.size(); ++m) {
      Row& row = step_rows[m];
      row.step = s.step->name;
      row.method = std::string(engine::method_name(p.methods[m]));
      const std::vector<glm::vec4> img = current[m]->image();
      const ImageError e = image_error(img, truth);
      row.rmse = e.rmse;
      row.max_abs = e.max_abs;
      const engine::Bytes b = current[m]->bytes();
      row.bytes = b.total();
      row.bytes_parts = b.describe();
      row.peak_rss = peak_rss_bytes();
      const std::string base = (fs::path(out) / (row.step + "-" + row.method)).string();
      write_image(base + ".exr", w, h, img);
      write_image(base + ".png", w, h, img);
      if (p.methods[m] == engine::Method::vp)
        write_image((fs::path(out) / (row.step + "-vp-error.png")).string(), w, h, error_image(img, truth, 16.0f));
      std::fprintf(stderr, "protocol: [%6.1f s] step %zu/%zu %-16s %-8s median %.4f s, %llu samples, rmse %.5f\n",
                   since(t_start), k + 1, steps.size(), row.step.c_str(), row.method.c_str(), row.median(),
                   static_cast<unsigned long long>(row.counters.samples), row.rmse);
      rows.push_back(row);
    }
  }

  // steps.csv and steps.md, each whole or not at all.
  datasets::write_file_atomically((fs::path(out) / "steps.csv").string(), [&](std::ostream& o) {
    o << "step,method,median_s,min_s,max_s,runs,samples,cells_written,bytes,rmse,max_abs_error,"
         "nodes_visited,skipped,continued,pixels,peak_rss\n";
    for (const Row& r : rows) {
      const auto [lo, hi] = std::minmax_element(r.seconds.begin(), r.seconds.end());
      o << r.step << "," << r.method << "," << fmt(r.median()) << "," << fmt(*lo) << "," << fmt(*hi) << ","
        << r.seconds.size() << "," << r.counters.samples << "," << r.counters.cells_written << "," << r.bytes << ","
        << fmt(r.rmse) << "," << fmt(r.max_abs) << "," << r.counters.nodes_visited << "," << r.counters.skipped << ","
        << r.counters.continued << "," << r.counters.pixels << "," << r.peak_rss << "\n";
    }
  });
  std::ostringstream md;
  md << "# Protocol " << fs::path(p.path).filename().string() << "\n\n"
     << "Volume: " << vol_name << " (" << datasets::to_string(vol->dims()) << "); camera " << scene.camera().describe()
     << "; initial level " << scene.level(setup.state.base).name << "; virtual plane K = " << p.plane.rate << " ("
     << engine::layout_name(p.plane.layout) << ", " << engine::policy_name(p.plane.policy) << "); sample buffers keep "
     << (p.sb_samples == engine::Keep::all ? "every sample" : "the visible samples") << "; sample step "
     << p.scene.step << " voxel; early termination at T < " << p.scene.termination << "; " << p.runs
     << " runs per step, median seconds.\n\n"
     << "| step | method | median s | min s | max s | samples | cells written | nodes visited | bytes | rmse | max error |\n"
     << "|---|---|---:|---:|---:|---:|---:|---:|---:|---:|---:|\n";
  for (const Row& r : rows) {
    const auto [lo, hi] = std::minmax_element(r.seconds.begin(), r.seconds.end());
    md << "| " << r.step << " | " << r.method << " | " << fmt(r.median()) << " | " << fmt(*lo) << " | " << fmt(*hi)
       << " | " << r.counters.samples << " | " << r.counters.cells_written << " | " << r.counters.nodes_visited << " | "
       << human_bytes(double(r.bytes)) << " | " << fmt(r.rmse) << " | " << fmt(r.max_abs) << " |\n";
  }
  // The paper's acceleration, (SB - VP) / VP, where both ran.
  std::map<std::string, std::map<std::string, double>> med;
  for (const Row& r : rows) med[r.step][r.method] = r.median();
  bool header = false;
  for (const ProtocolStep& s : p.steps) {
    auto& m = med[s.name];
    if (!m.count("vp") || !m.count("sb")) continue;
    if (!header) {
      md << "\nAcceleration of vp over the sample buffer, (t_sb - t_vp) / t_vp, as the paper's Table I:\n\n"
         << "| step | vp s | sb s | sb-array s | (sb - vp) / vp | (sb-array - vp) / vp |\n|---|---:|---:|---:|---:|---:|\n";
      header = true;
    }
    const double vp = m["vp"], sb = m["sb"];
    md << "| " << s.name << " | " << fmt(vp) << " | " << fmt(sb) << " | " << (m.count("sb-array") ? fmt(m["sb-array"]) : "") << " | "
       << fmt(100.0 * (sb - vp) / vp) << " % | "
       << (m.count("sb-array") ? fmt(100.0 * (m["sb-array"] - vp) / vp) + " %" : std::string()) << " |\n";
  }
  datasets::write_file_atomically((fs::path(out) / "steps.md").string(), [&](std::ostream& o) { o << md.str(); });
  std::printf("%s", md.str().c_str());
  std::printf("wrote %s/steps.csv, steps.md and %zu images (%.1f s)\n", out.c_str(), rows.size() * 2, since(t_start));
  return 0;
}

}  // namespace vplane::harness
