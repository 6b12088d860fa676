// vplane progressive: a coarse image at once from the level-of-detail
// pyramid, then passes that refine it pixel by pixel towards level 0
// (engine/progressive.h), for one or more methods side by side, with an
// anytime log of work time, samples and error against the exact level-0
// image.
#include <malloc.h>

#include <algorithm>
#include <chrono>
#include <cmath>
#include <cstdio>
#include <filesystem>
#include <map>
#include <sstream>

#include "datasets/atomic_file.h"
#include "datasets/error.h"
#include "datasets/phantom.h"
#include "datasets/transfer_function.h"
#include "datasets/volume_io.h"
#include "engine/progressive.h"
#include "harness/commands.h"
#include "harness/image_io.h"
#include "harness/interrupt.h"
#include "harness/options.h"
#include "harness/progressive_study.h"
#include "harness/run_info.h"
#include "harness/scene_setup.h"
#include "octree/pyramid.h"

namespace vplane::harness {

namespace {

namespace fs = std::filesystem;

// A method as a progressive run takes it; exact also in one go ("exact-l0":
// level 0 from the start, with no coarse image: the time a user waits for
// the final image).
struct Variant {
  engine::Method method;
  bool one_go = false;
  std::string name;
};

std::vector<Variant> parse_methods(const std::string& text, const std::string& where) {
  std::vector<Variant> out;
  std::stringstream ss(text);
  std::string item;
  while (std::getline(ss, item, ',')) {
    Variant v;
    if (item == "exact-l0") {
      v = {engine::Method::exact, true, item};
    } else {
      const auto m = engine::method_from_name(item);
      if (!m || engine::is_splat(*m))
        throw datasets::InputError(
            where, "--method takes vp, sb, sb-array, exact or exact-l0 (comma-separated), got '" + item + "'");
      v = {*m, false, std::string(engine::method_name(*m))};
    }
    if (std::any_of(out.begin(), out.end(), [&](const Variant& o) { return o.name == v.name; }))
      throw datasets::InputError(where, "--method lists '" + item + "' twice");
    out.push_back(v);
  }
  if (out.empty()) throw datasets::InputError(where, "--method is empty");
  return out;
}

engine::Region parse_roi(const std::string& text, int w, int h, const std::string& where) {
  int v[4];
  char tail = 0;
  if (std::sscanf(text.c_str(), "%d,%d,%d,%d%c", &v[0], &v[1], &v[2], &v[3], &tail) != 4)
    throw datasets::InputError(where, "--roi expects x0,y0,x1,y1 (pixels, x1 and y1 excluded), got '" + text + "'");
  if (v[0] < 0 || v[1] < 0 || v[2] > w || v[3] > h || v[0] >= v[2] || v[1] >= v[3])
    throw datasets::InputError(where, "--roi " + text + " is not a non-empty rectangle inside the " +
                                          std::to_string(w) + "x" + std::to_string(h) + " image");
  return {v[0], v[1], v[2], v[3], nullptr};
}

struct Run {
  std::string method;  // Variant::name
  int run;
  engine::ProgressiveResult result;
  engine::Bytes bytes;
  std::vector<double> roi_rmse;  // per point, with a region of interest
};

// rmse over RGBA of the pixels of a region.
double region_rmse(const std::vector<glm::vec4>& a, const std::vector<glm::vec4>& b, const engine::Region& g, int w) {
  double s = 0.0;
  std::size_t n = 0;
  for (int y = g.y0; y < g.y1; ++y)
    for (int x = g.x0; x < g.x1; ++x) {
      const std::size_t i = static_cast<std::size_t>(y) * w + x;
      for (int c = 0; c < 4; ++c) s += double(a[i][c] - b[i][c]) * double(a[i][c] - b[i][c]);
      n += 4;
    }
  return n ? std::sqrt(s / double(n)) : 0.0;
}

// First elapsed time at which a series is at or below `e`; NaN if never.
double time_to(const engine::ProgressiveResult& r, const std::vector<double>& series, double e) {
  for (std::size_t i = 0; i < r.log.size() && i < series.size(); ++i)
    if (series[i] <= e) return r.log[i].elapsed_s;
  return std::numeric_limits<double>::quiet_NaN();
}

// The first point of the log at or below `e`; null if none.
const engine::AnytimePoint* first_at(const engine::ProgressiveResult& r, double e) {
  for (const auto& p : r.log)
    if (p.rmse <= e) return &p;
  return nullptr;
}

// Its elapsed time and the volume samples taken by then; NaN if never.
double time_to(const engine::ProgressiveResult& r, double e) {
  const auto* p = first_at(r, e);
  return p ? p->elapsed_s : std::numeric_limits<double>::quiet_NaN();
}
double samples_to(const engine::ProgressiveResult& r, double e) {
  const auto* p = first_at(r, e);
  return p ? double(p->samples) : std::numeric_limits<double>::quiet_NaN();
}

std::string fmt(double v, int digits = 4) { return std::isfinite(v) ? format_number(v, digits) : std::string("never"); }

}  // namespace

int cmd_progressive(Args& args) {
  std::vector<std::string> valued{"volume", "tf",      "grid",    "phantom", "scale",      "method", "out",
                                  "levels", "budget-s", "target-rmse", "roi", "batches", "repeat", "sb-samples", "schedule",
                                  "segment-order"};
  for (const auto& o : scene_option_names()) valued.push_back(o);
  for (const auto& o : plane_option_names()) valued.push_back(o);
  args.accept(valued, {"no-shading", "no-images", "same-leaves", "study"});
  if (args.help()) {
    std::printf(
        "usage: vplane progressive [--volume] FILE | --phantom KIND [--scale S]  --out DIR\n"
        "                          [--method vp|sb|sb-array|exact|exact-l0[,...]] [--tf TF.json]\n"
        "                          [--grid NAME]\n"
        "                          [--levels L] [--budget-s T] [--target-rmse E] [--roi x0,y0,x1,y1]\n"
        "                          [--batches N] [--schedule segments|pixels] [--segment-order estimate|bound]\n"
        "                          [--same-leaves] [--repeat R] [--study]\n"
        "                          [--no-images] [camera, sampling and plane options\n"
        "                          as for vplane render]\n\n"
        "A coarse image from level L of the pyramid (default 3: samples 2^L steps apart, opacity\n"
        "corrected, each level's octree leaves as wide in the volume as level 0's unless\n"
        "--same-leaves), then refinement until level 0, the time budget T (work time, s) or the error\n"
        "target E (rmse against the exact level-0 image). exact re-renders each level from scratch;\n"
        "exact-l0 renders level 0 at once, no coarse image (the time a user waits for the final one).\n"
        "--schedule segments (default): vp and sb take each ray's front to level 0 where the error\n"
        "bound says the image needs it (octree value ranges through the transfer function and the\n"
        "transmittance left behind the front), in rounds of a falling threshold, leaving coarse\n"
        "what the bound proves homogeneous; the rounds log the rmse bound with each point.\n"
        "--segment-order estimate (default): first refine single coarse segments out of order by\n"
        "their estimated error per fine sample (the expected composite of their fine samples from\n"
        "the volume's cell means against the stored coarse sample), largest first (the points of\n"
        "this phase log no bound), then the rounds; bound: the rounds alone. --schedule pixels:\n"
        "passes that take every pixel one level finer, the region of interest first, then by an\n"
        "error estimate (octree value range times the share of the pixel each sample holds). vp refines\n"
        "through the virtual plane's refinement operator, sb and sb-array by inserting nodes.\n"
        "Batches of 1/N of the covered pixels (default 16). Several\n"
        "methods run interleaved, R times each (default 1; with more, one warm-up run each first).\n"
        "Writes DIR/anytime.csv (method, run, elapsed_s, samples, rmse, ..., bound),\n"
        "DIR/anytime.md (median time to each error level, bytes by structure), DIR/reference.png and\n"
        "each pass's image of the first run, DIR/<method>_L<level>.png, unless --no-images.\n"
        "--study: no schedule; how few fine samples reach the error target (default 0.01) with\n"
        "every segment's error known (best fronts, best whole pixels, single segments) against\n"
        "the rules the schedules follow: DIR/study.csv and DIR/study.md.\n");
    return 0;
  }
  // The volume: a file or a phantom.
  const std::string expects = "expects one volume: a file (--volume FILE) or --phantom KIND";
  const std::string file = volume_argument(args, expects);
  const bool phantom = args.get("phantom").has_value();
  if (file.empty() == !phantom) throw datasets::InputError(args.command(), expects);
  if (args.get("scale") && !phantom) throw datasets::InputError(args.command(), "--scale goes with --phantom");
  const std::string out = args.require("out");
  const std::vector<Variant> methods = parse_methods(args.get_or("method", "vp"), args.command());
  const int top = static_cast<int>(args.get_int("levels", 3, 0, 8));
  const double budget = args.get_double("budget-s", std::numeric_limits<double>::infinity(), 1e-6, 1e9);
  const double target = args.get_double("target-rmse", 0.0, 1e-9, 1.0);
  const int batches = static_cast<int>(args.get_int("batches", 16, 1, 4096));
  const std::string schedule = args.get_or("schedule", "segments");
  const bool coarse_leaves = !args.flag("same-leaves");
  const std::string order = args.get_or("segment-order", "estimate");
  if (order != "estimate" && order != "bound")
    throw datasets::InputError(args.command(), "--segment-order must be estimate or bound, not '" + order + "'");
  if (schedule != "pixels" && schedule != "segments")
    throw datasets::InputError(args.command(), "--schedule must be pixels or segments, not '" + schedule + "'");
  const int repeat = static_cast<int>(args.get_int("repeat", 1, 1, 100));
  const int scale = static_cast<int>(args.get_int("scale", 1, 1, 8));
  engine::PlaneConfig pc = plane_config_from(args);
  const CameraSpec cam = camera_from(args);
  engine::SceneOptions so = scene_options_from(args);
  const engine::Keep keep = parse_keep(args.get_or("sb-samples", "all"), args.command() + " --sb-samples");
  const bool images = !args.flag("no-images");
  // The output directory: created if absent, once every input has been
  // read; its parent must exist.
  {
    const fs::path d(out);
    std::error_code ec;
    if (fs::exists(d, ec) && !fs::is_directory(d, ec))
      throw datasets::InputError(out, "--out must be a directory, and this is a file");
    const fs::path parent = d.has_parent_path() ? d.parent_path() : fs::path(".");
    if (!fs::exists(d, ec) && !fs::is_directory(parent, ec))
      throw datasets::InputError(out, "cannot create the output directory: " + parent.string() + " does not exist");
  }
  std::shared_ptr<const datasets::Volume> vol;
  std::string where = file;
  if (phantom) {
    const auto kind = datasets::phantom_kind_from_name(*args.get("phantom"));
    if (!kind) throw datasets::InputError(args.command(), "--phantom: unknown kind '" + *args.get("phantom") + "'");
    datasets::PhantomOptions po;
    po.kind = *kind;
    po.scale = scale;
    po.labels = false;
    std::fprintf(stderr, "progressive: making the %s phantom at scale %d\n", args.get("phantom")->c_str(), scale);
    vol = std::make_shared<const datasets::Volume>(datasets::make_phantom(po).volume);
    where = "phantom " + *args.get("phantom");
  } else {
    vol = std::make_shared<const datasets::Volume>(datasets::read_volume(file, {}, args.get_or("grid", "density")));
  }
  datasets::TransferFunction tf =
      args.get("tf") ? datasets::TransferFunction::load(*args.get("tf")) : datasets::TransferFunction::sloth_default();

  // Levels 0..top of the pyramid, each with its octree (the scene builds
  // them); only the levels the schedule reads.
  const octree::Pyramid pyramid(vol, top);
  const engine::Camera camera = make_camera(cam, *vol, where);
  std::vector<engine::LevelSpec> levels;
  // Each level's octree leaves as wide as level 0's in the volume (2 of its
  // voxels at least), so that the first image skips empty space as finely.
  for (int l = 0; l <= top; ++l)
    levels.push_back({pyramid.level(l), 1 << l, std::string("L").append(std::to_string(l)),
                      coarse_leaves ? std::max(2, so.brick >> l) : 0});
  const auto tb = std::chrono::steady_clock::now();
  engine::Scene scene(camera, std::move(levels), std::move(tf), so);
  const double tree_s = std::chrono::duration<double>(std::chrono::steady_clock::now() - tb).count();
  std::size_t tree_bytes = 0;
  for (int l = 0; l <= top; ++l)
    if (scene.tree(l)) tree_bytes += scene.tree(l)->bytes();
  for (const Variant& v : methods) check_memory(scene, v.method, pc, keep, where);
  const int w = scene.width(), h = scene.height();
  std::optional<engine::Region> roi;
  if (auto r = args.get("roi")) roi = parse_roi(*r, w, h, args.command());

  {
    std::error_code ec;
    if (!fs::exists(out, ec)) fs::create_directory(out, ec);
    if (ec) throw datasets::InputError(out, "cannot create the output directory: " + ec.message());
  }
  // The truth: exact at level 0 (not timed).
  engine::SceneState s0;
  auto ref = engine::make_renderer(engine::Method::exact, scene, s0);
  engine::Counters rc;
  ref->render(rc);
  const std::vector<glm::vec4> truth = ref->image();
  if (images) write_image((fs::path(out) / "reference.png").string(), w, h, truth);

  if (args.flag("study")) {
    write_progressive_study(scene, top, truth, target > 0.0 ? target : 0.01, out, run_info());
    std::printf("wrote %s and study.md\n", (fs::path(out) / "study.csv").string().c_str());
    return 0;
  }
  engine::RendererOptions ro;
  ro.plane = pc;
  ro.sb_samples = keep;
  engine::ProgressiveOptions popt;
  popt.budget_s = budget;
  popt.target_rmse = target;
  popt.roi = roi;
  popt.batches = batches;
  popt.schedule = schedule == "segments" ? engine::Schedule::segments : engine::Schedule::pixels;
  popt.estimate_first = order == "estimate";
  install_interrupt_handlers();
  // Freed memory stays with the process, so that no method pays the page
  // faults of memory another method just gave back; with several runs, one
  // warm-up run of each method first (not recorded).
  mallopt(M_TRIM_THRESHOLD, 1 << 30);
  mallopt(M_MMAP_THRESHOLD, 1 << 30);
  if (repeat > 1)
    for (const Variant& v : methods) {
      if (interrupted()) break;
      engine::SceneState st;
      st.base = v.one_go ? 0 : top;
      auto r = engine::make_renderer(v.method, scene, st, ro);
      engine::ProgressiveHooks hooks;
      hooks.stop = [] { return interrupted(); };
      std::fprintf(stderr, "progressive: warm-up %s\n", v.name.c_str());
      engine::run_progressive(*r, popt, hooks);
    }
  std::vector<Run> runs;
  bool stopped = false;
  for (int k = 0; k < repeat && !stopped; ++k)
    for (const Variant& v : methods) {
      if (interrupted()) {
        stopped = true;
        break;
      }
      engine::SceneState st;
      st.base = v.one_go ? 0 : top;
      auto r = engine::make_renderer(v.method, scene, st, ro);
      engine::ProgressiveHooks hooks;
      std::vector<double> roi_err;
      hooks.error = [&](const engine::Renderer& rr) {
        const std::vector<glm::vec4> img = rr.image();
        if (roi) roi_err.push_back(region_rmse(img, truth, *roi, w));
        return image_error(img, truth).rmse;
      };
      hooks.stop = [] { return interrupted(); };
      if (images && k == 0 && !v.one_go)  // exact-l0 would write reference.png again
        hooks.pass_done = [&](const engine::Renderer& rr, int level) {
          std::string name = v.name;
          name.append("_L").append(std::to_string(level)).append(".png");
          write_image((fs::path(out) / name).string(), w, h, rr.image());
        };
      engine::ProgressiveResult res = engine::run_progressive(*r, popt, hooks);
      std::fprintf(stderr, "progressive: run %d/%d %s: level %d in %.3f s (%s; ordering %.3f s), rmse %.5f, %zu points\n", k + 1, repeat,
                   v.name.c_str(), res.level, res.log.back().elapsed_s,
                   res.stopped_by.c_str(), res.estimate_s, res.log.back().rmse, res.log.size());
      runs.push_back({v.name, k, std::move(res), r->bytes(), std::move(roi_err)});
      if (runs.back().result.stopped_by == "interrupted") stopped = true;
      if (stopped) break;
    }

  // anytime.csv: every point of every run.
  const RunInfo info = run_info();
  std::ostringstream csv;
  csv << info.csv_comment();
  csv << "# " << where << ", " << datasets::to_string(vol->dims()) << ", " << camera.describe() << ", levels 0.." << top
      << ", step " << so.step << ", termination " << so.termination << ", K " << pc.rate << "\n";
  if (stopped) csv << "# interrupted by " << interrupt_name() << "; runs not listed were not run\n";
  if (roi) csv << "# roi_rmse: rmse over the region of interest " << roi->x0 << "," << roi->y0 << "," << roi->x1 << "," << roi->y1 << "\n";
  csv << "method,run,point,elapsed_s,samples,rmse,level,refined_pixels,pass_end,roi_rmse,bound\n";
  for (const Run& r : runs)
    for (std::size_t i = 0; i < r.result.log.size(); ++i) {
      const auto& p = r.result.log[i];
      csv << r.method << "," << r.run << "," << i << "," << format_number(p.elapsed_s, 6) << ","
          << p.samples << "," << format_number(p.rmse, 6) << "," << p.level << "," << p.refined << ","
          << (p.pass_end ? 1 : 0) << "," << (i < r.roi_rmse.size() ? format_number(r.roi_rmse[i], 6) : std::string()) << ","
          << (std::isfinite(p.bound) ? format_number(p.bound, 6) : std::string()) << "\n";
    }
  datasets::write_file_atomically((fs::path(out) / "anytime.csv").string(), [&](std::ostream& o) { o << csv.str(); });

  // anytime.md: median time to each error level, per method, and ratios.
  double coarse = 0.0;
  for (const Run& r : runs) coarse = std::max(coarse, r.result.log.front().rmse);
  std::vector<double> levels_e;
  for (double f : {0.5, 0.25, 0.125, 0.0625, 0.03125}) levels_e.push_back(coarse * f);
  std::map<std::string, std::vector<const Run*>> by;
  for (const Run& r : runs) by[r.method].push_back(&r);
  std::ostringstream md;
  md << "# Progressive rendering: " << where << "\n\n" << info.markdown_line() << "\n\n";
  md << "Volume " << datasets::to_string(vol->dims()) << ", camera " << camera.describe() << ", first image from level "
     << top << " (samples " << (1 << top) << " steps apart), step " << so.step << ", termination " << so.termination
     << ", vp K = " << pc.rate << ", " << batches << " batches a pass" << (roi ? ", with a region of interest" : "")
     << ", schedule " << schedule << (schedule == "segments" ? " (" + order + " order)" : std::string())
     << "; " << repeat << " run(s) per method, interleaved; times are medians of work time (error measurement and "
     << "image writing excluded). Error: rmse over RGBA against the exact level-0 image.\n\n";
  md << "| method | first image (s) | its rmse | ";
  for (double e : levels_e) md << "rmse <= " << format_number(e, 3) << " | ";
  md << "level 0 (s) | final rmse | stopped by |\n|---|---|---|";
  for (std::size_t i = 0; i < levels_e.size(); ++i) md << "---|";
  md << "---|---|---|\n";
  for (const Variant& v : methods) {
    if (!by.count(v.name)) continue;
    const auto& rs = by[v.name];
    std::vector<double> first, first_e, full, fin;
    for (const Run* r : rs) {
      first.push_back(r->result.log.front().elapsed_s);
      first_e.push_back(r->result.log.front().rmse);
      fin.push_back(r->result.log.back().rmse);
      if (r->result.stopped_by == "level 0" || r->result.level == 0) full.push_back(r->result.log.back().elapsed_s);
    }
    md << "| " << v.name << " | " << fmt(median(first)) << " | " << fmt(median(first_e)) << " | ";
    for (double e : levels_e) {
      std::vector<double> t;
      for (const Run* r : rs) t.push_back(time_to(r->result, e));
      const bool all = std::all_of(t.begin(), t.end(), [](double x) { return std::isfinite(x); });
      md << (all ? fmt(median(t)) : std::string("never")) << " | ";
    }
    md << (full.size() == rs.size() ? fmt(median(full)) : std::string("not reached")) << " | " << fmt(median(fin))
       << " | " << rs.front()->result.stopped_by << " |\n";
  }
  // Samples against one level-0 render (the reference's, untimed).
  md << "\nVolume samples taken until the rmse is at or below 0.01 (median), against one exact level-0 render of "
     << rc.samples << " samples:\n\n| method | samples to rmse <= 0.01 | over one level-0 render |\n|---|---|---|\n";
  for (const Variant& v : methods) {
    if (!by.count(v.name)) continue;
    std::vector<double> s;
    for (const Run* r : by[v.name]) s.push_back(samples_to(r->result, 0.01));
    const bool all = std::all_of(s.begin(), s.end(), [](double x) { return std::isfinite(x); });
    md << "| " << v.name << " | " << (all ? format_number(median(s), 7) : std::string("never")) << " | "
       << (all ? fmt(median(s) / double(rc.samples), 3) : std::string("")) << " |\n";
  }
  if (by.count("vp") && by.size() > 1) {
    md << "\nRatios of median time to each error level, other method over vp (above 1: vp is sooner):\n\n| method | ";
    for (double e : levels_e) md << "rmse <= " << format_number(e, 3) << " | ";
    md << "level 0 |\n|---|";
    for (std::size_t i = 0; i <= levels_e.size(); ++i) md << "---|";
    md << "\n";
    auto med_time = [&](const std::string& m, double e) {
      std::vector<double> t;
      for (const Run* r : by[m]) t.push_back(e < 0 ? (r->result.level == 0 ? r->result.log.back().elapsed_s
                                                                            : std::numeric_limits<double>::quiet_NaN())
                                                   : time_to(r->result, e));
      return std::all_of(t.begin(), t.end(), [](double x) { return std::isfinite(x); }) ? median(t)
                                                                                         : std::numeric_limits<double>::quiet_NaN();
    };
    for (const Variant& v : methods) {
      if (v.name == "vp" || !by.count(v.name)) continue;
      md << "| " << v.name << " | ";
      for (double e : levels_e) md << fmt(med_time(v.name, e) / med_time("vp", e), 3) << " | ";
      md << fmt(med_time(v.name, -1) / med_time("vp", -1), 3) << " |\n";
    }
  }
  if (roi) {
    double first_roi = 0.0;
    for (const Run& r : runs)
      if (!r.roi_rmse.empty()) first_roi = std::max(first_roi, r.roi_rmse.front());
    md << "\n## Region of interest " << roi->x0 << "," << roi->y0 << "," << roi->x1 << "," << roi->y1
       << "\n\nrmse over the region's pixels only; vp and sb refine them first, exact renders whole levels. "
       << "Median time (s) until the region's error is at or below each level, and until it is final (within 1e-9 "
       << "of the run's last value: the region at level 0).\n\n| method | its first rmse | ";
    std::vector<double> roi_levels;
    for (double f : {0.5, 0.25, 0.125, 0.0625}) roi_levels.push_back(first_roi * f);
    for (double e : roi_levels) md << "<= " << format_number(e, 3) << " | ";
    md << "final | final rmse |\n|---|---|";
    for (std::size_t i = 0; i <= roi_levels.size() + 1; ++i) md << "---|";
    md << "\n";
    for (const Variant& v : methods) {
      if (!by.count(v.name)) continue;
      std::vector<double> f0, fin, fin_e;
      for (const Run* r : by[v.name]) {
        f0.push_back(r->roi_rmse.front());
        fin_e.push_back(r->roi_rmse.back());
        fin.push_back(time_to(r->result, r->roi_rmse, r->roi_rmse.back() + 1e-9));
      }
      md << "| " << v.name << " | " << fmt(median(f0)) << " | ";
      for (double e : roi_levels) {
        std::vector<double> t;
        for (const Run* r : by[v.name]) t.push_back(time_to(r->result, r->roi_rmse, e));
        const bool all = std::all_of(t.begin(), t.end(), [](double x) { return std::isfinite(x); });
        md << (all ? fmt(median(t)) : std::string("never")) << " | ";
      }
      md << fmt(median(fin)) << " | " << fmt(median(fin_e)) << " |\n";
    }
  }
  md << "\n## Bytes held, by structure\n\n| structure | bytes |\n|---|---|\n";
  md << "| pyramid levels 1.." << top << " | " << pyramid.bytes() << " |\n";
  md << "| octrees of levels 0.." << top << " (built in " << fmt(tree_s, 3) << " s) | " << tree_bytes << " |\n";
  std::size_t covered = 0;
  for (int y = 0; y < h; ++y)
    for (int x = 0; x < w; ++x) covered += scene.covers(x, y);
  for (const Variant& v : methods) {
    if (!by.count(v.name)) continue;
    const engine::Bytes& b = by[v.name].front()->bytes;
    md << "| " << v.name << " at the end: " << b.describe() << " | " << b.total() << " |\n";
  }
  md << "\nPixels whose ray meets the volume: " << covered << " of " << w * h
     << " (the others are never refined and, for vp, get no cells).\n";
  if (stopped) md << "\nInterrupted by " << interrupt_name() << ": runs not listed were not run.\n";
  datasets::write_file_atomically((fs::path(out) / "anytime.md").string(), [&](std::ostream& o) { o << md.str(); });
  std::printf("wrote %s/anytime.csv and anytime.md (%zu runs)\n", out.c_str(), runs.size());
  return stopped ? 130 : 0;
}

}  // namespace vplane::harness
