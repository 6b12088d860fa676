// vplane stability: every stiff and extreme case of design notes section 3,
// under both rounding policies, each tool, several rates; the error of the
// virtual-plane pixel against the exact composite of the edited sequence.
#include <algorithm>
#include <cmath>
#include <cstdio>
#include <filesystem>
#include <functional>
#include <limits>
#include <map>
#include <sstream>
#include <string>
#include <vector>

#include "datasets/atomic_file.h"
#include "datasets/error.h"
#include "engine/compositor.h"
#include "engine/virtual_plane.h"
#include "harness/commands.h"

namespace vplane::harness {

namespace {

using engine::Sample;

struct Case {
  std::string name;
  std::string what;
  std::vector<Sample> ray;
};

Sample smp(float c, double o, std::uint32_t i, std::uint8_t cls = 0) {
  return Sample{glm::vec3(c, c * 0.5f, 1.0f - c), o, cls, i * 16u};
}

std::vector<Case> cases() {
  std::vector<Case> out;
  auto add = [&](std::string n, std::string w, std::function<Sample(std::uint32_t)> f, std::uint32_t count) {
    Case c{std::move(n), std::move(w), {}};
    for (std::uint32_t i = 0; i < count; ++i) c.ray.push_back(f(i));
    out.push_back(std::move(c));
  };
  add("fog", "1000 samples at opacity 0.001", [](std::uint32_t i) { return smp(0.8f, 0.001, i); }, 1000);
  add("long-chain", "100000 samples at opacity 2e-5", [](std::uint32_t i) { return smp(0.6f, 2e-5, i); }, 100000);
  add("sub-epsilon", "10000 samples at 1e-9 (1 - O rounds to 1 in float)",
      [](std::uint32_t i) { return smp(0.7f, 1e-9, i); }, 10000);
  add("opaque", "an opaque sample first, more behind", [](std::uint32_t i) { return smp(0.9f - 0.1f * i, 1.0, i); }, 8);
  add("zero", "only fully transparent samples", [](std::uint32_t i) { return smp(0.5f, 0.0, i); }, 64);
  add("thin-sheet", "one opaque sample among transparent ones",
      [](std::uint32_t i) { return smp(1.0f, i == 20 ? 1.0 : 0.0, i); }, 64);
  add("slabs", "alternating opaque-ish and transparent samples",
      [](std::uint32_t i) { return smp(0.9f, i % 2 ? 0.0 : 0.3, i); }, 64);
  add("alternating", "alternating colours at opacity 0.5",
      [](std::uint32_t i) { return smp(i % 2 ? 1.0f : 0.0f, 0.5, i, static_cast<std::uint8_t>(i % 2)); }, 64);
  add("saturating", "64 samples at 0.3: the pixel fills up early", [](std::uint32_t i) { return smp(0.4f, 0.3, i); }, 64);
  add("nonfinite", "NaN, Inf and out-of-range opacities among normal ones", [](std::uint32_t i) {
        const double nan = std::numeric_limits<double>::quiet_NaN();
        const double o[] = {nan, std::numeric_limits<double>::infinity(), -1.0, 0.2, 2.0, 0.05};
        return smp(0.5f, o[i % 6], i);
      }, 60);
  return out;
}

glm::dvec4 exact8(const std::vector<Sample>& s) {
  engine::ExactCompositor c;
  for (const Sample& x : s)
    c.add(glm::dvec3(engine::quantize_channel(x.colour.r), engine::quantize_channel(x.colour.g),
                     engine::quantize_channel(x.colour.b)) / 255.0,
          static_cast<float>(engine::sanitize_opacity(x.opacity)));
  return c.rgba();
}

double tv_bound(const std::vector<Sample>& s, int cells) {
  double worst = 0.0;
  for (int ch = 0; ch < 3; ++ch) {
    double tv = 0.0;
    for (std::size_t j = 0; j < s.size(); ++j) {
      const double a = engine::quantize_channel(s[j].colour[ch]) / 255.0;
      const double b = j + 1 < s.size() ? engine::quantize_channel(s[j + 1].colour[ch]) / 255.0 : 0.0;
      tv += std::abs(a - b);
    }
    worst = std::max(worst, tv);
  }
  // Colour within TV / 2N, alpha within 1 / 2N.
  return std::max(worst, 1.0) / (2.0 * cells);
}

struct Row {
  std::string case_name, policy, tool;
  int k;
  double error, bound;
  int nan_count;
};

// Runs one tool on one case; returns the edited sequence (the truth) and the pixel.
Row run(const Case& c, engine::Policy policy, const std::string& tool, int k) {
  engine::PlaneConfig cfg{1, 1, k, engine::Layout::compact, policy,
                          policy == engine::Policy::paper ? engine::PathKind::scan : engine::PathKind::bayer};
  engine::VirtualPlane vp(cfg);
  std::vector<Sample> truth = c.ray;
  for (auto& s : truth) s.opacity = static_cast<float>(engine::sanitize_opacity(s.opacity));
  vp.fill(0, 0, c.ray);
  const std::size_t lo = truth.size() / 3, hi = 2 * truth.size() / 3;
  engine::Selection middle;
  middle.id_lo = truth[lo].id;
  middle.id_hi = truth[hi].id;
  auto scale_truth = [&](double f) {
    for (std::size_t j = lo; j <= hi; ++j)
      truth[j].opacity = static_cast<float>(std::min(1.0, f * truth[j].opacity));
  };
  if (tool == "reduce") {
    vp.scale_opacity(middle, 0.5);
    scale_truth(0.5);
  } else if (tool == "intensify") {
    vp.scale_opacity(middle, 2.0);
    scale_truth(2.0);
  } else if (tool == "reduce-restore") {
    std::vector<std::pair<std::uint32_t, double>> zero, back;
    for (std::size_t j = lo; j <= hi; ++j) {
      zero.emplace_back(truth[j].id, 0.0);
      back.emplace_back(truth[j].id, truth[j].opacity);
    }
    vp.set_opacities(0, 0, zero);
    vp.set_opacities(0, 0, back);
  } else if (tool == "refine") {
    // Each middle sample becomes two half-spacing samples, the first 20%
    // denser and the second 20% thinner than a plain split, so both the
    // intensifying and the reducing branch of refinement are exercised.
    std::vector<std::vector<Sample>> fine;
    std::vector<engine::Replacement> reps;
    std::vector<Sample> edited(truth.begin(), truth.begin() + static_cast<std::ptrdiff_t>(lo));
    for (std::size_t j = lo; j <= hi; ++j) {
      const double half = engine::correct_opacity(truth[j].opacity, 0.5);
      Sample b1 = truth[j], b2 = truth[j];
      b1.opacity = std::min(1.0, half * 1.2);
      b2.opacity = half * 0.8;
      b1.id = truth[j].id;
      b2.id = truth[j].id + 8;
      fine.push_back({b1, b2});
    }
    for (std::size_t j = lo; j <= hi; ++j) {
      reps.push_back({truth[j].id, fine[j - lo]});
      for (Sample s : fine[j - lo]) {
        s.opacity = static_cast<float>(s.opacity);
        edited.push_back(s);
      }
    }
    edited.insert(edited.end(), truth.begin() + static_cast<std::ptrdiff_t>(hi) + 1, truth.end());
    vp.refine(0, 0, reps);
    truth = edited;
  } else if (tool != "fill") {
    throw std::invalid_argument("unknown tool " + tool);
  }
  const glm::vec4 p = vp.pixel(0, 0);
  const glm::dvec4 e = exact8(truth);
  Row r{c.name, std::string(engine::policy_name(policy)), tool, k, 0.0, tv_bound(truth, k * k), 0};
  for (int ch = 0; ch < 4; ++ch) {
    if (!std::isfinite(p[ch])) {
      ++r.nan_count;
      continue;
    }
    r.error = std::max(r.error, std::abs(double(p[ch]) - e[ch]));
  }
  if (!vp.validate().empty()) throw std::runtime_error("invariant broken in case " + c.name + ": " + vp.validate());
  return r;
}

}  // namespace

int cmd_stability(Args& args) {
  args.accept({"out"});
  if (args.help()) {
    std::printf(
        "usage: vplane stability [--out DIR]\n\n"
        "Runs the stiff and extreme cases (fog, long chains, sub-epsilon opacities, opaque,\n"
        "transparent, thin sheet, slabs, alternating colours, saturation, non-finite input)\n"
        "under the carry and paper policies, for each tool (fill, reduce, intensify,\n"
        "refine, reduce-restore) and K in {2, 8, 64}. Writes DIR/stability.csv and\n"
        "DIR/stability.md (default DIR: results).\n");
    return 0;
  }
  if (!args.positional().empty()) throw datasets::InputError(args.command(), "unexpected argument " + args.positional()[0]);
  const std::string dir = args.get_or("out", "results");
  std::error_code ec;
  std::filesystem::create_directories(dir, ec);
  if (!std::filesystem::is_directory(dir)) throw datasets::InputError(dir, "cannot create the output directory");

  const auto all = cases();
  const std::vector<std::string> tools = {"fill", "reduce", "intensify", "refine", "reduce-restore"};
  const int ks[] = {2, 8, 64};
  std::vector<Row> rows;
  std::size_t done = 0, total = all.size() * 2 * tools.size() * 3;
  for (const Case& c : all)
    for (engine::Policy pol : {engine::Policy::carry, engine::Policy::paper})
      for (const std::string& tool : tools)
        for (int k : ks) {
          rows.push_back(run(c, pol, tool, k));
          if (++done % 30 == 0 || done == total) std::fprintf(stderr, "stability: %zu/%zu runs\r", done, total);
        }
  std::fprintf(stderr, "\n");

  std::ostringstream csv;
  csv << "case,policy,tool,K,max_abs_error,bound,nan_count\n";
  char buf[256];
  for (const Row& r : rows) {
    std::snprintf(buf, sizeof buf, "%s,%s,%s,%d,%.9g,%.9g,%d\n", r.case_name.c_str(), r.policy.c_str(),
                  r.tool.c_str(), r.k, r.error, r.bound, r.nan_count);
    csv << buf;
  }
  datasets::write_file_atomically(dir + "/stability.csv", [&](std::ostream& o) { o << csv.str(); });

  // Summary: the worst error per case and policy, and where it breaks the bound.
  std::ostringstream md;
  md << "# Numerical stability of the virtual plane\n\n"
        "Generated by `harness/run stability --out results` (rows in `stability.csv`). Each case is one ray\n"
        "composited on a 1-pixel plane, then edited by one tool on its middle third; the pixel is\n"
        "compared with the exact front-to-back composite of the edited sequence (colours as the\n"
        "cells hold them, 8 bits). `bound` is the carry policy's: colour within the total variation\n"
        "of the colour along the ray over 2N, alpha within 1/2N (N = K x K cells).\n\n"
        "| case | what | carry: worst error / bound | paper: worst error | paper: runs over the bound |\n"
        "|---|---|---|---|---|\n";
  int carry_over = 0, nans = 0;
  for (const Case& c : all) {
    double carry_ratio = 0.0, paper_worst = 0.0;
    int paper_over = 0, paper_runs = 0;
    for (const Row& r : rows) {
      if (r.case_name != c.name) continue;
      nans += r.nan_count;
      if (r.policy == "carry") {
        carry_ratio = std::max(carry_ratio, r.error / r.bound);
        carry_over += r.error > r.bound + 1e-6;
      } else {
        paper_worst = std::max(paper_worst, r.error);
        paper_over += r.error > r.bound + 1e-6;
        ++paper_runs;
      }
    }
    std::snprintf(buf, sizeof buf, "| %s | %s | %.3f | %.4f | %d of %d |\n", c.name.c_str(), c.what.c_str(),
                  carry_ratio, paper_worst, paper_over, paper_runs);
    md << buf;
  }
  md << "\nCarry policy runs over its bound: " << carry_over << ". NaN or Inf in any pixel: " << nans << ".\n\n";
  // Where the paper's policy fails, in words, with its worst run per case.
  md << "Where the paper's policy fails (its worst run per case, pixel against exact):\n\n";
  for (const Case& c : all) {
    const Row* worst = nullptr;
    for (const Row& r : rows)
      if (r.case_name == c.name && r.policy == "paper" && r.error > r.bound + 1e-6 &&
          (!worst || r.error > worst->error))
        worst = &r;
    if (!worst) continue;
    std::snprintf(buf, sizeof buf, "* `%s`: off by %.4f (bound %.4f) after `%s` at K = %d.\n", c.name.c_str(),
                  worst->error, worst->bound, worst->tool.c_str(), worst->k);
    md << buf;
  }
  md << "\nA sample whose share vacant * O is below one cell gets nothing under the paper's policy,\n"
        "so thin media vanish (fog, long chains) and each sample's truncation accumulates\n"
        "along the ray (slabs, saturating); the carry policy keeps every count within half a\n"
        "cell of the exact one at every depth.\n";
  datasets::write_file_atomically(dir + "/stability.md", [&](std::ostream& o) { o << md.str(); });
  std::printf("stability: %zu rows, carry over bound: %d, nan: %d -> %s/stability.csv\n", rows.size(), carry_over,
              nans, dir.c_str());
  return carry_over == 0 && nans == 0 ? 0 : 1;
}

}  // namespace vplane::harness
