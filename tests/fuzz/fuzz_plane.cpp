// Fuzz target: random operation sequences on the virtual plane (fill,
// reduce, intensify, set_opacity, set_opacities, refine, insert,
// scale_opacity, scale_pixel, drop_behind_full; with and without
// stop_at_full) with opacities that include 0, 1, denormals, NaN, Inf and
// negatives, on every layout, policy and path. After every step the plane's
// invariants hold (validate()), every pixel is finite and in [0, 1], and
// under the carry policy every pixel is within its rounding bound of the
// exact composite of the samples it holds. A call the plane refuses leaves
// it equal to a clone taken before: every record, cell count and pixel.
#include <algorithm>
#include <cmath>
#include <cstdint>
#include <limits>
#include <stdexcept>
#include <vector>

#include "engine/compositor.h"
#include "engine/virtual_plane.h"

using namespace vplane::engine;

namespace {

class Bytes {
 public:
  Bytes(const std::uint8_t* d, std::size_t n) : d_(d), n_(n) {}
  bool more() const { return i_ < n_; }
  std::uint8_t u8() { return i_ < n_ ? d_[i_++] : 0; }
  std::uint32_t u32() { return u8() | (u8() << 8) | (std::uint32_t(u8()) << 16) | (std::uint32_t(u8()) << 24); }
  double opacity() {
    static const double special[] = {0.0, 1.0, 5e-324, 1e-310, 1e-38, 1e-12, 1e-7, 0.5, 1.0 - 1e-9, 1.0 - 1e-16,
                                     std::numeric_limits<double>::quiet_NaN(), std::numeric_limits<double>::infinity(),
                                     -std::numeric_limits<double>::infinity(), -0.25, 2.0, 0.03};
    const std::uint8_t b = u8();
    if (b < 64) return special[b % 16];
    return double(u32()) / 4294967295.0;
  }
  double factor() {
    static const double special[] = {0.0, 1.0, 0.5, 2.0, 1e-300, 1e300, 3.0, 0.999999};
    const std::uint8_t b = u8();
    if (b < 128) return special[b % 8];
    return double(u32()) / 1e9;
  }

 private:
  const std::uint8_t* d_;
  std::size_t n_, i_ = 0;
};

Sample sample(Bytes& in, std::uint32_t id) {
  Sample s;
  s.colour = glm::vec3(float(in.u8()) / 255.0f, float(in.u8()) / 255.0f, float(in.u8()) / 255.0f);
  if (in.u8() == 255) s.colour.x = std::numeric_limits<float>::quiet_NaN();
  s.opacity = in.opacity();
  s.class_id = in.u8() % 4;
  s.id = id;
  return s;
}

void check(const VirtualPlane& p) {
  if (!p.validate().empty()) __builtin_trap();
  const PlaneConfig& c = p.config();
  const int n = p.cells_per_pixel();
  for (int y = 0; y < c.height; ++y)
    for (int x = 0; x < c.width; ++x) {
      const glm::vec4 px = p.pixel(x, y);
      for (int k = 0; k < 4; ++k)
        if (!(px[k] >= 0.0f && px[k] <= 1.0f)) __builtin_trap();
      if (c.policy != Policy::carry) continue;
      const auto recs = p.samples(x, y);
      ExactCompositor e;
      for (const SampleRecord& r : recs)
        e.add(glm::dvec3(r.rgb[0], r.rgb[1], r.rgb[2]) / 255.0, r.opacity);
      const double bound = carry_bound(recs, n) + 1e-5;
      for (int k = 0; k < 3; ++k)
        if (std::abs(double(px[k]) - e.colour()[k]) > bound) __builtin_trap();
      if (std::abs(double(px.a) - e.alpha()) > 0.5 / n + 1e-5) __builtin_trap();
    }
}

// Every record (all fields), filled count and pixel of a and b the same.
bool same(const VirtualPlane& a, const VirtualPlane& b) {
  const PlaneConfig& c = a.config();
  for (int y = 0; y < c.height; ++y)
    for (int x = 0; x < c.width; ++x) {
      const auto ra = a.samples(x, y), rb = b.samples(x, y);
      if (ra.size() != rb.size() || a.filled(x, y) != b.filled(x, y) || a.pixel(x, y) != b.pixel(x, y)) return false;
      for (std::size_t j = 0; j < ra.size(); ++j)
        if (ra[j].id != rb[j].id || !(ra[j].opacity == rb[j].opacity) || ra[j].count != rb[j].count ||
            ra[j].slot != rb[j].slot || ra[j].class_id != rb[j].class_id || ra[j].rgb[0] != rb[j].rgb[0] ||
            ra[j].rgb[1] != rb[j].rgb[1] || ra[j].rgb[2] != rb[j].rgb[2])
          return false;
    }
  return true;
}

}  // namespace

