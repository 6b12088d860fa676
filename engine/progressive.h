// The progressive renderer: a coarse image at once from a level of the
// pyramid (samples 2^L steps apart, opacity corrected), then passes that
// take every pixel one level finer until level 0, a time budget or an error
// target. In a pass each pixel's coarse samples A are replaced by the finer
// level's samples B_1..B_m along A's segment through the renderer's own
// refinement: the virtual plane's newstp operator for vp (with the
// intensification or reduction it implies), node insertion for the sample
// buffer (what Ke and Chang built it for), and for exact a re-render of the
// whole level from scratch.
//
// Order (vp, sb): one queue over all pixels. Each batch takes the pixels
// with the largest error estimate one level finer, then estimates them
// again: the pixels of the region of interest first (until they reach
// level 0), then by the estimate, largest first (ties by pixel index). A
// pixel's estimate at level L is (2^L - 1) times the sum over its samples of
// the value range of the level-0 octree leaf the sample lies in times the
// share of the pixel the sample holds (for vp the cells it owns over K^2),
// plus the share the coarse ray left vacant times the range of the first
// visible level-0 leaf on the ray (thin parts the averaging lost): where the
// data vary and the sample shows, a coarse sample is wrong. So a
// detailed pixel may reach level 0 before a flat one leaves the first
// level; a level's pass is done when the last pixel reaches it. exact
// re-renders each level whole. After each batch the anytime log gets a point
// and the stop conditions are checked.
#pragma once

#include <algorithm>
#include <cstdint>
#include <functional>
#include <limits>
#include <optional>
#include <span>
#include <string>
#include <vector>

#include <glm/vec3.hpp>
#include <glm/vec4.hpp>

#include "engine/renderer.h"

