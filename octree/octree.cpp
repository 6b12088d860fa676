#include "octree/octree.h"

#include <algorithm>
#include <bit>
#include <chrono>
#include <cmath>
#include <stdexcept>

#include <tbb/blocked_range.h>
#include <tbb/parallel_for.h>

namespace vplane::octree {

namespace {

constexpr double inf = std::numeric_limits<double>::infinity();

std::int64_t ceil_div(std::int64_t a, std::int64_t b) { return (a + b - 1) / b; }

}  // namespace

Octree::Octree(std::shared_ptr<const datasets::Volume> volume, const datasets::TransferFunction& tf, int leaf)
    : volume_(std::move(volume)), leaf_(leaf) {
  if (leaf > 0 && (leaf & (leaf - 1)) == 0) leaf_shift_ = std::countr_zero(static_cast<unsigned>(leaf));
  if (!volume_ || volume_->empty()) throw std::invalid_argument("octree: no volume");
  if (leaf < 1 || leaf > 1024) throw std::invalid_argument("octree: the leaf size must be in [1, 1024]");
  const auto t0 = std::chrono::steady_clock::now();
  const datasets::Volume& v = *volume_;
  const auto& d = v.dims();
  const std::int64_t n[3] = {d.x, d.y, d.z};

  // Leaves: one brute-force pass over each leaf's voxels and its apron.
  Level lf;
  lf.dims = {ceil_div(d.x, leaf), ceil_div(d.y, leaf), ceil_div(d.z, leaf)};
  const auto count = static_cast<std::size_t>(lf.dims.count());
  lf.min.assign(count, 0.0f);
  lf.max.assign(count, 0.0f);
  lf.smin.assign(count, 0.0f);
  lf.smax.assign(count, 0.0f);
  lf.mean.assign(count, 0.0);
  lf.nonfinite.assign(count, 0);
  // Finite voxel counts per leaf, to weight the means of parents.
  std::vector<double> finite_counts(count, 0.0);
  tbb::parallel_for(tbb::blocked_range<std::int64_t>(0, lf.dims.z), [&](const tbb::blocked_range<std::int64_t>& r) {
    for (std::int64_t k = r.begin(); k < r.end(); ++k)
      for (std::int64_t j = 0; j < lf.dims.y; ++j)
        for (std::int64_t i = 0; i < lf.dims.x; ++i) {
          const std::int64_t c[3] = {i, j, k};
          std::int64_t lo[3], hi[3];
          for (int a = 0; a < 3; ++a) {
            lo[a] = c[a] * leaf;
            hi[a] = std::min(lo[a] + leaf, n[a]);
          }
          float mn = std::numeric_limits<float>::infinity(), mx = -mn, smn = mn, smx = -mn;
          double sum = 0.0;
          std::int64_t finite = 0;
          bool bad = false;
          for (std::int64_t z = std::max<std::int64_t>(lo[2] - 1, 0); z < std::min(hi[2] + 1, n[2]); ++z)
            for (std::int64_t y = std::max<std::int64_t>(lo[1] - 1, 0); y < std::min(hi[1] + 1, n[1]); ++y)
              for (std::int64_t x = std::max<std::int64_t>(lo[0] - 1, 0); x < std::min(hi[0] + 1, n[0]); ++x) {
                const float val = v.at(x, y, z);
                if (!std::isfinite(val)) {
                  bad = true;
                  continue;
                }
                smn = std::min(smn, val);
                smx = std::max(smx, val);
                if (x >= lo[0] && x < hi[0] && y >= lo[1] && y < hi[1] && z >= lo[2] && z < hi[2]) {
                  mn = std::min(mn, val);
                  mx = std::max(mx, val);
                  sum += val;
                  ++finite;
                }
              }
          const auto idx = static_cast<std::size_t>((k * lf.dims.y + j) * lf.dims.x + i);
          lf.min[idx] = mn;
          lf.max[idx] = mx;
          lf.smin[idx] = smn;
          lf.smax[idx] = smx;
          lf.mean[idx] = finite > 0 ? sum / double(finite) : 0.0;
          lf.nonfinite[idx] = bad;
          finite_counts[idx] = double(finite);
        }
  });
  std::vector<std::vector<double>> weights;
  weights.push_back(std::move(finite_counts));
  levels_.push_back(std::move(lf));

  // Parents from their (up to eight) children: the union of the children's
  // sampled boxes is the parent's sampled box, so every range stays exact.
  while (levels_.back().dims.count() > 1) {
    const Level& ch = levels_.back();
    Level p;
    p.dims = {ceil_div(ch.dims.x, 2), ceil_div(ch.dims.y, 2), ceil_div(ch.dims.z, 2)};
    const auto pc = static_cast<std::size_t>(p.dims.count());
    p.min.assign(pc, std::numeric_limits<float>::infinity());
    p.max.assign(pc, -std::numeric_limits<float>::infinity());
    p.smin = p.min;
    p.smax = p.max;
    p.mean.assign(pc, 0.0);
    p.nonfinite.assign(pc, 0);
    std::vector<double> w(pc, 0.0);
    const std::vector<double>& cw = weights.back();
    for (std::int64_t k = 0; k < ch.dims.z; ++k)
      for (std::int64_t j = 0; j < ch.dims.y; ++j)
        for (std::int64_t i = 0; i < ch.dims.x; ++i) {
          const auto ci = static_cast<std::size_t>((k * ch.dims.y + j) * ch.dims.x + i);
          const auto pi = static_cast<std::size_t>(((k / 2) * p.dims.y + j / 2) * p.dims.x + i / 2);
          p.min[pi] = std::min(p.min[pi], ch.min[ci]);
          p.max[pi] = std::max(p.max[pi], ch.max[ci]);
          p.smin[pi] = std::min(p.smin[pi], ch.smin[ci]);
          p.smax[pi] = std::max(p.smax[pi], ch.smax[ci]);
          p.nonfinite[pi] |= ch.nonfinite[ci];
          p.mean[pi] += ch.mean[ci] * cw[ci];
          w[pi] += cw[ci];
        }
    for (std::size_t i = 0; i < pc; ++i) p.mean[i] = w[i] > 0.0 ? p.mean[i] / w[i] : 0.0;
    weights.push_back(std::move(w));
    levels_.push_back(std::move(p));
  }
  // The weights were only needed for the means; the counts of finite
  // voxels are not kept.
  set_transfer_function(tf);
  build_seconds_ = std::chrono::duration<double>(std::chrono::steady_clock::now() - t0).count();
}

void Octree::set_transfer_function(const datasets::TransferFunction& tf) {
  classes_ = tf.class_count();
  words_ = (classes_ + 63) / 64;
  for (Level& l : levels_) {
    const std::size_t cnt = l.min.size();
    l.classes.assign(cnt * static_cast<std::size_t>(words_), 0);
    l.transparent.assign(cnt, 0);
    tbb::parallel_for(tbb::blocked_range<std::size_t>(0, cnt), [&](const tbb::blocked_range<std::size_t>& r) {
      for (std::size_t i = r.begin(); i < r.end(); ++i) {
        bool any = false;
        for (int c = 0; c < classes_; ++c)
          if (tf.class_visible(c, l.smin[i], l.smax[i])) {
            l.classes[i * static_cast<std::size_t>(words_) + static_cast<std::size_t>(c / 64)] |= std::uint64_t{1}
                                                                                                   << (c % 64);
            any = true;
          }
        l.transparent[i] = !any && !l.nonfinite[i];
      }
    });
  }
}

std::size_t Octree::node_count() const {
  std::size_t n = 0;
  for (const Level& l : levels_) n += l.min.size();
  return n;
}

bool Octree::holds(const NodeRef& n, int c) const {
  if (c < 0 || c >= classes_) return false;
  const std::size_t i = index(n);
  return (lv(n.level).classes[i * static_cast<std::size_t>(words_) + static_cast<std::size_t>(c / 64)] >> (c % 64)) & 1;
}

bool Octree::holds_any(int level, std::size_t i, const std::vector<int>& classes) const {
  const Level& l = lv(level);
  if (l.nonfinite[i]) return true;  // unknown values: assume anything
  if (classes.empty()) return !l.transparent[i];
  for (int c : classes)
    if (c >= 0 && c < classes_ &&
        ((l.classes[i * static_cast<std::size_t>(words_) + static_cast<std::size_t>(c / 64)] >> (c % 64)) & 1))
      return true;
  return false;
}

void Octree::voxel_box(const NodeRef& n, std::int64_t lo[3], std::int64_t hi[3]) const {
  const auto& d = volume_->dims();
  const std::int64_t dim[3] = {d.x, d.y, d.z}, c[3] = {n.x, n.y, n.z};
  const std::int64_t span = std::int64_t{leaf_} << n.level;
  for (int a = 0; a < 3; ++a) {
    lo[a] = std::min(c[a] * span, dim[a]);
    hi[a] = std::min((c[a] + 1) * span, dim[a]);
  }
}

NodeRef Octree::leaf_at(const glm::dvec3& p) const {
  const auto& d = volume_->dims();
  const std::int64_t dim[3] = {d.x, d.y, d.z};
  const glm::dvec3& sp = volume_->spacing();
  std::int64_t idx[3];
  for (int a = 0; a < 3; ++a) {
    const double u = std::clamp(p[a] / sp[a] - 0.5, 0.0, double(dim[a] - 1));
    idx[a] = leaf_shift_ >= 0 ? static_cast<std::int64_t>(u) >> leaf_shift_ : static_cast<std::int64_t>(u) / leaf_;
  }
  return {0, idx[0], idx[1], idx[2]};
}

float Octree::leaf_spread(const glm::dvec3& p) const {
  const NodeRef n = leaf_at(p);
  const float s = sampled_max(n) - sampled_min(n);
  return std::isfinite(s) && s > 0.0f ? s : 0.0f;
}

void Octree::query_node(const NodeRef& n, const glm::dvec3& lo, const glm::dvec3& hi,
                        const std::vector<int>& classes, std::vector<NodeRef>& out) const {
  if (!holds_any(n.level, index(n), classes)) return;
  // The node's region of sample positions: u in [vlo, vhi) per axis, the
  // outer nodes reaching to the volume's faces (positions there clamp to
  // them), but no further: the volume is [0, dims * spacing) and no sample
  // lies outside it.
  std::int64_t vlo[3], vhi[3];
  voxel_box(n, vlo, vhi);
  const auto& d = volume_->dims();
  const std::int64_t dim[3] = {d.x, d.y, d.z};
  const glm::dvec3& sp = volume_->spacing();
  bool inside = true;
  for (int a = 0; a < 3; ++a) {
    const double plo = vlo[a] == 0 ? 0.0 : (double(vlo[a]) + 0.5) * sp[a];
    const double phi = vhi[a] >= dim[a] ? double(dim[a]) * sp[a] : (double(vhi[a]) + 0.5) * sp[a];
    if (phi <= lo[a] || plo > hi[a]) return;
    if (plo < lo[a] || phi > hi[a]) inside = false;
  }
  if (inside || n.level == 0) {
    out.push_back(n);
    return;
  }
  const auto& cd = lv(n.level - 1).dims;
  for (std::int64_t z = 2 * n.z; z < std::min(2 * n.z + 2, cd.z); ++z)
    for (std::int64_t y = 2 * n.y; y < std::min(2 * n.y + 2, cd.y); ++y)
      for (std::int64_t x = 2 * n.x; x < std::min(2 * n.x + 2, cd.x); ++x)
        query_node({n.level - 1, x, y, z}, lo, hi, classes, out);
}

std::vector<NodeRef> Octree::query(const glm::dvec3& lo, const glm::dvec3& hi, const std::vector<int>& classes) const {
  std::vector<NodeRef> out;
  query_node({levels() - 1, 0, 0, 0}, lo, hi, classes, out);
  return out;
}

std::size_t Octree::bytes() const {
  std::size_t b = 0;
  for (const Level& l : levels_)
    b += l.min.capacity() * sizeof(float) * 4 + l.mean.capacity() * sizeof(double) +
         l.nonfinite.capacity() + l.transparent.capacity() + l.classes.capacity() * sizeof(std::uint64_t);
  return b;
}

// ---- the ray cursor ---------------------------------------------------------

Octree::RayCursor::RayCursor(const Octree& tree, const glm::dvec3& origin, const glm::dvec3& dir,
                             const std::vector<int>* classes)
    : tree_(&tree), classes_(classes && !classes->empty() ? classes : nullptr), origin_(origin), dir_(dir) {
  for (int a = 0; a < 3; ++a) inv_dir_[a] = dir[a] != 0.0 ? 1.0 / dir[a] : 0.0;
}

void Octree::RayCursor::locate(double t, std::int64_t idx[3]) const {
  const auto& d = tree_->volume_->dims();
  const std::int64_t dim[3] = {d.x, d.y, d.z};
  const glm::dvec3& sp = tree_->volume_->spacing();
  const int shift = tree_->leaf_shift_;
  for (int a = 0; a < 3; ++a) {
    const double u = std::clamp((origin_[a] + dir_[a] * t) / sp[a] - 0.5, 0.0, double(dim[a] - 1));
    const auto i = static_cast<std::int64_t>(u);
    idx[a] = shift >= 0 ? i >> shift : i / tree_->leaf_;
  }
}

bool Octree::RayCursor::empty_node(int level, const std::int64_t idx[3]) const {
  const Level& l = tree_->lv(level);
  const auto i = static_cast<std::size_t>(((idx[2] >> level) * l.dims.y + (idx[1] >> level)) * l.dims.x +
                                          (idx[0] >> level));
  if (classes_) return !tree_->holds_any(level, i, *classes_);
  return l.transparent[i] != 0;
}

double Octree::RayCursor::exit(int level, const std::int64_t idx[3], bool axes[3]) const {
  const Level& leaves = tree_->lv(0);
  const std::int64_t nb[3] = {leaves.dims.x, leaves.dims.y, leaves.dims.z};
  const glm::dvec3& sp = tree_->volume_->spacing();
  double e = inf;
  double ta[3];
  for (int a = 0; a < 3; ++a) {
    ta[a] = inf;
    const std::int64_t c = idx[a] >> level;
    const std::int64_t lo = c << level, hi = (c + 1) << level;
    if (dir_[a] > 0.0 && hi < nb[a])
      ta[a] = ((double(hi * tree_->leaf_) + 0.5) * sp[a] - origin_[a]) * inv_dir_[a];
    else if (dir_[a] < 0.0 && lo > 0)
      ta[a] = ((double(lo * tree_->leaf_) + 0.5) * sp[a] - origin_[a]) * inv_dir_[a];
    e = std::min(e, ta[a]);
  }
  for (int a = 0; a < 3; ++a) axes[a] = ta[a] == e && e < inf;
  return e;
}

Octree::RayCursor::Span Octree::RayCursor::next(double t, double until) {
  if (!tree_) return {t, inf};
  const int top = tree_->levels() - 1;
  std::int64_t idx[3];
  locate(t, idx);
  // The coarsest empty node holding leaf idx, -1 if none. A node's sampled
  // range holds its children's, so a visible leaf has no empty ancestor:
  // one look for the common case inside visible matter.
  auto empty_level = [&]() {
    if (!empty_node(0, idx)) return -1;
    for (int l = top; l >= 0; --l)
      if (empty_node(l, idx)) return l;
    return -1;
  };
  // Leave the node of `level` at time e through the given axes: those axes
  // step to the neighbouring node, the others follow the ray but stay
  // inside the node and never move backwards.
  auto step = [&](int level, const bool axes[3], double e) {
    std::int64_t at[3];
    locate(e, at);
    for (int a = 0; a < 3; ++a) {
      const std::int64_t c = idx[a] >> level;
      if (axes[a]) {
        idx[a] = dir_[a] > 0.0 ? (c + 1) << level : (c << level) - 1;
      } else {
        const std::int64_t lo = c << level, hi = ((c + 1) << level) - 1;
        std::int64_t v = std::clamp(at[a], lo, hi);
        v = dir_[a] > 0.0 ? std::max(v, idx[a]) : dir_[a] < 0.0 ? std::min(v, idx[a]) : idx[a];
        idx[a] = v;
      }
    }
  };
  for (int l = empty_level(); l >= 0; l = empty_level()) {
    bool axes[3];
    const double e = exit(l, idx, axes);
    if (!(e < inf)) return {inf, inf};
    t = std::max(t, e);
    step(l, axes, e);
  }
  const double a = t;
  for (;;) {
    bool axes[3];
    const double e = exit(0, idx, axes);
    if (!(e < inf)) return {a, inf};
    if (e >= until) return {a, e > a ? e : std::nextafter(a, inf)};
    step(0, axes, e);
    // b > a always: a ray going down an axis that starts exactly on a leaf's
    // low face gets e == a (that position still belongs to the leaf), and
    // [a, a) would neither sample it nor let the caller move on.
    if (empty_level() >= 0) return {a, e > a ? e : std::nextafter(a, inf)};
  }
}

}  // namespace vplane::octree
