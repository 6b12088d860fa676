// The sampler every renderer shares, so that differences between renderers
// come from their data structures alone. A Scene is the constant part (the
// camera, the volume at each level of detail, the transfer function, shading
// and the early-termination threshold); a SceneState is what the user has
// done to it (which level the image started from, the opacity edits and the
// refinements, in order). Walking a ray through a scene in a state gives its
// classified, shaded samples front to back; each renderer composites them its
// own way.
//
// Depth keys. Along every ray the finest sample step S (scene option `step`,
// in voxels) cuts depth into segments [j S, (j + 1) S), j = 0, 1, ... from the
// camera's t = 0. A level with factor f samples once per f segments, at the
// centre of [k f S, (k + 1) f S), and that sample's depth key is k f. A
// refinement replaces a coarse sample (key k f) by the finer level's samples
// of the same span (keys k f ... k f + f - 1), so keys stay strictly
// increasing along a ray whatever has been refined.
#pragma once

#include <algorithm>
#include <bitset>
#include <cstdint>
#include <memory>
#include <array>
#include <span>
#include <string>
#include <vector>

#include "datasets/transfer_function.h"
#include "datasets/volume.h"
#include "engine/camera.h"
#include "engine/compositor.h"
#include "engine/gradient_bricks.h"
#include "engine/sample.h"
#include "octree/octree.h"