namespace vplane::engine {

// How vp and sb refine after the first image (exact always renders whole
// levels): `pixels`, the default, takes whole pixels one level finer by the
// error estimate; `segments` takes each ray's front to level 0 segment by
// segment where the error bound (front_bound) says the image needs it,
// the first round (nearly every pixel) tile by tile in the order of the
// error estimate (pixel_estimate), largest first.
enum class Schedule : std::uint8_t { pixels, segments };

struct ProgressiveOptions {
  double budget_s = std::numeric_limits<double>::infinity();  // work time, s
  double target_rmse = 0.0;  // stop at or below this measured error (0 = off)
  std::optional<Region> roi;  // refined first in every pass
  int batches = 16;           // vp, sb: a batch is 1/batches of the covered pixels
  Schedule schedule = Schedule::pixels;
  // segments: leave a segment coarse where the octree proves it
  // homogeneous under the transfer function (see FrontBound).
  bool skip_homogeneous = true;
  // segments: before the bound's rounds, refine single segments out of
  // order by their estimated error per fine sample (SegmentEstimator),
  // largest first: fewer samples to each error level than the rounds alone
  // (scale 1: 0.95 of a level-0 render to rmse 0.01 against 1.22) and, since
  // the estimates' walk jumps empty space and divides once per ray, sooner
  // at the larger error levels (results/progressive/README.md). Its points
  // log no bound until the phase ends; false: the bound's rounds from the
  // start, a bound with every point.
  bool estimate_first = true;
};

struct AnytimePoint {
  double elapsed_s = 0.0;     // work time since the start (hooks excluded)
  std::uint64_t samples = 0;  // volume samples taken so far
  double rmse = std::numeric_limits<double>::quiet_NaN();  // from the error hook, NaN without one
  int level = 0;              // the coarsest level any covered pixel is at
  std::size_t refined = 0;    // pixel refinements (one level each) so far
  bool pass_end = false;      // the point at which `level` was reached
  // segments: the bound on the rmse against the exact level-0 image
  // (FrontBound over every pixel); NaN for the other schedules.
  double bound = std::numeric_limits<double>::quiet_NaN();
};

struct ProgressiveHooks {
  // Error of the renderer's current image (not timed); empty = none.
  std::function<double(const Renderer&)> error;
  // When every covered pixel has reached `level` (not timed).
  std::function<void(const Renderer&, int level)> pass_done;
  // Polled between batches: true stops the run (an interruption).
  std::function<bool()> stop;
  // After each point of the anytime log, with the image it describes (not
  // timed): what a viewer shows while the run goes on.
  std::function<void(const Renderer&, const AnytimePoint&)> point;
};

struct ProgressiveResult {
  std::vector<AnytimePoint> log;
  int level = 0;           // finest level every covered pixel reached
  std::string stopped_by;  // "level 0", "budget", "target", "interrupted"
  Counters counters;
  double estimate_s = 0.0;  // of elapsed, the time spent ordering pixels (bounding segments)
  // segments: coarse segments proved homogeneous (left coarse), and
  // segments refined (by the estimate phase: estimated).
  std::uint64_t homogeneous = 0, segments_refined = 0, segments_estimated = 0;
};

// Runs the schedule on a renderer made for the scene with state.base = the
// first level, nothing rendered yet (a base of 0 renders once). Throws
// std::invalid_argument for bad options.
ProgressiveResult run_progressive(Renderer& renderer, const ProgressiveOptions& options,
                                  const ProgressiveHooks& hooks = {});

// The error estimate of pixel (x, y) at its current level (see above);
// `scratch` is reused between calls.
double pixel_estimate(const Renderer& renderer, int x, int y, std::vector<Renderer::Contribution>& scratch);

// The adaptive schedule's bound for pixel (x, y): how far the renderer's
// image of the pixel can lie from the exact level-0 image, per channel.
//
// Behind the ray's fine front (Renderer::refine_fronts) the ray samples
// coarse segments of f = 2^L keys. For each, the octree gives the value
// range its f fine samples can read (the sampled range of the level-0
// leaves they fall in) and the range its coarse sample can read (the
// level-L leaf); the transfer function maps both to opacity and colour
// ranges (TransferFunction::range), shading to
// [colour x ambient, colour x (ambient + diffuse) + specular]. Replacing
// the segment, with everything in front of it fine, changes the pixel by at
// most e = T x (dc + da): T the most transmittance the fine ray can have in
// front of it (the structure's own over the fine front, then the least
// opacity each coarse segment's fine samples can composite to), dc and da
// the farthest the fine segment's premultiplied colour and opacity can lie
// from the coarse sample's. The bound is the sum of e over the segments
// (replacing them front to back telescopes to the fine image), what lies
// behind the walk (T x 2), both images' early termination and the
// renderer's rounding_bound. A segment is homogeneous when both ranges map
// to one opacity and colour, every value is the same (no gradient: no
// shading varies) and all f fine samples lie in the volume: its fine
// samples composite to its coarse sample up to rounding, e = 0.
//
// The walk stops where the most transmittance left is below 1e-4 (what
// lies behind then adds 2e-4 to the bound). FrontBounder classifies every
// leaf of the levels it reads once (ranges, opacities, shaded colours);
// a bound then costs a few leaf look-ups per segment.
//
// A second bound needs no octree: in front of the fine front both images
// hold the same samples, behind it each composites to at most the
// transmittance T_front left there, so they differ by at most T_front
// (the structure's own, exact). The pixel's bound is the smaller of the
// two, plus the slack; its refinable part, the smaller without the slack,
// is what the schedule ranks by. For a threshold tau the front goes to
// where the structure's transmittance falls below tau / 4
// (Renderer::key_below), a segment at least; with tau = 0, to the ray's
// end if any segment is not proved homogeneous (FrontBounder::until).
// What a coarse segment's fine samples are expected to look like, for the
// schedule's order (an estimate, not a bound). The volume is cut into
// cells of `cell`^3 voxels; a cell holds the mean over its voxels of the
// opacity a sample there has at level 0 and of that opacity times the
// shaded colour (the transfer function's colour lit by the headlight as
// Scene::sample lights it, the gradient from central differences of the
// voxels, the view along the camera's central direction). A segment's
// expected fine composite is that of its sample positions' cell means, and
// its estimated error the largest channel difference between that and its
// coarse sample, times the estimated transmittance in front of it. Cells in
// leaves the octree finds transparent are not visited. Built once per
// transfer function and camera: one pass over the visible voxels.
class SegmentEstimator {
 public:
  // Cells of `cell` voxels a side, rounded down to a power of two.
  // The means over one voxel in `stride`^3 of each cell.
  explicit SegmentEstimator(const Scene& scene, int cell = 4, int stride = 2);
  // The expected opacity-weighted colour (rgb) and opacity (a) of one
  // level-0 sample at world point p: its cell's means.
  const glm::vec4& at(const glm::dvec3& p) const {
    std::size_t i = 0, m = 1;
    for (int a = 0; a < 3; ++a) {
      const double u = std::clamp(p[a] * inv_spacing_[a] - 0.5, 0.0, hi_[a]);
      i += static_cast<std::size_t>(static_cast<std::int64_t>(u) >> shift_) * m;
      m *= static_cast<std::size_t>(cells_[a]);
    }
    return stats_[i];
  }
  // A ray's place in the cells, made once per ray (origin o, direction d,
  // step `step`): sample key i lies at cell coordinates u0 + i du, and the
  // division by du is made here, not per run.
  struct RayCells {
    double u0[3], du[3], inv[3];  // inv: 1 / du, 0 where the ray keeps its cell along the axis
  };
  RayCells ray_cells(const glm::dvec3& o, const glm::dvec3& d, double step) const {
    RayCells r{};
    for (int a = 0; a < 3; ++a) {
      r.u0[a] = (o[a] + d[a] * (0.5 * step)) * inv_spacing_[a] - 0.5;
      r.du[a] = d[a] * step * inv_spacing_[a];
      r.inv[a] = std::abs(r.du[a]) > 1e-12 ? 1.0 / r.du[a] : 0.0;
    }
    return r;
  }
  // The composite of the level-0 samples at keys [i0, i1] of a ray:
  // premultiplied rgb, alpha; and how many of them fall in cells that hold
  // something. Samples go in runs that share a cell (along each axis the
  // cell index is monotone, and the run ends at the nearest cell face),
  // each run composited at once.
  glm::vec4 composite(const RayCells& r, std::uint32_t i0, std::uint32_t i1, int& visible) const {
    glm::vec4 sum(0.0f);
    visible = 0;
    if (i1 < i0) return sum;
    const double side = double(std::int64_t(1) << shift_);
    float te = 1.0f;
    for (std::uint32_t i = i0; i <= i1;) {
      std::size_t c = 0, mul = 1;
      std::uint32_t run = i1 - i + 1;
      for (int a = 0; a < 3; ++a) {
        const double u = r.u0[a] + r.du[a] * double(i);
        const std::int64_t ca = static_cast<std::int64_t>(std::clamp(u, 0.0, hi_[a])) >> shift_;
        c += static_cast<std::size_t>(ca) * mul;
        mul *= static_cast<std::size_t>(cells_[a]);
        // Samples left in this cell along axis a (the clamped faces hold
        // the outermost cells: no face there; a sample on a face belongs
        // to the cell above it, as at() says): v >= 0 steps to the face,
        // rounded up going up, down plus one going down, by truncation
        // (std::ceil and std::floor are calls without SSE4.1: the ceil was
        // a quarter of the walk's own time).
        if (r.inv[a] > 0.0 && u < hi_[a]) {
          const double v = (double(ca + 1) * side - u) * r.inv[a];
          if (v < double(run)) {
            const auto n = static_cast<std::uint32_t>(v);
            run = std::max(1u, n + (double(n) < v ? 1u : 0u));
          }
        } else if (r.inv[a] < 0.0 && u > 0.0) {
          const double v = (double(ca) * side - u) * r.inv[a];
          if (v + 1.0 < double(run)) run = static_cast<std::uint32_t>(v) + 1u;
        }
      }
      const glm::vec4& m = stats_[c];
      if (m.a > 0.0f) {
        visible += static_cast<int>(run);
        // run samples of one cell: sum over j < run of (1 - a)^j, and (1 - a)^run.
        float keep = 1.0f, series = 0.0f;
        for (std::uint32_t j = 0; j < run; ++j) series += keep, keep *= 1.0f - m.a;
        sum += te * series * m;
        te *= keep;
      }
      i += run;
    }
    return sum;
  }
  // Voxels a cell has a side.
  int cell_side() const { return 1 << shift_; }
  // Whether composite() gives the same for a and b at every key range: the
  // same steps along every axis, the same start along those the rays move
  // on, the same cell along the others (parallel rays along an axis that
  // share a column of cells).
  bool same_cells(const RayCells& a, const RayCells& b) const {
    for (int x = 0; x < 3; ++x) {
      if (a.du[x] != b.du[x] || a.inv[x] != b.inv[x]) return false;
      if (a.du[x] != 0.0 ? a.u0[x] != b.u0[x] : cell(a.u0[x], x) != cell(b.u0[x], x)) return false;
    }
    return true;
  }

