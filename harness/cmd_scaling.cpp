// vplane scaling: how the time and the memory of each Table I step grow, for
// every method, with the size of the volume (the sloth phantom at scales S,
// so dz = 64 S compressed samples per ray and S^2 times the pixels) and with
// the virtual plane's rate K; growth exponents by log-log least squares.
#include <algorithm>
#include <cerrno>
#include <chrono>
#include <cmath>
#include <cstdio>
#include <cstdlib>
#include <filesystem>
#include <sstream>

#include "datasets/atomic_file.h"
#include "datasets/error.h"
#include "engine/sample_buffer.h"
#include "harness/commands.h"
#include "harness/interrupt.h"
#include "harness/protocol_runner.h"
#include "harness/run_info.h"
#include "harness/scene_setup.h"

namespace vplane::harness {

namespace {

namespace fs = std::filesystem;
using clock_type = std::chrono::steady_clock;

constexpr double kDropAbove = 8.0 * 1024 * 1024 * 1024;  // estimated bytes of a sample buffer, two copies
constexpr int kBigScale = 4;                             // from here on: 1 run, no warm-up

std::string fmt(double v, int digits = 6) { return format_number(v, digits); }

std::string fmt_exp(double v) {
  if (!std::isfinite(v)) return "n/a";
  char b[32];
  std::snprintf(b, sizeof b, "%.2f", v);
  return b;
}

// "1,2,4": integers in [lo, hi], each once; returned ascending.
std::vector<int> parse_list(const std::string& command, const std::string& option, const std::string& text, int lo,
                            int hi) {
  const std::string where = "--" + option;
  if (text.find_first_not_of(" \t") == std::string::npos)
    throw datasets::InputError(command, where + " expects a comma-separated list of integers, got an empty list");
  std::vector<int> out;
  std::size_t start = 0;
  while (true) {
    const std::size_t comma = text.find(',', start);
    std::string item = text.substr(start, comma == std::string::npos ? std::string::npos : comma - start);
    const std::size_t a = item.find_first_not_of(" \t"), b = item.find_last_not_of(" \t");
    item = a == std::string::npos ? std::string() : item.substr(a, b - a + 1);
    errno = 0;
    char* end = nullptr;
    const long long v = item.empty() ? 0 : std::strtoll(item.c_str(), &end, 10);
    if (item.empty() || errno != 0 || *end != '\0')
      throw datasets::InputError(command, where + " expects a comma-separated list of integers, got '" + text + "'");
    if (v < lo || v > hi)
      throw datasets::InputError(command, where + ": " + item + " is outside " + std::to_string(lo) + ".." +
                                              std::to_string(hi));
    if (std::find(out.begin(), out.end(), int(v)) != out.end())
      throw datasets::InputError(command, where + ": " + item + " is listed twice");
    out.push_back(static_cast<int>(v));
    if (comma == std::string::npos) break;
    start = comma + 1;
  }
  std::sort(out.begin(), out.end());
  return out;
}

std::vector<int> parse_list_option(const Args& args, const std::string& option, const std::string& fallback, int lo,
                                   int hi) {
  return parse_list(args.command(), option, args.get_or(option, fallback), lo, hi);
}

struct Row {
  std::string sweep;  // dz | rate
  int scale = 1, rate = 8;
  long long dz = 0, pixels = 0, voxels = 0;
  std::string step, method;
  double median = 0, min = 0, max = 0;
  std::size_t runs = 0;
  unsigned long long samples = 0;
  std::size_t bytes = 0, peak_rss = 0;
};

// Least-squares slope of log y against log x (points with x, y > 0; NaN
// unless two distinct x).
struct LogSlope {
  double slope = std::nan("");
  int points = 0;
};
LogSlope log_slope(const std::vector<double>& x, const std::vector<double>& y) {
  std::vector<double> lx, ly;
  for (std::size_t i = 0; i < x.size(); ++i)
    if (x[i] > 0 && y[i] > 0) {
      lx.push_back(std::log(x[i]));
      ly.push_back(std::log(y[i]));
    }
  LogSlope f;
  f.points = static_cast<int>(lx.size());
  if (lx.size() < 2) return f;
  double mx = 0, my = 0;
  for (std::size_t i = 0; i < lx.size(); ++i) mx += lx[i], my += ly[i];
  mx /= double(lx.size());
  my /= double(ly.size());
  double sxy = 0, sxx = 0;
  for (std::size_t i = 0; i < lx.size(); ++i) {
    sxy += (lx[i] - mx) * (ly[i] - my);
    sxx += (lx[i] - mx) * (lx[i] - mx);
  }
  if (sxx > 0) f.slope = sxy / sxx;
  return f;
}

const char* const kSteps[] = {"initial", "reduction", "intensification", "refinement"};

// (step, method) pairs in the order they first appear.
std::vector<std::pair<std::string, std::string>> pairs_of(const std::vector<const Row*>& rows) {
  std::vector<std::pair<std::string, std::string>> out;
  for (const char* s : kSteps)
    for (const Row* r : rows)
      if (r->step == s && std::find(out.begin(), out.end(), std::make_pair(r->step, r->method)) == out.end())
        out.emplace_back(r->step, r->method);
  return out;
}

}  // namespace

int cmd_scaling(Args& args) {
  args.accept({"out", "runs", "scales", "rates"});
  if (args.help()) {
    std::printf(
        "usage: vplane scaling [--out DIR] [--runs N] [--scales LIST] [--rates LIST]\n\n"
        "How the time and memory of each Table I step grow, per method. Against the volume's size:\n"
        "the Table I protocol (as vplane table1) on the sloth phantom at each scale S of LIST (default\n"
        "1,2,4; 1..8): 128S x 197S x 128S voxels, averaged in pairs along z, so dz = 64S samples per\n"
        "ray, image 128S x 197S; methods vp, sb, sb-array, exact, K = 8. Against K: scale 1, vp at\n"
        "each K of --rates (default 2,4,8,16,32; 2..64), exact once for reference. Each step the\n"
        "median of N runs (default 3) after one warm-up; at S >= 4 one run, no warm-up, and a sample\n"
        "buffer whose estimated heap (pixels x dz x node bytes x 2 copies) exceeds 8 GiB is dropped\n"
        "(said in the output). Writes DIR/scaling.csv (one row per sweep point, step and method) and\n"
        "DIR/scaling.md (the medians, bytes and growth exponents: log-log least-squares slopes of\n"
        "seconds and bytes against voxels, or against K). DIR (default: results, or\n"
        "$VPLANE_ROOT/results) must exist; harness/plots.py scaling makes DIR/scaling.png.\n");
    return 0;
  }
  if (!args.positional().empty()) throw datasets::InputError(args.command(), "takes no positional arguments");
  const int runs = static_cast<int>(args.get_int("runs", 3, 1, 1000));
  const std::vector<int> scales = parse_list_option(args, "scales", "1,2,4", 1, 8);
  const std::vector<int> rates = parse_list_option(args, "rates", "2,4,8,16,32", 2, 64);
  const std::string out = results_dir(args.get_or("out", ""));
  const std::string csv_path = (fs::path(out) / "scaling.csv").string();
  const std::string md_path = (fs::path(out) / "scaling.md").string();
  datasets::check_output_directory(csv_path);
  datasets::check_output_directory(md_path);

  const auto t_start = clock_type::now();
  auto elapsed = [&] { return std::chrono::duration<double>(clock_type::now() - t_start).count(); };
  std::vector<Row> rows;
  std::vector<std::string> dropped;
  const int total_runs = static_cast<int>(rates.size() + scales.size());
  int done = 0;

  auto run_one = [&](const std::string& sweep, Protocol p, int scale, int warmup) {
    RunOptions ro;
    ro.warmup = warmup;
    ro.out.clear();  // no images
    ro.keep_images = false;
    std::string names;
    for (engine::Method m : p.methods) {
      if (!names.empty()) names += ' ';  // piecewise: gcc 12 warns (-Wrestrict, falsely) about "" + string
      names += engine::method_name(m);
    }
    std::fprintf(stderr, "scaling: [%7.1f s] run %d/%d: %s sweep, scale %d, K %d, %s, %d runs + %d warm-up\n",
                 elapsed(), done + 1, total_runs, sweep.c_str(), scale, p.plane.rate, names.c_str(), p.runs, warmup);
    const auto t0 = clock_type::now();
    const ProtocolRun run = run_protocol(p, ro);
    ++done;
    const long long dz = (run.dims.z + 1) / 2;  // the compressed level's samples per ray (ortho-z)
    std::size_t peak = 0;
    for (const MethodStep& m : run.rows) {
      Row r;
      r.sweep = sweep;
      r.scale = scale;
      r.rate = p.plane.rate;
      r.dz = dz;
      r.pixels = static_cast<long long>(run.width) * run.height;
      r.voxels = run.dims.count();
      r.step = m.step;
      r.method = m.method;
      r.median = m.median();
      r.min = m.min();
      r.max = m.max();
      r.runs = m.seconds.size();
      r.samples = m.counters.samples;
      r.bytes = m.bytes.total();
      r.peak_rss = m.peak_rss;
      peak = std::max(peak, m.peak_rss);
      rows.push_back(r);
    }
    std::fprintf(stderr, "scaling: [%7.1f s] run %d/%d done in %.1f s (%s, %s), peak RSS so far %s\n", elapsed(),
                 done, total_runs, std::chrono::duration<double>(clock_type::now() - t0).count(),
                 datasets::to_string(run.dims).c_str(), run.camera.c_str(), human_bytes(double(peak)).c_str());
  };

  // The K sweep first: it is small, and peak_rss (the process's peak so far)
  // then says something about it before the big scales raise it.
  for (std::size_t i = 0; i < rates.size(); ++i) {
    engine::PlaneConfig pc;
    pc.rate = rates[i];
    Protocol p = table1_protocol(1, runs, pc, engine::Keep::all);
    p.path = "scaling (scale 1, K " + std::to_string(rates[i]) + ")";
    p.methods = {engine::Method::vp};
    if (i == 0) p.methods.push_back(engine::Method::exact);  // once, for reference: it does not depend on K
    run_one("rate", p, 1, 1);
  }
  for (int s : scales) {
    const bool big = s >= kBigScale;
    Protocol p = table1_protocol(s, big ? 1 : runs, engine::PlaneConfig{}, engine::Keep::all);
    p.path = "scaling (scale " + std::to_string(s) + ")";
    const double pixels = 128.0 * s * 197.0 * s, dz = 64.0 * s;
    const double sb_est = pixels * dz * 32.0 * 2.0;  // malloc'd 24-byte nodes take 32 on the heap
    const double sa_est = pixels * dz * double(sizeof(engine::NodeArray::Node)) * 2.0;
    std::vector<engine::Method> keep;
    for (engine::Method m : p.methods) {
      const double est = m == engine::Method::sb ? sb_est : m == engine::Method::sb_array ? sa_est : 0.0;
      if (est > kDropAbove) {
        dropped.push_back(std::string(engine::method_name(m)) + " at scale " + std::to_string(s) + ": every sample kept, " +
                          fmt(pixels, 7) + " pixels x dz " + fmt(dz) + " x " +
                          (m == engine::Method::sb ? std::string("48") : std::to_string(sizeof(engine::NodeArray::Node))) +
                          " bytes x 2 copies (the clone before each run) = " + human_bytes(est) + " > " +
                          human_bytes(kDropAbove));
        std::fprintf(stderr, "scaling: dropping %s\n", dropped.back().c_str());
      } else {
        keep.push_back(m);
      }
    }
    p.methods = keep;
    run_one("dz", p, s, big ? 0 : 1);
  }
  const RunInfo info = run_info();

  // scaling.csv
  std::ostringstream csv;
  csv << info.csv_comment()
      << "sweep,scale,rate,dz,pixels,step,method,median_s,min_s,max_s,runs,samples,bytes,peak_rss\n";
  for (const Row& r : rows)
    csv << r.sweep << "," << r.scale << "," << r.rate << "," << r.dz << "," << r.pixels << "," << r.step << ","
        << r.method << "," << fmt(r.median) << "," << fmt(r.min) << "," << fmt(r.max) << "," << r.runs << ","
        << r.samples << "," << r.bytes << "," << r.peak_rss << "\n";

  // scaling.md
  std::vector<const Row*> dz_rows, k_rows;
  for (const Row& r : rows) (r.sweep == "dz" ? dz_rows : k_rows).push_back(&r);
  auto find = [](const std::vector<const Row*>& v, const std::string& step, const std::string& method, auto&& key) {
    for (const Row* r : v)
      if (r->step == step && r->method == method && key(*r)) return r;
    return static_cast<const Row*>(nullptr);
  };
  std::ostringstream md;
  auto join = [](const std::vector<int>& v, const char* sep) {
    std::string t;
    for (int x : v) {
      if (!t.empty()) t += sep;
      t += std::to_string(x);
    }
    return t;
  };
  const std::string scales_text = join(scales, ", "), rates_text = join(rates, ", ");
  md << "# Scaling: time and memory of the Table I steps\n\n"
     << "The Table I protocol of `vplane table1` (sloth phantom, ortho-z, shaded, averaged in pairs along z for the "
        "initial image; (b) reduction, (c) intensification, (d) refinement from the full data; sample buffers keep "
        "every sample), run twice over:\n\n"
     << "* **against the volume's size**: scales S = " << scales_text
     << " (128S x 197S x 128S voxels, dz = 64S compressed samples per ray, 128S x 197S pixels), K = 8, methods vp, sb, "
        "sb-array and exact;\n"
     << "* **against K**: scale 1, K = " << rates_text << ", vp (exact once, at K = " << rates.front()
     << ", for reference).\n\n"
     << "Each step: median of " << runs << (runs == 1 ? " run" : " runs") << " after 1 warm-up, methods interleaved; at S >= "
     << kBigScale << " 1 run and no warm-up. Seconds are wall time of the step alone (the structure is cloned before each run, "
        "untimed); bytes are what the structures hold after the step (`Bytes::total`: a sample buffer's nodes as the heap "
        "holds them); peak RSS in the CSV is the "
        "process's peak so far (the K sweep runs first, then the scales in increasing order). Made by `harness/run "
        "scaling --scales "
     << join(scales, ",") << " --rates " << join(rates, ",") << " --runs " << runs << "`. Total "
     << fmt(elapsed(), 4) << " s.\n\n";

  auto table = [&](const std::vector<const Row*>& v, const std::vector<int>& keys, bool by_scale, bool bytes) {
    md << "| step | method |";
    for (int k : keys) md << " " << (by_scale ? "S = " : "K = ") << k << " |";
    md << "\n|---|---|";
    for (std::size_t i = 0; i < keys.size(); ++i) md << "---:|";
    md << "\n";
    for (const auto& [step, method] : pairs_of(v)) {
      md << "| " << step << " | " << method << " |";
      for (int k : keys) {
        const Row* r = find(v, step, method, [&](const Row& x) { return (by_scale ? x.scale : x.rate) == k; });
        md << " " << (r ? (bytes ? human_bytes(double(r->bytes)) : fmt(r->median, 4)) : std::string("–")) << " |";
      }
      md << "\n";
    }
  };
  md << "## Against the volume's size\n\n";
  if (!dz_rows.empty()) {
    md << "| S | dims | voxels | dz | pixels | peak RSS so far |\n|---:|---|---:|---:|---:|---:|\n";
    for (int s : scales) {
      std::size_t peak = 0;
      const Row* any = nullptr;
      for (const Row* r : dz_rows)
        if (r->scale == s) peak = std::max(peak, r->peak_rss), any = r;
      if (any)
        md << "| " << s << " | " << 128 * s << "x" << 197 * s << "x" << 128 * s << " | " << any->voxels << " | "
           << any->dz << " | " << any->pixels << " | " << human_bytes(double(peak)) << " |\n";
    }
    md << "\nMedian seconds:\n\n";
    table(dz_rows, scales, true, false);
    md << "\nBytes held after the step:\n\n";
    table(dz_rows, scales, true, true);
  }
  md << "\n## Against K (scale 1)\n\nMedian seconds:\n\n";
  table(k_rows, rates, false, false);
  md << "\nBytes held after the step:\n\n";
  table(k_rows, rates, false, true);

  md << "\n## Growth exponents\n\n"
     << "Least-squares slopes of log(median seconds) and log(bytes) against log(voxels) over the scales (voxels = 128 x "
        "197 x 128 x S^3, so pixels grow as voxels^(2/3) and dz as voxels^(1/3)), and against log(K) over the rates. "
        "1 means linear; n/a when fewer than two points.\n\n"
     << "| sweep | step | method | points | seconds exponent | bytes exponent |\n|---|---|---|---:|---:|---:|\n";
  auto exponents = [&](const std::vector<const Row*>& v, const std::string& label, bool by_voxels) {
    for (const auto& [step, method] : pairs_of(v)) {
      std::vector<double> x, t, b;
      for (const Row* r : v)
        if (r->step == step && r->method == method) {
          x.push_back(by_voxels ? double(r->voxels) : double(r->rate));
          t.push_back(r->median);
          b.push_back(double(r->bytes));
        }
      const LogSlope ft = log_slope(x, t), fb = log_slope(x, b);
      md << "| " << label << " | " << step << " | " << method << " | " << x.size() << " | " << fmt_exp(ft.slope) << " | "
         << fmt_exp(fb.slope) << " |\n";
    }
  };
  exponents(dz_rows, "voxels", true);
  exponents(k_rows, "K", false);

  md << "\n## Methods dropped for memory\n\n";
  if (dropped.empty())
    md << "None.\n";
  else {
    md << "A sample buffer that keeps every sample is dropped when its estimated heap, with the copy `run_protocol` "
          "clones before each timed run, exceeds "
       << human_bytes(kDropAbove) << " (the machine's other users and the volume need the rest); its fits use the "
          "remaining scales:\n\n";
    for (const std::string& d : dropped) md << "* " << d << "\n";
  }
  if (interrupted())
    md << "\n**Interrupted by " << interrupt_name() << ": only the sweep points above finished.**\n";
  md << "\n" << info.markdown_line();

  datasets::write_file_atomically(csv_path, [&](std::ostream& o) { o << csv.str(); });
  datasets::write_file_atomically(md_path, [&](std::ostream& o) { o << md.str(); });
  std::printf("%s", md.str().c_str());
  std::printf("wrote %s and %s\n", csv_path.c_str(), md_path.c_str());
  if (interrupted()) {
    std::fprintf(stderr, "vplane: scaling: interrupted by %s; the finished sweep points are in %s\n", interrupt_name(),
                 csv_path.c_str());
    return 130;
  }
  return 0;
}

}  // namespace vplane::harness
