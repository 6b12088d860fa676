// vplane table1: the paper's Table I protocol on the sloth phantom, with
// the regions taken from the phantom's own geometry, every method side by
// side, and our numbers beside the paper's.
#include <cmath>
#include <cstdio>
#include <cstdlib>
#include <filesystem>
#include <sstream>

#include "datasets/atomic_file.h"
#include "datasets/error.h"
#include "datasets/phantom.h"
#include "datasets/transfer_function.h"
#include "harness/commands.h"
#include "harness/image_io.h"
#include "harness/interrupt.h"
#include "harness/options.h"
#include "harness/protocol_runner.h"
#include "harness/run_info.h"
#include "engine/tool_math.h"

namespace vplane::harness {

namespace {

namespace fs = std::filesystem;

struct PaperRow {
  const char* step;
  double vp, sb, accel;  // seconds on an SGI Indigo2, acceleration in percent
};
constexpr PaperRow paper[] = {{"initial", 319, 340, 6.58},
                              {"reduction", 70, 104, 48.57},
                              {"intensification", 8, 18, 125.0},
                              {"refinement", 153, 388, 153.59}};

// A voxel box of the ortho-z view as a pixel rectangle (rows from the top).
std::array<int, 4> screen_rect(const datasets::Box& b, int height) {
  return {static_cast<int>(std::floor(b.lo.x)), height - static_cast<int>(std::ceil(b.hi.y)),
          static_cast<int>(std::ceil(b.hi.x)), height - static_cast<int>(std::floor(b.lo.y))};
}

std::string fmt(double v, int digits = 4) { return format_number(v, digits); }

std::string pct(double v) {
  char b[32];
  std::snprintf(b, sizeof b, "%.1f %%", v);
  return b;
}

}  // namespace

Protocol table1_protocol(int scale, int runs, const engine::PlaneConfig& plane, engine::Keep sb_samples,
                         engine::VpRays vp_rays) {
  const datasets::SlothGeometry g = datasets::sloth_geometry(scale);
  const int h = 197 * scale;
  const auto tf = datasets::TransferFunction::sloth_default();
  Protocol p;
  p.path = "table1";
  p.phantom = "sloth";
  p.phantom_scale = scale;
  p.phantom_seed = 1;
  p.plane = plane;
  p.sb_samples = sb_samples;
  p.vp_rays = vp_rays;
  p.runs = runs;
  p.methods = {engine::Method::vp, engine::Method::sb, engine::Method::sb_array, engine::Method::exact};
  ProtocolStep a;
  a.name = "initial";
  a.op = "render";
  a.compress = CompressSpec{2, 2};
  // (b) every material but bone off in the middle part of the body; the
  // heart is kept, because (c) intensifies it (an opacity scaled to 0 stays 0).
  ProtocolStep b;
  b.name = "reduction";
  b.op = "reduce";
  for (int c = 0; c < tf.class_count(); ++c)
    if (tf.at(c).name != "bone" && tf.at(c).name != "heart") b.classes.push_back(tf.at(c).name);
  b.region = screen_rect(g.middle, h);
  b.factor = 0.0;
  ProtocolStep c;
  c.name = "intensification";
  c.op = "intensify";
  c.classes = {"heart"};
  c.region = screen_rect(g.heart, h);
  c.factor = 3.0;
  // (d) the part in front of the heart: its screen region, depth 0 to the
  // heart's nearest face, from the full data.
  ProtocolStep d;
  d.name = "refinement";
  d.op = "refine";
  d.region = screen_rect(g.heart, h);
  d.depth = std::array<double, 2>{0.0, std::floor(g.heart.lo.z)};
  p.steps = {a, b, c, d};
  return p;
}

int cmd_table1(Args& args) {
  args.accept({"scale", "runs", "warmup", "min-seconds", "out", "rate", "layout", "policy", "path", "sb-samples", "vp-rays"},
              {"no-images"});
  if (args.help()) {
    std::printf(
        "usage: vplane table1 [--scale S] [--runs N] [--warmup W] [--min-seconds T] [--out DIR] [--rate K]\n"
        "                     [--layout compact|faithful] [--policy carry|paper] [--sb-samples all|visible]\n"
        "                     [--vp-rays full|threshold|keep]\n\n"
        "The paper's Table I on the sloth phantom (scale S, default 1): the data averaged in pairs\n"
        "along z; (a) the initial shaded parallel ray cast; (b) reduction of every material but bone\n"
        "(and the heart, which (c) needs) in the middle part of the body; (c) intensification of the\n"
        "heart x 3; (d) refinement of the part in front of the heart from the full data. Regions come\n"
        "from the phantom's geometry. vp, sb, sb-array and exact, each step the median of N runs\n"
        "(default 5) after W warm-up runs (default 1), methods interleaved; a step then runs again\n"
        "until its fastest method has spent T seconds in timed runs (default 1; at most 20 N runs;\n"
        "0: exactly N), so that the ratios of the 40-microsecond edits are medians of up to 20 N\n"
        "runs. Ratios are medians of the ratios run by run. Writes DIR/table1.csv, DIR/table1-runs.csv,\n"
        "DIR/table1.md and the step images in DIR/table1/ (DIR default: results, or\n"
        "$VPLANE_ROOT/results under harness/run); harness/plots.py table1 makes table1.png.\n"
        "--vp-rays: where vp's rays stop: full (default) a reserve behind where the net is full (at a\n"
        "quarter of its transmittance), continued when an edit reopens cells past it; threshold at the\n"
        "scene's termination, as the other methods, so that a reduction\n"
        "finds the samples behind a full net in the plane; keep: the same, nothing dropped.\n");
    return 0;
  }
  if (!args.positional().empty()) throw datasets::InputError(args.command(), "takes no positional arguments");
  const int scale = static_cast<int>(args.get_int("scale", 1, 1, 8));
  const int runs = static_cast<int>(args.get_int("runs", 5, 1, 1000));
  engine::PlaneConfig pc = plane_config_from(args);
  const engine::Keep keep = parse_keep(args.get_or("sb-samples", "all"), args.command() + " --sb-samples");
  const engine::VpRays rays = parse_vp_rays(args.get_or("vp-rays", "full"), args.command() + " --vp-rays");
  const std::string out = results_dir(args.get_or("out", ""));
  Protocol p = table1_protocol(scale, runs, pc, keep, rays);
  RunOptions ro;
  ro.warmup = static_cast<int>(args.get_int("warmup", 1, 0, 100));
  ro.min_step_seconds = args.get_double("min-seconds", 1.0, 0.0, 60.0);
  ro.out = args.flag("no-images") ? "" : (fs::path(out) / "table1").string();
  if (ro.out.empty()) {
    std::error_code ec;
    fs::create_directories(out, ec);
  }
  const ProtocolRun run = run_protocol(p, ro);
  const RunInfo info = run_info();

  std::ostringstream csv;
  csv << info.csv_comment()
      << "step,method,median_s,min_s,max_s,samples,cells_written,bytes,rmse,max_abs_error,runs,nodes_visited,"
         "continued,outside_bound\n";
  for (const MethodStep& r : run.rows)
    csv << r.step << "," << r.method << "," << fmt(r.median(), 6) << "," << fmt(r.min(), 6) << "," << fmt(r.max(), 6)
        << "," << r.counters.samples << "," << r.counters.cells_written << "," << r.bytes.total() << ","
        << fmt(r.rmse, 6) << "," << fmt(r.max_abs, 6) << "," << r.seconds.size() << "," << r.counters.nodes_visited
        << "," << r.counters.continued << "," << (r.outside_bound < 0 ? std::string() : std::to_string(r.outside_bound))
        << "\n";

  // The table beside the paper's, and the targets, said plainly.
  const engine::CarryTable carry(pc.rate * pc.rate);
  std::ostringstream md;
  md << "# Table I: the virtual plane against the sample buffer\n\n"
     << "The paper's protocol (NOTES section 5) on the " << run.volume_name << " (" << datasets::to_string(run.dims)
     << ", averaged in pairs along z for the initial image), " << run.camera << ", shaded, K = " << pc.rate << " ("
     << engine::layout_name(pc.layout) << ", " << engine::policy_name(pc.policy) << "). Sample buffers keep "
     << (keep == engine::Keep::all ? "a node for every sample along the ray, as the paper's" : "the visible samples only")
     << ". Rays: exact and the sample buffers stop once T < " << p.scene.termination << "; vp "
     << (rays == engine::VpRays::full
             ? "a reserve behind where its net is full (T <= " + fmt(carry.full_at(), 3) + "): once T < " +
                   fmt(carry.full_below() * engine::full_reserve, 3) +
                   ", continuing a ray when an edit reopens cells past it"
             : rays == engine::VpRays::threshold ? "at the same threshold, dropping what an edit leaves behind a full net"
                                                 : "at the same threshold, keeping everything")
     << " (`--vp-rays " << engine::vp_rays_name(rays) << "`). Each step: median of "
     << (ro.min_step_seconds > 0.0
             ? "at least " + std::to_string(runs) + " runs (then more, up to " +
                   std::to_string(runs * ro.max_runs_factor) + ", until the fastest method has spent " +
                   fmt(ro.min_step_seconds, 3) + " s in timed runs; the counts are below)"
             : std::to_string(runs) + " runs")
     << " after " << ro.warmup
     << " warm-up, methods interleaved; steps apply cumulatively. Ratios are medians of the ratios run by run "
        "(the methods of a run are timed back to back, so the machine's drift between runs cancels; quartiles "
        "below). Made by `harness/run table1"
     << (scale != 1 ? " --scale " + std::to_string(scale) : std::string()) << "`.\n\n"
     << "| step | paper VP s | paper SB s | paper (SB-VP)/VP | vp s | sb s | sb-array s | exact s | (sb-vp)/vp | "
        "(sb-array-vp)/vp | exact/vp |\n"
     << "|---|---:|---:|---:|---:|---:|---:|---:|---:|---:|---:|\n";
  std::vector<std::string> missed;
  std::ostringstream spread;  // the quartiles of the ratios run by run
  for (const PaperRow& pr : paper) {
    const MethodStep *vp = run.find(pr.step, "vp"), *sb = run.find(pr.step, "sb"), *sa = run.find(pr.step, "sb-array"),
                     *ex = run.find(pr.step, "exact");
    if (!vp || !sb || !sa || !ex) {  // not run (interrupted)
      md << "| " << pr.step << " | " << pr.vp << " | " << pr.sb << " | " << pct(pr.accel) << " | not run | | | | | | |\n";
      continue;
    }
    const double v = vp->median(), b = sb->median(), a = sa->median(), e = ex->median();
    const PairedRatio rb = paired_ratio(*sb, *vp), ra = paired_ratio(*sa, *vp), re = paired_ratio(*ex, *vp);
    const double acc_b = 100.0 * (rb.median - 1.0), acc_a = 100.0 * (ra.median - 1.0);
    md << "| " << pr.step << " | " << pr.vp << " | " << pr.sb << " | " << pct(pr.accel) << " | " << fmt(v) << " | "
       << fmt(b) << " | " << fmt(a) << " | " << fmt(e) << " | " << pct(acc_b) << " | " << pct(acc_a) << " | "
       << fmt(re.median, 3) << " |\n";
    spread << "| " << pr.step << " | " << pct(100.0 * (rb.q1 - 1.0)) << " to " << pct(100.0 * (rb.q3 - 1.0)) << " | "
           << pct(100.0 * (ra.q1 - 1.0)) << " to " << pct(100.0 * (ra.q3 - 1.0)) << " | " << fmt(re.q1, 3) << " to "
           << fmt(re.q3, 3) << " | " << ra.runs << " |\n";
    // The targets: the paper's ratio against both buffers (refinement: 50 %,
    // where the paper's 153.6 % came from its slower sampling), the initial
    // render no slower than exact, every edit 30 x faster than re-rendering.
    const bool initial = std::string(pr.step) == "initial";
    const double want = std::string(pr.step) == "refinement" ? 50.0 : pr.accel;
    const std::string of = std::string(pr.step) == "refinement" ? " (target 50 %, paper " + pct(pr.accel) + ")"
                                                                  : " (paper " + pct(pr.accel) + ")";
    if (acc_b < want) missed.push_back(std::string(pr.step) + ": vp vs sb " + pct(acc_b) + of);
    if (acc_a < want) missed.push_back(std::string(pr.step) + ": vp vs sb-array " + pct(acc_a) + of);
    if (initial && re.median < 1.0)
      missed.push_back("initial: vp takes " + fmt(1.0 / re.median, 3) + " x exact's time (target: no slower)");
    if (!initial && re.median < 30.0)
      missed.push_back(std::string(pr.step) + ": vp only " + fmt(re.median, 3) + " x faster than re-rendering (target 30)");
    if (vp->outside_bound > 0)
      missed.push_back(std::string(pr.step) + ": " + std::to_string(vp->outside_bound) + " vp pixels outside the bound");
  }
  md << "\nThe ratios run by run, first to third quartile:\n\n| step | (sb-vp)/vp | (sb-array-vp)/vp | exact/vp | runs |\n"
     << "|---|---:|---:|---:|---:|\n"
     << spread.str();
  md << "\nCounters and bytes:\n\n| step | method | samples | cells written | nodes visited | rays continued | bytes | rmse | "
        "max error | pixels outside bound |\n|---|---|---:|---:|---:|---:|---:|---:|---:|---:|\n";
  for (const MethodStep& r : run.rows)
    md << "| " << r.step << " | " << r.method << " | " << r.counters.samples << " | " << r.counters.cells_written << " | "
       << r.counters.nodes_visited << " | " << r.counters.continued << " | " << human_bytes(double(r.bytes.total()))
       << " | " << fmt(r.rmse) << " | " << fmt(r.max_abs) << " | "
       << (r.outside_bound < 0 ? std::string() : std::to_string(r.outside_bound)) << " |\n";
  md << "\n## Targets\n\n";
  if (missed.empty())
    md << "All met: vp faster than sb and sb-array in every step by at least the paper's ratios (refinement: 50 %), "
          "its edits at least 30 x faster than re-rendering, its initial render no slower than exact, every pixel "
          "within its bound.\n";
  else {
    md << "Missed (measured above):\n\n";
    for (const auto& m : missed) md << "* " << m << "\n";
    md << "\nWhy, from a profiler, and what was done about it: [results/README.md](README.md), \"What Table I "
          "shows\".\n";
  }
  if (run.interrupted) {
    std::string u;
    for (const auto& n : run.unfinished) u += (u.empty() ? "" : ", ") + n;
    md << "\n**Interrupted by " << interrupt_name() << "; not run: " << u << ".**\n";
  }
  md << "\n" << info.markdown_line();
  if (run.interrupted && run.rows.empty()) {
    std::fprintf(stderr, "vplane: table1: interrupted by %s; no step finished, nothing written\n", interrupt_name());
    return 130;
  }
  // Every timed run, so that the ratios run by run can be checked and redone.
  std::ostringstream runs_csv;
  runs_csv << info.csv_comment() << "step,method,run,seconds\n";
  for (const MethodStep& r : run.rows)
    for (std::size_t i = 0; i < r.seconds.size(); ++i)
      runs_csv << r.step << "," << r.method << "," << i << "," << fmt(r.seconds[i], 9) << "\n";
  datasets::write_file_atomically((fs::path(out) / "table1.csv").string(), [&](std::ostream& o) { o << csv.str(); });
  datasets::write_file_atomically((fs::path(out) / "table1-runs.csv").string(),
                                  [&](std::ostream& o) { o << runs_csv.str(); });
  datasets::write_file_atomically((fs::path(out) / "table1.md").string(), [&](std::ostream& o) { o << md.str(); });
  std::printf("%s", md.str().c_str());
  std::printf("wrote %s/table1.csv, table1-runs.csv and table1.md\n", out.c_str());
  if (run.interrupted) {
    std::fprintf(stderr, "vplane: table1: interrupted by %s; the finished steps are in %s/table1.csv\n",
                 interrupt_name(), out.c_str());
    return 130;
  }
  return 0;
}

}  // namespace vplane::harness