 private:
  std::int64_t cell(double u, int a) const { return static_cast<std::int64_t>(std::clamp(u, 0.0, hi_[a])) >> shift_; }
  int shift_;  // cells of 2^shift_ voxels a side
  std::int64_t cells_[3];
  double hi_[3];  // the last voxel index per axis
  glm::dvec3 inv_spacing_;
  std::vector<glm::vec4> stats_;
};
// The keys of the coarse segment [k, k + f) whose sample positions lie
// inside the ray's box: [i0, i1], n of them (0: none). What the bound, the
// estimates and the study take of a segment at the volume's faces.
struct SegmentKeys {
  std::uint32_t i0, i1, n;
};
SegmentKeys keys_in_box(const Ray& ray, double step, std::uint32_t k, std::uint32_t f);

struct SegmentEstimate {
  std::uint32_t key;  // the segment's first key
  float error;        // estimated change of the pixel if it is refined
  float cost;         // its fine samples outside empty cells (at least 1)
};

struct FrontBound {
  double bound = 0.0;         // on the pixel's error, every channel
  double refinable = 0.0;     // the part refinement can remove
  double largest = 0.0;       // the largest e of a segment
  std::uint32_t homogeneous = 0;  // segments proved homogeneous
};
class FrontBounder {
 public:
  // For a scene under its present transfer function and shading, for
  // pixels at `level` (the state's base).
  FrontBounder(const Scene& scene, int level);
  // The bound of pixel (x, y) of `renderer` (a renderer of the same scene
  // whose pixel is at the bounder's level).
  FrontBound bound(const Renderer& renderer, int x, int y, bool skip_homogeneous = true) const;
  // Appends to `out` an estimate for each coarse segment of pixel (x, y)
  // behind its front (SegmentEstimator), front to back, while the
  // estimated transmittance in front is at least 1e-3: those whose
  // estimated error exceeds 1e-6, none the bound proves homogeneous.
  void estimates(const Renderer& renderer, int x, int y, bool skip_homogeneous, const SegmentEstimator& est,
                 std::vector<SegmentEstimate>& out) const;
  // The same for a group of pixels (indices y * width + x), into outs[i]
  // for pixels[i]: pixels whose rays meet the estimator's cells alike
  // (SegmentEstimator::same_cells: parallel rays along an axis in one
  // column of cells) and start alike share one walk of the cells, then each
  // pixel's stored samples are scored against it. What each pixel gets is
  // what estimates() gives it alone, bit for bit; the walk, its expected
  // composites and its jumps over empty space are made once per group
  // (a 4 x 4 group at 4-voxel cells: 16 times fewer). Returns the walks made.
  std::size_t estimates(const Renderer& renderer, std::span<const std::uint32_t> pixels, bool skip_homogeneous,
                        const SegmentEstimator& est, std::vector<std::vector<SegmentEstimate>>& outs) const;
  // The front for threshold tau of a pixel whose bound is fb (no walk).
  std::uint32_t until(const Renderer& renderer, int x, int y, const FrontBound& fb, double tau) const;
  // Where a pixel's walk of the cells starts (ok: it has one).
  struct Start {
    Ray ray;
    SegmentEstimator::RayCells cells{};
    std::uint32_t k0 = 0, f = 0;  // the first segment's key, keys a segment
    double t = 0.0;               // the structure's transmittance at the front
    bool ok = false;
  };
  // A segment the walk visits, with what its fine samples are expected to
  // composite to and the expected transmittance in front of it.
  struct Visit {
    std::uint32_t k, i0, i1, n_in;  // keys_in_box
    int visible;
    glm::dvec4 expect;
    double t_here;
  };
  struct Leaf {
    float lo, hi;             // sampled value range
    bool unknown, constant;   // a non-finite voxel; one opacity and colour
    double a_lo, a_hi;        // a sample's opacity at the level's spacing
    double f_lo, f_hi;        // the composite of a whole coarse segment's fine samples at a_lo, a_hi
    glm::dvec3 c_lo, c_hi;    // its shaded colour
  };

