#include "harness/progressive_study.h"

#include <algorithm>
#include <cmath>
#include <cstdio>
#include <filesystem>
#include <sstream>

#include <tbb/parallel_for.h>

#include "datasets/atomic_file.h"
#include "engine/progressive.h"
#include "engine/renderer.h"

namespace vplane::harness {

namespace {

// One coarse segment of a pixel: premultiplied rgba of its coarse sample
// and of its fine samples composited, and its fine samples' cost.
struct Seg {
  double c[4] = {0, 0, 0, 0}, f[4] = {0, 0, 0, 0};
  double cost = 0.0;
  std::uint32_t key = 0;
};
struct Pixel {
  int x = 0, y = 0;
  std::vector<Seg> segs;
  double truth[4] = {0, 0, 0, 0};
};
// A pixel's squared error (over rgba) with the segments marked fine at
// level 0 and the others coarse, stopping as the reference stops.
double error_of(const Pixel& p, const std::vector<char>& fine, double stop) {
  double acc[4] = {0, 0, 0, 0}, t = 1.0;
  for (std::size_t k = 0; k < p.segs.size() && t >= stop; ++k) {
    const double* s = fine[k] ? p.segs[k].f : p.segs[k].c;
    for (int i = 0; i < 4; ++i) acc[i] += t * s[i];
    t *= 1.0 - s[3];
  }
  double e = 0.0;
  for (int i = 0; i < 4; ++i) e += (acc[i] - p.truth[i]) * (acc[i] - p.truth[i]);
  return e;
}
struct Point {
  double cost, err;
};
// The least total cost of one point per pixel with a total error at most
// `budget`, over the lower convex hull of each pixel's points (a Lagrangian
// search); infinity when even the last points do not reach it.
double least_cost(const std::vector<std::vector<Point>>& curves, double budget) {
  auto run = [&](double lam, double& err, double& cost) {
    err = cost = 0.0;
    for (const auto& c : curves) {
      const Point* b = &c[0];
      for (const Point& p : c)
        if (p.err + lam * p.cost < b->err + lam * b->cost) b = &p;
      err += b->err;
      cost += b->cost;
    }
  };
  double lo = 0.0, hi = 1.0, e = 0.0, c = 0.0;
  run(lo, e, c);
  if (e > budget) return std::numeric_limits<double>::infinity();
  // A multiplier large enough that the budget is no longer met (or the
  // cheapest points are).
  for (run(hi, e, c); e <= budget && hi < 1e30; run(hi, e, c)) hi *= 16.0;
  for (int it = 0; it < 80; ++it) {
    const double m = 0.5 * (lo + hi);
    run(m, e, c);
    (e > budget ? hi : lo) = m;
  }
  run(lo, e, c);
  return c;
}

}  // namespace

void write_progressive_study(const engine::Scene& scene, int top, const std::vector<glm::vec4>& truth, double target,
                             const std::string& dir, const RunInfo& info) {
  namespace fs = std::filesystem;
  const int w = scene.width(), h = scene.height();
  const auto f = static_cast<std::uint32_t>(scene.factor(top));
  engine::SceneState s0, sc;
  sc.base = top;
  engine::Counters c0, ct;
  {
    auto r0 = engine::make_renderer(engine::Method::exact, scene, s0);
    auto rt = engine::make_renderer(engine::Method::exact, scene, sc);
    r0->render(c0);
    rt->render(ct);
  }
  const double n0 = double(c0.samples), n_first = double(ct.samples);
  std::fprintf(stderr, "progressive study: level-0 render %.0f samples, level-%d image %.0f\n", n0, top, n_first);
  // Every covered pixel's segments: the fine samples of each once (no
  // termination), the coarse ones of the first image.
  std::vector<Pixel> pixels;
  for (int y = 0; y < h; ++y)
    for (int x = 0; x < w; ++x)
      if (scene.covers(x, y)) pixels.push_back({x, y, {}, {}});
  tbb::parallel_for(std::size_t(0), pixels.size(), [&](std::size_t i) {
    Pixel& p = pixels[i];
    std::vector<engine::Sample> fs, cs;
    engine::Counters wc;
    scene.walk_range(s0, p.x, p.y, 0, UINT32_MAX, fs, wc);
    scene.walk_range(sc, p.x, p.y, 0, UINT32_MAX, cs, wc);
    const std::uint32_t first = scene.first_key(p.x, p.y);
    std::uint32_t end = first;
    for (const auto& s : fs) end = std::max(end, s.id / f * f + f);
    for (const auto& s : cs) end = std::max(end, s.id / f * f + f);
    p.segs.resize((end - first) / f);
    std::vector<double> t(p.segs.size(), 1.0);
    for (std::size_t k = 0; k < p.segs.size(); ++k) p.segs[k].key = first + static_cast<std::uint32_t>(k) * f;
    for (const auto& s : fs) {
      const std::size_t k = (s.id - first) / f;
      for (int c = 0; c < 3; ++c) p.segs[k].f[c] += t[k] * s.opacity * s.colour[c];
      p.segs[k].f[3] += t[k] * s.opacity;
      t[k] *= 1.0 - s.opacity;
    }
    for (const auto& s : cs) {
      Seg& g = p.segs[(s.id - first) / f];
      for (int c = 0; c < 3; ++c) g.c[c] = s.opacity * s.colour[c];
      g.c[3] = s.opacity;
    }
    for (Seg& g : p.segs) {
      std::vector<engine::Sample> tmp;
      engine::Counters sc2;
      scene.walk_range(s0, p.x, p.y, g.key, g.key + f, tmp, sc2);
      g.cost = double(sc2.samples);
    }
    const glm::vec4& tr = truth[static_cast<std::size_t>(p.y) * w + p.x];
    for (int c = 0; c < 4; ++c) p.truth[c] = tr[c];
  });
  const double stop = scene.options().termination;
  const double budget = target * target * 4.0 * double(w) * h;
  std::fprintf(stderr, "progressive study: %zu pixels, their segments taken\n", pixels.size());

  struct Row {
    std::string selection, knows;
    double fine;
  };
  std::vector<Row> rows;
  // Best prefixes (fronts), best whole pixels, greedy sets of segments, all
  // with every segment's error known.
  {
    std::vector<std::vector<Point>> prefix(pixels.size()), whole(pixels.size()), sets(pixels.size());
    const bool greedy = std::all_of(pixels.begin(), pixels.end(), [](const Pixel& p) { return p.segs.size() <= 48; });
    tbb::parallel_for(std::size_t(0), pixels.size(), [&](std::size_t i) {
      const Pixel& p = pixels[i];
      const std::size_t n = p.segs.size();
      std::vector<char> fine(n, 0);
      double cost = 0.0;
      prefix[i].push_back({0.0, error_of(p, fine, stop)});
      for (std::size_t k = 0; k < n; ++k) {
        fine[k] = 1;
        cost += p.segs[k].cost;
        prefix[i].push_back({cost, error_of(p, fine, stop)});
      }
      whole[i] = {prefix[i].front(), prefix[i].back()};
      if (!greedy) return;
      // Add the segment that removes the most error per sample, again and again.
      std::fill(fine.begin(), fine.end(), 0);
      cost = 0.0;
      double e = prefix[i][0].err;
      sets[i].push_back({0.0, e});
      for (;;) {
        int best = -1;
        double best_rate = 0.0, best_e = e;
        for (std::size_t k = 0; k < n; ++k)
          if (!fine[k]) {
            fine[k] = 1;
            const double e2 = error_of(p, fine, stop);
            fine[k] = 0;
            const double rate = (e - e2) / std::max(1.0, p.segs[k].cost);
            if (best < 0 || rate > best_rate) best = static_cast<int>(k), best_rate = rate, best_e = e2;
          }
        if (best < 0) break;
        fine[static_cast<std::size_t>(best)] = 1;
        cost += p.segs[static_cast<std::size_t>(best)].cost;
        e = best_e;
        sets[i].push_back({cost, e});
      }
    });
    rows.push_back({"fronts (prefixes): each pixel's best", "every segment's error", least_cost(prefix, budget)});
    rows.push_back({"whole pixels: the best set", "every pixel's error", least_cost(whole, budget)});
    if (greedy)
      rows.push_back({"single segments: greedy by error per sample", "every segment's error", least_cost(sets, budget)});
  }
  // Rules: fronts to where the fine transmittance falls below theta.
  for (double theta : {0.25, 0.125, 0.0625}) {
    double cost = 0.0, err = 0.0;
    for (const Pixel& p : pixels) {
      std::vector<char> fine(p.segs.size(), 0);
      double t = 1.0;
      for (std::size_t k = 0; k < p.segs.size() && t >= theta; ++k) {
        fine[k] = 1;
        cost += p.segs[k].cost;
        t *= 1.0 - p.segs[k].f[3];
      }
      err += error_of(p, fine, stop);
    }
    char name[96];
    std::snprintf(name, sizeof name, "every front to a fine transmittance below %g (rmse %.4f)", theta,
                  std::sqrt(err / (4.0 * double(w) * h)));
    rows.push_back({name, "the fine samples", err <= budget ? cost : std::numeric_limits<double>::infinity()});
  }
  // Estimates: single segments above a threshold of estimated error per
  // sample (the estimate schedule's order), the threshold the least that
  // reaches the target.
  auto by_threshold = [&](const std::vector<std::vector<double>>& est) {
    double best = std::numeric_limits<double>::infinity();
    for (double r = 1e-10; r < 1.0; r *= 1.15) {
      double cost = 0.0, err = 0.0;
      for (std::size_t i = 0; i < pixels.size(); ++i) {
        const Pixel& p = pixels[i];
        std::vector<char> fine(p.segs.size(), 0);
        for (std::size_t k = 0; k < p.segs.size(); ++k)
          if (est[i][k] >= r * std::max(1.0, p.segs[k].cost)) fine[k] = 1, cost += p.segs[k].cost;
        err += error_of(p, fine, stop);
      }
      if (err <= budget) best = std::min(best, cost);
    }
    return best;
  };
  {
    // Each segment's own error, weighted by the fine transmittance in front.
    std::vector<std::vector<double>> known(pixels.size());
    for (std::size_t i = 0; i < pixels.size(); ++i) {
      double t = 1.0;
      for (const Seg& g : pixels[i].segs) {
        double d = 0.0;
        for (int c = 0; c < 4; ++c) d = std::max(d, std::abs(g.f[c] - g.c[c]));
        known[i].push_back(t * d);
        t *= 1.0 - g.f[3];
      }
    }
    rows.push_back({"single segments by their own error per sample", "every segment's error", by_threshold(known)});
  }
  for (const auto& [cell, stride] : std::vector<std::pair<int, int>>{{4, 2}, {4, 1}, {8, 2}, {8, 1}}) {
    const engine::SegmentEstimator est(scene, cell, stride);
    std::vector<std::vector<double>> e(pixels.size());
    for (std::size_t i = 0; i < pixels.size(); ++i) {
      const Pixel& p = pixels[i];
      const engine::Ray ray = scene.camera().ray(p.x, p.y);
      double t = 1.0;
      const double step = scene.step_world();
      const engine::SegmentEstimator::RayCells cells = est.ray_cells(ray.origin, ray.dir, step);
      for (const Seg& g : p.segs) {
        // The segment's keys inside the ray's box, as the schedule takes them.
        const engine::SegmentKeys in = engine::keys_in_box(ray, step, g.key, f);
        int visible = 0;
        const glm::vec4 m = in.n ? est.composite(cells, in.i0, in.i1, visible) : glm::vec4(0.0f);
        double d = 0.0;
        for (int c = 0; c < 4; ++c) d = std::max(d, std::abs(double(m[c]) - g.c[c]));
        e[i].push_back(t * d);
        t *= 1.0 - double(m.a);
      }
    }
    char name[96];
    std::snprintf(name, sizeof name, "single segments by estimated error per sample (cells %d^3; 1 voxel in %d^3)", cell,
                  stride);
    rows.push_back({name, "the cell means", by_threshold(e)});
    std::fprintf(stderr, "progressive study: estimator, cells %d, stride %d\n", cell, stride);
  }

  // Output.
  std::ostringstream csv, md;
  csv << info.csv_comment();
  csv << "# target rmse " << target << ", level-0 render " << format_number(n0) << " samples, first image (level " << top
      << ") " << format_number(n_first) << "\n";
  // No commas inside the quoted names: a plain split reads it.
  csv << "selection,knows,fine_samples,total_samples,total_over_level0\n";
  md << "# Progressive study: how few samples reach rmse " << format_number(target, 3) << "\n\n"
     << info.markdown_line() << "\n\n"
     << "Every coarse segment's fine samples taken once (untimed): each row is the fine samples a selection of "
        "segments to refine needs before the image's rmse against the exact level-0 image is at most the target, "
        "and the total with the first image's " << format_number(n_first) << " samples (level " << top
     << ") against one level-0 render (" << format_number(n0) << "). Errors are those of the composite of the "
        "chosen fine and coarse segments, the reference's early termination applied. Made by `vplane progressive "
        "--study`.\n\n"
     << "| selection | knows | fine samples | total / level-0 render |\n|---|---|---:|---:|\n";
  for (const Row& r : rows) {
    const double total = r.fine + n_first;
    // Not reached: empty fields.
    const bool reached = std::isfinite(r.fine);
    csv << '"' << r.selection << "\",\"" << r.knows << "\"," << (reached ? format_number(r.fine) : "") << ','
        << (reached ? format_number(total) : "") << ',' << (reached ? format_number(total / n0, 4) : "") << "\n";
    md << "| " << r.selection << " | " << r.knows << " | "
       << (std::isfinite(r.fine) ? format_number(r.fine, 7) : std::string("not reached")) << " | "
       << (std::isfinite(total) ? format_number(total / n0, 3) : std::string("-")) << " |\n";
  }
  datasets::write_file_atomically((fs::path(dir) / "study.csv").string(), [&](std::ostream& o) { o << csv.str(); });
  datasets::write_file_atomically((fs::path(dir) / "study.md").string(), [&](std::ostream& o) { o << md.str(); });
}

}  // namespace vplane::harness
