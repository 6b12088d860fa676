// vplane error-time: error against run time for every renderer over sweeps
// of K, sample step, starting level and rounding policy, on the sloth and
// the stress phantoms, against a high-accuracy reference; Pareto fronts, and
// cost and error models fitted with Ceres (harness/fit.h).
#include <algorithm>
#include <chrono>
#include <cmath>
#include <cstdio>
#include <filesystem>
#include <sstream>

#include <nlohmann/json.hpp>

#include "datasets/atomic_file.h"
#include "datasets/error.h"
#include "datasets/phantom.h"
#include "datasets/transfer_function.h"
#include "engine/renderer.h"
#include "harness/commands.h"
#include "harness/fit.h"
#include "harness/image_io.h"
#include "harness/interrupt.h"
#include "harness/run_info.h"

namespace vplane::harness {

namespace {

namespace fs = std::filesystem;
using clock_type = std::chrono::steady_clock;

struct Row {
  std::string phantom, method, level, policy;
  int rate = 0, factor = 1;
  double step = 1.0, h = 1.0, seconds = 0.0, rmse = 0.0, psnr = 0.0, max_abs = 0.0;
  std::uint64_t samples = 0;
  std::size_t bytes = 0;
  bool pareto = false;
};

std::string fmt(double v) { return format_number(v); }

// Renders `runs` times from scratch; the median seconds, the counters and
// the image of the last run.
Row measure(engine::Method m, const engine::Scene& scene, const engine::SceneState& st, const engine::RendererOptions& ro,
            int runs, std::vector<glm::vec4>& image) {
  Row r;
  std::vector<double> t;
  for (int i = 0; i < runs; ++i) {
    auto rend = engine::make_renderer(m, scene, st, ro);
    engine::Counters c;
    const auto t0 = clock_type::now();
    rend->render(c);
    t.push_back(std::chrono::duration<double>(clock_type::now() - t0).count());
    if (i + 1 == runs) {
      image = rend->image();
      r.samples = c.samples;
      r.bytes = rend->bytes().total();
    }
  }
  r.seconds = median(t);
  r.method = std::string(engine::method_name(m));
  return r;
}

void mark_pareto(std::vector<Row>& rows, std::size_t from) {
  for (std::size_t i = from; i < rows.size(); ++i) {
    bool dominated = false;
    for (std::size_t j = from; j < rows.size() && !dominated; ++j)
      dominated = j != i && rows[j].method == rows[i].method && rows[j].seconds <= rows[i].seconds &&
                  rows[j].rmse <= rows[i].rmse && (rows[j].seconds < rows[i].seconds || rows[j].rmse < rows[i].rmse);
    rows[i].pareto = !dominated;
  }
}

std::vector<int> parse_list(const std::string& text, const std::string& what, int lo, int hi) {
  std::vector<int> out;
  std::istringstream in(text);
  for (std::string item; std::getline(in, item, ',');) {
    char* end = nullptr;
    const long v = std::strtol(item.c_str(), &end, 10);
    if (item.empty() || *end != '\0' || v < lo || v > hi)
      throw datasets::InputError("vplane error-time", what + " must be a comma-separated list of integers in [" +
                                                          std::to_string(lo) + ", " + std::to_string(hi) + "], not '" + text + "'");
    out.push_back(static_cast<int>(v));
  }
  if (out.empty()) throw datasets::InputError("vplane error-time", what + " is empty");
  return out;
}

}  // namespace

int cmd_error_time(Args& args) {
  args.accept({"out", "runs", "phantoms", "rates"});
  if (args.help()) {
    std::printf(
        "usage: vplane error-time [--out DIR] [--runs N] [--phantoms LIST] [--rates LIST]\n\n"
        "Error against run time: each phantom (default sloth,fog,slabs,alternating,opaque-block,\n"
        "thin-sheet) rendered along z by exact, sb, sb-array and vp at sample steps 0.5, 1, 2 and\n"
        "from the full and the z/2 level; vp also over K (default 2,4,8,16,32) and both rounding\n"
        "policies. Each render the median of N runs (default 3); rmse, psnr and max error against\n"
        "the exact image at step 0.25 with early termination at 1e-6. Marks each method's Pareto\n"
        "front, fits (Ceres, Huber loss) seconds = a + b K^2 + c samples and rmse = d K^-p + e h^q\n"
        "(h = step x level factor) for vp, rmse = e h^q for exact, and writes DIR/error_time.csv,\n"
        "DIR/error_time.md and DIR/error_time_model.json (what render --target-rmse reads).\n");
    return 0;
  }
  const int runs = static_cast<int>(args.get_int("runs", 3, 1, 100));
  std::vector<std::string> phantoms;
  {
    std::istringstream in(args.get_or("phantoms", "sloth,fog,slabs,alternating,opaque-block,thin-sheet"));
    for (std::string p; std::getline(in, p, ',');) {
      if (!datasets::phantom_kind_from_name(p)) throw datasets::InputError(args.command(), "unknown phantom '" + p + "'");
      phantoms.push_back(p);
    }
    if (phantoms.empty()) throw datasets::InputError(args.command(), "--phantoms is empty");
  }
  const std::vector<int> rates = parse_list(args.get_or("rates", "2,4,8,16,32"), "--rates", 2, 64);
  const std::string out = results_dir(args.get_or("out", ""));
  datasets::check_output_directory((fs::path(out) / "error_time.csv").string());
  const auto tf = datasets::TransferFunction::sloth_default();
  const double steps[] = {0.5, 1.0, 2.0};
  std::vector<Row> rows;
  nlohmann::json model;
  std::ostringstream fits;
  const auto t_start = clock_type::now();
  for (const std::string& name : phantoms) {
    datasets::PhantomOptions po;
    po.kind = *datasets::phantom_kind_from_name(name);
    po.labels = false;
    auto full = std::make_shared<const datasets::Volume>(datasets::make_phantom(po).volume);
    auto coarse = std::make_shared<const datasets::Volume>(datasets::compress_pairs(*full, 2));
    const engine::Camera cam = engine::Camera::ortho_z(full->dims(), full->spacing());
    // The reference: exact, a quarter-voxel step, (almost) no early termination.
    engine::SceneOptions ref_opt;
    ref_opt.step = 0.25;
    ref_opt.termination = 1e-6;
    const engine::Scene ref_scene(cam, {{full, 1, "full"}}, tf, ref_opt);
    std::vector<glm::vec4> ref;
    measure(engine::Method::exact, ref_scene, {}, {}, 1, ref);
    const std::size_t first = rows.size();
    for (double step : steps) {
      engine::SceneOptions so;
      so.step = step;
      const engine::Scene scene(cam, {{full, 1, "full"}, {coarse, 2, "z/2"}}, tf, so);
      for (int level : {0, 1}) {
        engine::SceneState st;
        st.base = level;
        std::vector<std::tuple<engine::Method, int, engine::Policy>> configs = {
            {engine::Method::exact, 0, engine::Policy::carry},
            {engine::Method::sb, 0, engine::Policy::carry},
            {engine::Method::sb_array, 0, engine::Policy::carry}};
        for (int k : rates)
          for (auto pol : {engine::Policy::carry, engine::Policy::paper}) configs.emplace_back(engine::Method::vp, k, pol);
        for (const auto& [m, k, pol] : configs) {
          if (interrupted()) break;
          engine::RendererOptions ro;
          if (k > 0) ro.plane.rate = k;
          ro.plane.policy = pol;
          std::vector<glm::vec4> img;
          Row r = measure(m, scene, st, ro, runs, img);
          const ImageError e = image_error(img, ref);
          r.phantom = name;
          r.rate = k;
          r.step = step;
          r.factor = scene.factor(level);
          r.h = step * r.factor;
          r.level = scene.level(level).name;
          r.policy = k > 0 ? std::string(engine::policy_name(pol)) : "";
          r.rmse = e.rmse;
          r.max_abs = e.max_abs;
          r.psnr = e.rmse > 0.0 ? 20.0 * std::log10(1.0 / e.rmse) : INFINITY;
          rows.push_back(r);
        }
      }
      std::fprintf(stderr, "error-time: [%6.1f s] %s step %g done\n",
                   std::chrono::duration<double>(clock_type::now() - t_start).count(), name.c_str(), step);
    }
    mark_pareto(rows, first);
    // Fits for this phantom.
    std::vector<double> k, h, e, s, t, he, ee;
    for (std::size_t i = first; i < rows.size(); ++i) {
      const Row& r = rows[i];
      if (r.method == "vp" && r.policy == "carry") {
        k.push_back(r.rate);
        h.push_back(r.h);
        e.push_back(r.rmse);
        s.push_back(double(r.samples));
        t.push_back(r.seconds);
      }
      if (r.method == "exact") {
        he.push_back(r.h);
        ee.push_back(r.rmse);
      }
    }
    const Fit ft = fit_time(k, s, t), fe = fit_error(k, h, e), fx = fit_error({}, he, ee);
    fits << "| " << name << " | vp seconds = a + b K^2 + c samples | " << ft.describe() << " |\n"
         << "| " << name << " | vp rmse = d K^-p + e h^q | " << fe.describe() << " |\n"
         << "| " << name << " | exact rmse = e h^q | " << fx.describe() << " |\n";
    nlohmann::json pm;
    pm["dims"] = {full->dims().x, full->dims().y, full->dims().z};
    pm["time"] = {{"a", ft.value.size() == 3 ? ft.value[0] : NAN}, {"b", ft.value.size() == 3 ? ft.value[1] : NAN},
                  {"c", ft.value.size() == 3 ? ft.value[2] : NAN}};
    pm["error"] = {{"d", fe.value.size() == 4 ? fe.value[0] : NAN}, {"p", fe.value.size() == 4 ? fe.value[1] : NAN},
                   {"e", fe.value.size() == 4 ? fe.value[2] : NAN}, {"q", fe.value.size() == 4 ? fe.value[3] : NAN}};
    // Samples scale as 1 / h: keep samples x h at h = 1 for predictions.
    double sh = 0.0;
    int n = 0;
    for (std::size_t i = 0; i < s.size(); ++i) {
      sh += s[i] * h[i];
      ++n;
    }
    pm["samples_times_h"] = n ? sh / n : 0.0;
    model[name] = pm;
  }
  const RunInfo info = run_info();
  std::ostringstream csv;
  csv << info.csv_comment()
      << "phantom,method,rate,policy,step,level,factor,h,seconds,runs,samples,bytes,rmse,psnr,max_abs_error,pareto\n";
  for (const Row& r : rows)
    csv << r.phantom << "," << r.method << "," << r.rate << "," << r.policy << "," << r.step << "," << r.level << ","
        << r.factor << "," << r.h << "," << fmt(r.seconds) << "," << runs << "," << r.samples << "," << r.bytes << ","
        << fmt(r.rmse) << "," << fmt(r.psnr) << "," << fmt(r.max_abs) << "," << (r.pareto ? 1 : 0) << "\n";
  std::ostringstream md;
  md << "# Error against run time\n\n"
     << "Each phantom rendered along z (ortho-z) by every method at sample steps 0.5, 1, 2 voxels, from the full "
        "data and from the data averaged in pairs along z (h = step x level factor), vp over K and both rounding "
        "policies; seconds are the median of "
     << runs
     << " renders from scratch; errors against the exact image at step 0.25 with early termination at 1e-6. "
        "Made by `harness/run error-time`; `harness/plots.py error-time` draws `error_time.png`.\n\n"
     << "## Fitted models (Ceres, Huber loss; value ± one standard deviation)\n\n| phantom | model | parameters |\n|---|---|---|\n"
     << fits.str() << "\n## Pareto fronts (no other configuration of the same method is both faster and more accurate)\n\n"
     << "| phantom | method | K | policy | step | level | seconds | rmse |\n|---|---|---:|---|---:|---|---:|---:|\n";
  for (const Row& r : rows)
    if (r.pareto)
      md << "| " << r.phantom << " | " << r.method << " | " << (r.rate ? std::to_string(r.rate) : "") << " | "
         << r.policy << " | " << r.step << " | " << r.level << " | " << fmt(r.seconds) << " | " << fmt(r.rmse) << " |\n";
  md << "\n" << info.markdown_line();
  model["reference"] = {{"step", 0.25}, {"termination", 1e-6}};
  for (const auto& [k, v] : info.fields()) model["run"][k] = v;
  datasets::write_file_atomically((fs::path(out) / "error_time.csv").string(), [&](std::ostream& o) { o << csv.str(); });
  datasets::write_file_atomically((fs::path(out) / "error_time.md").string(), [&](std::ostream& o) { o << md.str(); });
  datasets::write_file_atomically((fs::path(out) / "error_time_model.json").string(),
                                  [&](std::ostream& o) { o << model.dump(2) << "\n"; });
  std::printf("%s", md.str().c_str());
  if (interrupted()) {
    std::fprintf(stderr, "vplane: error-time: interrupted by %s; the configurations measured before it are in %s\n",
                 interrupt_name(), out.c_str());
    return 130;
  }
  return 0;
}

}  // namespace vplane::harness