 private:
  Start start(const Renderer& renderer, int x, int y, const SegmentEstimator& est) const;
  bool shares(const Start& a, const Start& b, const SegmentEstimator& est) const;
  // The segments from s.k0 on while the expected transmittance is at least
  // the floor, jumping empty space up to the next of `stored` (ascending keys
  // of the stored coarse samples of every pixel sharing the walk).
  void walk_cells(const Start& s, std::span<const std::uint32_t> stored, const SegmentEstimator& est,
                  std::vector<Visit>& out) const;
  // Pixel (x, y)'s estimates from a walk it shares, against its own stored
  // samples `cs`.
  void score(const Renderer& renderer, int x, int y, const Start& s, std::span<const Visit> visits,
             std::span<const Renderer::Contribution> cs, bool skip_homogeneous, std::vector<SegmentEstimate>& out) const;
  const Scene& scene_;
  int level_;
  std::vector<Leaf> fine_, coarse_;  // level 0 and level_, by leaf index
};
// One bound, with a bounder made for it: it classifies every leaf of two
// levels, so it is for one-off queries (tests); a schedule keeps one
// FrontBounder for all its pixels.
FrontBound front_bound(const Renderer& renderer, int x, int y, bool skip_homogeneous = true);

}  // namespace vplane::engine