namespace vplane::engine {

struct ShadingOptions {
  bool enabled = true;
  float ambient = 0.35f, diffuse = 0.65f, specular = 0.25f, shininess = 24.0f;
};

struct SceneOptions {
  ShadingOptions shading;
  // A ray stops after the sample that brings its transmittance below this;
  // explicit and reported, 0 disables early termination.
  double termination = 1e-4;
  double step = 1.0;  // finest sample step, in voxels (Camera::voxel())
  int brick = 8;      // octree leaves for empty-space skipping, in voxels of each level; 0 = no skipping
  // Shading reads gradients precomputed in the visible leaves
  // (engine/gradient_bricks.h) rather than six trilinear lookups per
  // sample; the same gradients to float rounding. Needs skipping (brick > 0).
  bool gradient_bricks = true;
};

// One level of detail: a volume covering the same box as the others, and
// the number of finest steps between its samples (1 for the full data).
struct LevelSpec {
  std::shared_ptr<const datasets::Volume> volume;
  int factor = 1;
  std::string name;  // "full", "z/2", ... for reports
  // This level's octree leaf in its own voxels (0: SceneOptions::brick). A
  // pyramid level 2^L coarser skips empty space as finely as level 0 with
  // leaves of brick / 2^L voxels.
  int leaf = 0;
};

// Counters every renderer, render and edit reports (summed over pixels).
struct Counters {
  std::uint64_t samples = 0;        // volume samples taken (positions interpolated and classified)
  std::uint64_t composited = 0;     // non-transparent samples handed to a compositor
  std::uint64_t skipped = 0;        // positions passed over in transparent bricks
  std::uint64_t terminated = 0;     // rays stopped by early termination
  std::uint64_t continued = 0;      // rays continued past their recorded end
  std::uint64_t pixels = 0;         // pixels an edit changed or recomposited
  std::uint64_t cells_written = 0;  // virtual-plane cells that changed owner
  std::uint64_t nodes_visited = 0;  // sample-buffer nodes read or written
  Counters& operator+=(const Counters& o);
};

// A pixel rectangle [x0, x1) x [y0, y1), with an optional mask over the
// whole image (non-zero = selected).
struct Region {
  int x0 = 0, y0 = 0, x1 = 0, y1 = 0;
  std::shared_ptr<const std::vector<std::uint8_t>> mask;
  bool contains(int x, int y, int width) const {
    if (x < x0 || x >= x1 || y < y0 || y >= y1) return false;
    return !mask || (*mask)[static_cast<std::size_t>(y) * width + x] != 0;
  }
};

// Reduction (factor < 1) or intensification (factor > 1) of the samples of
// some classes (none = all) inside a region and a depth-key range [key_lo,
// key_hi): O' = min(1, factor * O).
struct OpacityEdit {
  Region region;
  std::bitset<256> classes;
  std::uint32_t key_lo = 0, key_hi = UINT32_MAX;
  double factor = 1.0;
  // A sample of a pixel the region covers.
  bool selects_sample(std::uint8_t class_id, std::uint32_t key) const {
    return key >= key_lo && key < key_hi && (classes.none() || classes.test(class_id));
  }
  bool selects(int x, int y, int width, std::uint8_t class_id, std::uint32_t key) const {
    return selects_sample(class_id, key) && region.contains(x, y, width);
  }
  // The opacity o of a selected sample after the edit, rounded to float.
  double apply(double o) const { return static_cast<float>(std::min(1.0, factor * o)); }
};

// Segments whose key lies in [key_lo, key_hi), in the region, sampled at a
// coarser level than `level` are sampled at `level` from now on.
struct Refinement {
  Region region;
  std::uint32_t key_lo = 0, key_hi = UINT32_MAX;
  int level = 0;
};

// Which samples a walk hands out: the visible ones (what the compositors
// and the virtual plane need), or every position along the ray, transparent
// ones as zero-opacity samples of class `no_class` (the sample buffer as
// Ke and Chang and the paper built it: a node for every sample).
enum class Keep : std::uint8_t { visible, all };
inline constexpr std::uint8_t no_class = 255;

struct SceneState {
  int base = 0;  // the level the initial image samples
  // Per pixel (row-major), the level its whole ray samples, replacing
  // `base`; empty = `base` everywhere. What a progressive schedule refines
  // pixel by pixel (the same as one full-depth refinement per pixel, kept
  // as a table so that a lookup stays O(1)).
  std::vector<std::uint8_t> pixel_levels;
  // Per pixel (row-major), the keys below which its ray samples level 0
  // (the full data) whatever its level: the front of the ray that the
  // adaptive progressive schedule has refined, a multiple of the coarsest
  // level's factor; empty = 0 everywhere.
  std::vector<std::uint32_t> fine_until;
  // Per pixel, coarse segments behind the front that sample level 0 too
  // (the segments the adaptive schedule refined out of order): bit b of
  // pixel p's `fine_words` words in fine_bits stands for the segment of
  // the coarsest level's factor F with keys [fine_base[p] + b F, ... + F),
  // fine_base[p] the first such segment of p's ray (Scene::first_key).
  // Empty = none (Scene::fine_at).
  std::vector<std::uint32_t> fine_base;
  std::vector<std::uint64_t> fine_bits;
  int fine_words = 0;
  std::vector<OpacityEdit> edits;
  std::vector<Refinement> refinements;
};

// Where a ray stopped: the key of the next segment it would sample, and
// whether it stopped because of early termination (it can be continued from
// `next`) or because it left the volume (or never met it).
struct RayEnd {
  std::uint32_t next = 0;
  bool terminated = false;
};

class Scene {
 public:
  // levels[0] must be the full data with factor 1; every later factor must
  // be a multiple of the one before. Throws std::invalid_argument.
  Scene(Camera camera, std::vector<LevelSpec> levels, datasets::TransferFunction tf, SceneOptions options);