extern "C" int LLVMFuzzerTestOneInput(const std::uint8_t* data, std::size_t size) {
  Bytes in(data, size);
  PlaneConfig cfg;
  static const int rates[] = {2, 3, 4, 5, 8, 16};
  cfg.width = 1 + in.u8() % 3;
  cfg.height = 1 + in.u8() % 2;
  cfg.rate = rates[in.u8() % 6];
  cfg.layout = in.u8() % 2 ? Layout::faithful : Layout::compact;
  cfg.policy = in.u8() % 2 ? Policy::paper : Policy::carry;
  const std::uint8_t path_byte = in.u8();
  cfg.path = path_byte % 2 ? PathKind::scan : PathKind::bayer;
  cfg.stop_at_full = (path_byte >> 1) % 2;  // drops what lies behind a full net
  VirtualPlane plane(cfg);
  std::vector<std::uint32_t> next(static_cast<std::size_t>(cfg.width * cfg.height), 0);
  for (int step = 0; step < 64 && in.more(); ++step) {
    const int x = in.u8() % cfg.width, y = in.u8() % cfg.height;
    std::uint32_t& nx = next[static_cast<std::size_t>(y * cfg.width + x)];
    const auto recs = plane.samples(x, y);
    const std::uint32_t some = recs.empty() ? in.u32() : recs[in.u8() % recs.size()].id;
    const VirtualPlane before = plane.clone();
    try {
      switch (in.u8() % 11) {
        case 0: {  // fill: several samples behind the last one
          std::vector<Sample> s;
          const int k = 1 + in.u8() % 6;
          for (int i = 0; i < k; ++i) {
            nx += 1 + in.u8() % 7;
            s.push_back(sample(in, nx));
          }
          plane.fill(x, y, s);
          break;
        }
        case 1: plane.reduce(x, y, some, in.opacity()); break;
        case 2: plane.intensify(x, y, some, in.opacity()); break;
        case 3: plane.set_opacity(x, y, some, in.opacity()); break;
        case 4: {  // several at once, front to back
          std::vector<std::pair<std::uint32_t, double>> e;
          for (const SampleRecord& r : recs)
            if (in.u8() % 2) e.emplace_back(r.id, in.opacity());
          plane.set_opacities(x, y, e);
          break;
        }
        case 5: {  // refine one sample into up to 4 finer ones between its neighbours
          if (recs.empty()) break;
          const std::size_t j = in.u8() % recs.size();
          const std::uint32_t lo = j > 0 ? recs[j - 1].id + 1 : 0;
          const std::uint32_t hi = j + 1 < recs.size() ? recs[j + 1].id : recs[j].id + 16;
          std::vector<Sample> f;
          for (std::uint32_t id = lo + in.u8() % 3; id < hi && f.size() < 4; id += 1 + in.u8() % 3)
            f.push_back(sample(in, id));
          const Replacement r{recs[j].id, f};
          plane.refine(x, y, std::span<const Replacement>(&r, 1));
          break;
        }
        case 6: {  // insert between held samples (ids may collide: then it must refuse)
          std::vector<Sample> s;
          std::uint32_t id = in.u8() % 8;
          for (int i = 0, k = 1 + in.u8() % 3; i < k; ++i, id += 1 + in.u8() % 9) s.push_back(sample(in, id));
          plane.insert(x, y, s);
          nx = std::max(nx, id);
          break;
        }
        case 7: {  // selective edit over the plane
          Selection sel;
          if (in.u8() % 2) sel.classes.set(in.u8() % 4);
          sel.id_lo = in.u8();
          sel.id_hi = sel.id_lo + in.u8();
          plane.scale_opacity(sel, in.factor());
          break;
        }
        case 8: {  // a bad id must change nothing
          plane.reduce(x, y, 0x80000000u + in.u8(), 0.0);
          break;
        }
        case 9: {  // selective edit of one pixel, the selection tested in the plane's pass
          Selection sel;
          if (in.u8() % 2) sel.classes.set(in.u8() % 4);
          if (in.u8() % 2) sel.folded = fold_classes(sel.classes);
          sel.id_lo = in.u8();
          sel.id_hi = sel.id_lo + in.u8();
          plane.scale_pixel(x, y, sel, in.factor());
          break;
        }
        case 10: plane.drop_behind_full(x, y); break;
      }
    } catch (const std::invalid_argument&) {
      // Refused: the plane must be as it was.
      if (!same(plane, before)) __builtin_trap();
    }
    for (const SampleRecord& r : plane.samples(x, y)) nx = std::max(nx, r.id);
    check(plane);
  }
  return 0;
}
