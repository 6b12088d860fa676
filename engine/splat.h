// Splatting, the paper's "Integration with Projection Approach": the voxels
// of a level are projected front to back in slice order, each through a
// footprint, onto a virtual plane whose search path visits all the cells of
// one pixel's net before it enters the next pixel's, so the three tools work
// pixel by pixel as they do for ray casting.
//
// The reconstruction kernel of a voxel is a 3D Gaussian (standard deviation
// `sigma`, truncated at `radius`, both in voxels of its level), and its
// footprint on a ray is the kernel's integral along the ray: a 2D Gaussian
// of the distance d from the voxel's centre to the ray (a precomputed table
// over d^2, Westover's footprint table), times the length of the ray inside
// one voxel. A voxel of transfer-function opacity O then has, on that ray,
//     O_ray = 1 - (1 - O)^(w / unit),  w = footprint * length,
// so a slab of voxels, whose footprints sum to about one per slice, absorbs
// as the ray caster's samples of it do. Colour and class are the voxel's,
// classified and shaded at its centre as a ray sample there would be.
//
// Rays are evaluated at `zoom` x `zoom` points per pixel. A splat plane of
// rate K holds, for each pixel, zoom x zoom nets of K/zoom x K/zoom cells
// (the paper's N_a = K / zoom): the bytes of one K x K net per pixel, and a
// compression frame of F x F cells (F a multiple of N_a dividing K) gives an
// image K / F times the scene's size per axis from the same cells.
//
// Sample ids. The voxels of the base level are ranked front to back by
// slice along the slicing axis, then row by row inside a slice; the finer
// levels' voxels number the subtree below each (a pre-order numbering:
// a voxel's descendants take the ids right after it), so a refined voxel's
// samples take its place in every pixel's order and ids stay strictly
// increasing front to back along every ray, whatever has been refined.
// Depth keys (what edits and refinements select by) are the scene's: a
// voxel's distance along the ray, in finest steps.
#pragma once

#include <array>
#include <atomic>
#include <cstdint>
#include <memory>
#include <mutex>
#include <utility>
#include <vector>

#include "engine/scene.h"

namespace vplane::engine {

struct SplatOptions {
  int zoom = 1;         // ray points per pixel side (1 to 16)
  double sigma = 0.6;   // kernel standard deviation, voxels of its level
  double radius = 1.6;  // kernel support radius, voxels of its level
};

class Splatter {
 public:
  // Throws std::invalid_argument for options out of range, levels that are
  // not whole blocks of the finer ones, a perspective eye inside the volume
  // (no slice order is front to back for every ray then), or more voxels
  // than 31-bit ids can number.
  Splatter(const Scene& scene, int base, const SplatOptions& options);

  const Scene& scene() const { return scene_; }
  const SplatOptions& options() const { return options_; }
  int base() const { return base_; }
  int zoom() const { return options_.zoom; }
  // The grid of ray points: scene width and height times zoom.
  int width() const { return scene_.width() * options_.zoom; }
  int height() const { return scene_.height() * options_.zoom; }
  // Slicing axis (0, 1, 2) and whether slices go front to back by
  // increasing index.
  int axis() const { return axis_; }
  bool ascending() const { return ascending_; }

  // The ray of point (x, y) of the zoomed grid.
  Ray ray(int x, int y) const;
  // Footprint value at squared distance d2 (voxels of the level); 0 past
  // the radius. Integrates to 1 over the plane.
  double footprint(double d2) const;

  // The samples of point (x, y) of the zoomed grid under `state`, front to
  // back, ids in [from, hi): every voxel (at the level the state gives it
  // on this pixel) whose footprint reaches the ray and whose opacity there
  // is not 0, with the state's edits applied. With `terminate` it stops
  // after the sample that brings the transmittance (starting at
  // exp(log_t)) below the scene's threshold.
  RayEnd gather(const SceneState& state, int x, int y, std::uint32_t from, std::uint32_t hi, double log_t,
                bool terminate, std::vector<Sample>& out, Counters& counters) const;

  // Classifies the voxels of every level `state` uses (otherwise done on
  // first use, inside a gather).
  void prepare(const SceneState& state) const;
  void prepare(int level) const;

  // The voxel a sample id stands for: its level, index, and the ids its
  // subtree takes ([id, id + span)).
  struct Voxel {
    int level = 0;
    std::array<std::int64_t, 3> index{};
    std::uint32_t id = 0;
    std::uint32_t span = 1;
  };
  Voxel decode(std::uint32_t id) const;
  // Depth key of a voxel on a ray (its centre's distance along the ray, in
  // finest steps).
  std::uint32_t key(const Ray& ray, const Voxel& v) const;

  // The ids [first, last) of the slices whose voxels can have a depth key
  // in [key_lo, key_hi) on this ray (empty: none): what a refinement of
  // those keys can change.
  std::pair<std::uint32_t, std::uint32_t> id_range(const Ray& ray, std::uint32_t key_lo, std::uint32_t key_hi) const;

  // The footprint table and the classified voxels of the levels used so far.
  std::size_t bytes() const;

 private:
  struct Shaded {
    glm::vec3 colour{0.0f};  // valid once state is 1
    float opacity = 0.0f;    // the transfer function's, 0 when transparent
    std::uint8_t class_id = 0;
    std::atomic<std::uint8_t> state{0};  // colour: 0 not shaded, 2 being stored, 1 stored
  };
  struct Level {
    std::array<std::int64_t, 3> dims{};
    glm::dvec3 h{1.0};                 // voxel size (world)
    std::array<std::int64_t, 3> ratio{1, 1, 1};  // to the next finer level
    std::uint64_t subtree = 1;         // ids a voxel's subtree takes
    std::uint64_t children = 1;        // ratio product
    mutable std::once_flag once;
    mutable std::unique_ptr<Shaded[]> shaded;  // classified on first use
    // Built with it: per base slice (by rank), the in-slice box [b0, b1] x
    // [c0, c1] of base voxels holding a visible voxel of this level
    // (empty: b0 > b1). A ray passes over the slices it cannot reach.
    mutable std::vector<std::array<std::int64_t, 4>> slice_box;
  };
  struct Walk;

  const Shaded* shaded(int level) const;
  glm::vec3 colour(int level, const std::array<std::int64_t, 3>& index, Shaded& v) const;
  glm::dvec3 centre(int level, const std::array<std::int64_t, 3>& index) const;
  void visit(Walk& w, int level, const std::array<std::int64_t, 3>& index, std::uint32_t id, std::size_t refinement,
             bool pixel_level_done) const;
  void expand(Walk& w, int level, const std::array<std::int64_t, 3>& index, std::uint32_t id, int to,
              std::size_t refinement, bool pixel_level_done) const;
  void leaf(Walk& w, int level, const std::array<std::int64_t, 3>& index, std::uint32_t id, double d2) const;
  double distance2(const Walk& w, int level, const std::array<std::int64_t, 3>& index) const;

  const Scene& scene_;
  int base_;
  SplatOptions options_;
  int axis_ = 2;
  bool ascending_ = true;
  std::vector<std::unique_ptr<Level>> levels_;  // 0 .. base
  std::vector<float> table_;                  // footprint over d^2 in [0, radius^2]
};

}  // namespace vplane::engine