  const Camera& camera() const { return camera_; }
  int width() const { return camera_.width(); }
  int height() const { return camera_.height(); }
  const SceneOptions& options() const { return options_; }
  const datasets::TransferFunction& tf() const { return tf_; }
  int levels() const { return static_cast<int>(levels_.size()); }
  int factor(int level) const { return levels_.at(static_cast<std::size_t>(level)).spec.factor; }
  const LevelSpec& level(int l) const { return levels_.at(static_cast<std::size_t>(l)).spec; }
  // Fraction of each level's octree leaves that are transparent under the TF.
  double transparent_bricks(int level) const;
  // The octree over a level (null when skipping is off).
  const octree::Octree* tree(int level) const { return levels_.at(static_cast<std::size_t>(level)).tree.get(); }
  // A new transfer function: the octrees are reclassified (not rebuilt),
  // and the next render of any renderer uses it everywhere. Renderers keep
  // what they stored until they render again.
  void set_transfer_function(datasets::TransferFunction tf);
  // Whether pixel (x, y)'s ray meets the volume's box.
  bool covers(int x, int y) const { return camera_.ray(x, y).hits(); }
  // World position of the sample with depth key `key` at `level` on pixel
  // (x, y)'s ray (the centre of its segment).
  glm::dvec3 sample_point(int x, int y, std::uint32_t key, int level) const {
    return sample_point(camera_.ray(x, y), key, level);
  }
  glm::dvec3 sample_point(const Ray& ray, std::uint32_t key, int level) const {
    return ray.origin + ray.dir * ((double(key) + 0.5 * factor(level)) * step_world_);
  }
  // Region query along one ray: false only if no sample of pixel (x, y)
  // with a key in [key_lo, key_hi), at any level, can be of one of the
  // edit's classes (the octrees' class presence); true when the edit
  // selects every class. What lets a selective edit pass over pixels whose
  // ray never meets the selected class.
  bool may_select(int x, int y, const std::bitset<256>& classes, std::uint32_t key_lo, std::uint32_t key_hi) const;
  // The level pixel (x, y) starts from in `state`.
  int pixel_level(const SceneState& state, int x, int y) const {
    return state.pixel_levels.empty() ? state.base
                                      : state.pixel_levels[static_cast<std::size_t>(y) * width() + x];
  }
  // The keys below which pixel (x, y) samples level 0 (SceneState::fine_until).
  std::uint32_t fine_until(const SceneState& state, int x, int y) const {
    return state.fine_until.empty() ? 0 : state.fine_until[static_cast<std::size_t>(y) * width() + x];
  }
  // Whether key j of pixel (x, y) samples level 0 by the state's front or
  // its refined segments (SceneState::fine_bits).
  bool fine_at(const SceneState& state, int x, int y, std::uint32_t j) const {
    if (j < fine_until(state, x, y)) return true;
    if (state.fine_bits.empty()) return false;
    const std::size_t p = static_cast<std::size_t>(y) * width() + x;
    return segment_bit(state.fine_bits.data() + p * static_cast<std::size_t>(state.fine_words), state.fine_words,
                       state.fine_base[p], j);
  }
  // Pixel (x, y)'s words of refined-segment bits when any is set, else null.
  const std::uint64_t* fine_bits(const SceneState& state, int x, int y) const {
    if (state.fine_bits.empty()) return nullptr;
    const std::uint64_t* b =
        state.fine_bits.data() + (static_cast<std::size_t>(y) * width() + x) * static_cast<std::size_t>(state.fine_words);
    return std::any_of(b, b + state.fine_words, [](std::uint64_t v) { return v != 0; }) ? b : nullptr;
  }
  // The first key of the coarsest level's segment holding pixel (x, y)'s
  // first sample; 0 for a ray that misses the volume.
  std::uint32_t first_key(int x, int y) const;
  // Words a pixel's refined-segment bits take (SceneState::fine_words):
  // enough for every coarsest-level segment a ray can have in the box.
  int segment_words() const { return segment_words_; }
  // Bit (j - base) / F of `words` words (F the coarsest level's factor);
  // false outside them.
  bool segment_bit(const std::uint64_t* bits, int words, std::uint32_t base, std::uint32_t j) const {
    if (j < base) return false;
    const std::uint32_t b = (j - base) / factors_[static_cast<std::size_t>(levels() - 1)];
    return b < 64u * static_cast<std::uint32_t>(words) && (bits[b >> 6] >> (b & 63) & 1);
  }
  // Classification and shading of level `level` at world point p, lit and
  // seen along `dir` (as a ray sample is): false when transparent. The
  // opacity is the transfer function's, for its unit distance, not
  // corrected for any spacing (splatting scales it by each footprint).
  bool classify(int level, const glm::dvec3& p, const glm::dvec3& dir, Sample& s) const;
  // The world length of one finest sample step (options().step voxels).
  double step_world() const { return step_world_; }
  // A level's sample step over the transfer function's unit distance (what
  // its opacities are corrected by).
  double opacity_ratio(int level) const { return levels_.at(static_cast<std::size_t>(level)).opacity_ratio; }
  // Bytes and build seconds of the gradient bricks over all levels (0
  // when shading or skipping is off).
  std::size_t brick_bytes() const;
  double brick_seconds() const;
  // The sampler's two gradients at world point p of a level: from the
  // bricks (false when p takes the six-lookup path) and the six-lookup
  // central differences. For tests of their agreement.
  bool brick_gradient(int level, const glm::dvec3& p, glm::dvec3& g) const;
  glm::dvec3 central_gradient(int level, const glm::dvec3& p) const {
    return gradient(levels_.at(static_cast<std::size_t>(level)), p);
  }
  // log(termination), -inf when disabled.
  double stop_log_t() const { return stop_; }

