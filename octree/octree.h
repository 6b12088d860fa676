// The octree over one volume: per node the exact min, max and mean of its
// voxels, the value range its trilinear samples can take (its voxels plus a
// one-voxel apron), and the classes a transfer function gives to that
// range. Empty-space skipping, region queries and the progressive
// schedule's error estimate all read it.
//
// Nodes. Leaves are `leaf`^3 voxels (8 by default); node level n covers
// 2^n x 2^n x 2^n leaves, up to a single root. Levels are stored as flat
// arrays (a complete, linearised octree: no pointers), so a node is its
// level and its integer coordinates. A node is transparent when the
// transfer function gives no class a positive opacity anywhere in its
// sampled range (and its voxels are all finite).
//
// Positions. The volume occupies [0, dims * spacing) in world units, voxel
// centres at (i + 0.5) * spacing (engine/scene.h). A sample at p reads the
// voxels floor(u) and floor(u) + 1, u = p / spacing - 0.5 clamped to the
// volume; it belongs to the leaf floor(u) / leaf.
#pragma once

#include <cstddef>
#include <cstdint>
#include <limits>
#include <memory>
#include <vector>

#include <glm/vec3.hpp>

#include "datasets/transfer_function.h"
#include "datasets/volume.h"

namespace vplane::octree {

// A node: its level and coordinates in that level's grid of nodes.
struct NodeRef {
  int level = 0;
  std::int64_t x = 0, y = 0, z = 0;
};

class Octree {
 public:
  // Builds the tree and classifies it under `tf`. Throws
  // std::invalid_argument for an empty volume or a leaf size outside [1, 1024].
  Octree(std::shared_ptr<const datasets::Volume> volume, const datasets::TransferFunction& tf, int leaf = 8);

  // Reclassifies every node for a new transfer function, O(nodes): the
  // ranges do not change, so nothing is rebuilt.
  void set_transfer_function(const datasets::TransferFunction& tf);

  const datasets::Volume& volume() const { return *volume_; }
  int leaf() const { return leaf_; }
  int levels() const { return static_cast<int>(levels_.size()); }  // level levels()-1 is the root
  datasets::Dims nodes(int level) const { return lv(level).dims; }
  std::size_t node_count() const;
  int class_count() const { return classes_; }

  // Exact over the node's voxels (NaN and Inf excluded; min > max when
  // the node has no finite voxel).
  float min(const NodeRef& n) const { return lv(n.level).min[index(n)]; }
  float max(const NodeRef& n) const { return lv(n.level).max[index(n)]; }
  double mean(const NodeRef& n) const { return lv(n.level).mean[index(n)]; }
  // The range of the voxels a sample inside the node can read.
  float sampled_min(const NodeRef& n) const { return lv(n.level).smin[index(n)]; }
  float sampled_max(const NodeRef& n) const { return lv(n.level).smax[index(n)]; }
  bool non_finite(const NodeRef& n) const { return lv(n.level).nonfinite[index(n)] != 0; }
  // Whether the transfer function gives class c a positive opacity inside
  // the node's sampled range.
  bool holds(const NodeRef& n, int c) const;
  bool transparent(const NodeRef& n) const { return lv(n.level).transparent[index(n)] != 0; }
  // Voxel box of a node: [lo, hi) per axis, clipped to the volume.
  void voxel_box(const NodeRef& n, std::int64_t lo[3], std::int64_t hi[3]) const;

  // The leaf a sample at world point p belongs to.
  NodeRef leaf_at(const glm::dvec3& p) const;
  // The sampled range of the leaf containing p, max - min (0 without a
  // finite voxel), whatever the transfer function.
  float leaf_spread(const glm::dvec3& p) const;

  // Region query: the nodes, at the coarsest level that keeps the answer
  // exact, whose samples may fall inside the world box [lo, hi] and may be
  // visible (of one of `classes` when given: class presence). Nodes wholly
  // inside the box are reported whole; nodes cut by the box down to leaves.
  std::vector<NodeRef> query(const glm::dvec3& lo, const glm::dvec3& hi,
                             const std::vector<int>& classes = {}) const;

  std::size_t bytes() const;
  double build_seconds() const { return build_seconds_; }

  // Empty-space skipping along one ray (no virtual call per sample). For
  // a ray origin + t dir, next(t) returns [a, b): every sample position in
  // [t, a) lies in a transparent node (skip it), positions in [a, b) must be
  // sampled, and the caller asks again from the first position at or after
  // b. a = +inf when nothing visible is left. Calls must come with
  // non-decreasing t. With a class list, nodes holding none of the classes
  // count as transparent (a selective query). next(t, until) may end the
  // sampled span early at the first leaf face at or past `until`, where the
  // caller stops anyway (a short walk need not find where the matter ends).
  class RayCursor {
   public:
    RayCursor() = default;
    RayCursor(const Octree& tree, const glm::dvec3& origin, const glm::dvec3& dir,
              const std::vector<int>* classes = nullptr);
    struct Span {
      double a, b;
    };
    Span next(double t, double until = std::numeric_limits<double>::infinity());

   private:
    bool empty_node(int level, const std::int64_t leafidx[3]) const;
    // Exit of the node of `level` containing leaf idx; fills which axes.
    double exit(int level, const std::int64_t idx[3], bool axes[3]) const;
    void locate(double t, std::int64_t idx[3]) const;
    const Octree* tree_ = nullptr;
    const std::vector<int>* classes_ = nullptr;
    glm::dvec3 origin_{0.0}, dir_{0.0}, inv_dir_{0.0};
  };

 private:
  struct Level {
    datasets::Dims dims;
    std::vector<float> min, max, smin, smax;
    std::vector<double> mean;
    std::vector<std::uint8_t> nonfinite, transparent;
    std::vector<std::uint64_t> classes;  // words per node each
  };
  const Level& lv(int l) const { return levels_.at(static_cast<std::size_t>(l)); }
  std::size_t index(const NodeRef& n) const {
    const auto& d = lv(n.level).dims;
    return static_cast<std::size_t>((n.z * d.y + n.y) * d.x + n.x);
  }
  bool holds_any(int level, std::size_t i, const std::vector<int>& classes) const;
  void query_node(const NodeRef& n, const glm::dvec3& lo, const glm::dvec3& hi, const std::vector<int>& classes,
                  std::vector<NodeRef>& out) const;

  std::shared_ptr<const datasets::Volume> volume_;
  int leaf_;
  int leaf_shift_ = -1;  // log2(leaf_) when a power of two
  int classes_ = 0, words_ = 0;
  std::vector<Level> levels_;
  double build_seconds_ = 0.0;
};

}  // namespace vplane::octree