  // The ray of pixel (x, y) from key `from` (0 = its start) on, with the
  // transmittance so far exp(log_t): appends its non-transparent samples to
  // `out` and stops after the one that brings the transmittance below the
  // termination threshold. Samples carry their edited opacities.
  RayEnd walk(const SceneState& state, int x, int y, std::uint32_t from, double log_t, std::vector<Sample>& out,
              Counters& counters, Keep keep = Keep::visible) const;
  // The same for the virtual plane: the transmittance so far is t, and is
  // multiplied as the plane multiplies it (engine::absorb of the float
  // opacity, no log1p), so that a walk stopping after the sample that
  // brings it below `stop_t` stops exactly where the plane's count says so
  // (stop_t = CarryTable::full_below(): where its net is full).
  RayEnd walk_to(const SceneState& state, int x, int y, std::uint32_t from, double t, double stop_t,
                 std::vector<Sample>& out, Counters& counters) const;
  // walk() from the ray's start, each sample added to `c` as it is taken
  // (the same image as compositing walk()'s list, bit for bit; no list).
  RayEnd walk_composite(const SceneState& state, int x, int y, ExactCompositor& c, Counters& counters) const;
  // The samples of the segments with keys in [lo, hi), no termination.
  void walk_range(const SceneState& state, int x, int y, std::uint32_t lo, std::uint32_t hi,
                  std::vector<Sample>& out, Counters& counters, Keep keep = Keep::visible) const;
  // The level and key of the segment containing key j for pixel (x, y).
  struct Segment {
    std::uint32_t key;
    int level;
  };
  Segment segment(const SceneState& state, int x, int y, std::uint32_t j) const;
  // Trilinear value of a level at world point p (clamped at the faces).
  float interpolate(int level, const glm::dvec3& p) const {
    return value(levels_.at(static_cast<std::size_t>(level)), p);
  }
  // Opacity of a sample after the state's edits, in order, rounded to
  // float after each (what the structures store).
  double edited_opacity(const SceneState& state, int x, int y, std::uint8_t class_id, std::uint32_t key,
                        double opacity) const;

 private:
  struct Level {
    LevelSpec spec;
    const datasets::Volume* volume;
    glm::dvec3 spacing, inv_spacing;
    double opacity_ratio;  // sample step over the TF's unit distance
    std::shared_ptr<octree::Octree> tree;  // empty-space skipping
    // Values and gradients of the visible leaves (shading on, skipping on).
    std::shared_ptr<const GradientBricks> bricks;
    double u_hi[3];  // the fast path's u = p / spacing - 0.5 stays in [1, u_hi] per axis
  };
  static constexpr std::size_t max_levels = 17;

  // Walks segments of keys [from, hi) front to back from transmittance t,
  // stopping after the sample that brings it below `stop_t` (0: no early
  // stop). The shared body of walk, walk_to, walk_composite and walk_range.
  template <class Sink>
  RayEnd march(const SceneState& state, int x, int y, std::uint32_t from, std::uint32_t hi, double t,
               double stop_t, Keep keep, Sink& sink, Counters& counters) const;
  // ratio > 0: the opacity corrected for that spacing ratio; 0: as the
  // transfer function gives it.
  bool sample(const Level& lv, const glm::dvec3& p, const glm::dvec3& dir, Sample& s, double ratio) const;
  // Where a run of samples along one ray (march) stands in the bricks: the
  // brick it looked up last, and whether the whole run lies inside the
  // bricks' bounds (then no sample tests them).
  struct BrickRun {
    std::int64_t bx = -1, by = -1, bz = -1;
    const float* base = nullptr;
    bool inside = false;
  };
  // The classification and shading of a value v whose gradient (called
  // only when needed) is gradient_at(); false if transparent.
  template <class Gradient>
  bool shade(float v, Gradient&& gradient_at, const glm::dvec3& dir, Sample& s, double ratio) const;
  // sample(), inlined where it is called; `run` (or null) as above.
  bool sample_at(const Level& lv, const glm::dvec3& p, const glm::dvec3& dir, Sample& s, double ratio,
                 BrickRun* run) const;
  float value(const Level& lv, const glm::dvec3& p) const;
  // Central differences of the trilinear field at p (six lookups).
  glm::dvec3 gradient(const Level& lv, const glm::dvec3& p) const;
  // Value and gradient at p from the level's bricks (one lookup of 8
  // corners); false when p has no brick or lies within a voxel of a face.
  bool brick_sample(const Level& lv, const glm::dvec3& p, float vg[4], BrickRun* run) const;
  // Whether u = p / spacing - 0.5 lies inside [1, u_hi] on every axis, where
  // the six lookups never clamp (false for NaN).
  static bool in_brick_bounds(const Level& lv, const glm::dvec3& u) {
    return u.x >= 1.0 && u.y >= 1.0 && u.z >= 1.0 && u.x <= lv.u_hi[0] && u.y <= lv.u_hi[1] && u.z <= lv.u_hi[2];
  }
  // True if every point of the segment from p to q is in the bricks' bounds
  // (u is monotone along a ray in each axis, rounding included, so its ends
  // decide).
  bool inside_bricks(const Level& lv, const glm::dvec3& p, const glm::dvec3& q) const {
    return in_brick_bounds(lv, p * lv.inv_spacing - 0.5) && in_brick_bounds(lv, q * lv.inv_spacing - 0.5);
  }
  void build_bricks(Level& lv);
  int main_axis() const;  // the axis the rays mostly run along (the bricks' fastest)

  Camera camera_;
  std::vector<Level> levels_;
  datasets::TransferFunction tf_;
  SceneOptions options_;
  double step_world_;  // S in world units
  double stop_;
  std::uint32_t key_limit_;  // keys of every ray stay below this
  int specular_n_ = -1;      // the shininess if a whole number in [0, 64] (powers by squaring), else -1
  int segment_words_ = 1;
  // Each level's factor, and the key of the segment containing key j at
  // that level (a mask where the factor is a power of two: no division in
  // the walk of a refined pixel).
  std::array<std::uint32_t, max_levels> factors_{};
  std::array<bool, max_levels> factor_pow2_{};
  std::uint32_t align(std::uint32_t j, int level) const {
    const std::uint32_t f = factors_[static_cast<std::size_t>(level)];
    return factor_pow2_[static_cast<std::size_t>(level)] ? j & ~(f - 1) : j - j % f;
  }
  // The level of the segment containing key j for a pixel at level `own`
  // whose refinements (in state order) are `mine`, as segment() says.
  int level_at(std::span<const Refinement* const> mine, int own, std::uint32_t j) const;
};

}  // namespace vplane::engine
