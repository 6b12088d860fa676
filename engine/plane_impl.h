// What the two implementations of the virtual plane share: the interface
// VirtualPlane dispatches to once per call, and the record a sample becomes.
// virtual_plane.cpp holds the explicit nets (the faithful layout, and the
// compact layout on the scan path); run_plane.cpp holds the compact layout
// on the Bayer path, whose cells are implied by cumulative counts.
#pragma once

#include <cstdint>
#include <memory>
#include <stdexcept>

#include "engine/virtual_plane.h"

namespace vplane::engine {

namespace plane_detail {
// An invariant a test may break in a pixel, to see validate() name it: a
// sample's cell count, which sample owns a cell (a run boundary on the
// Bayer path), a link of the faithful net, a stored opacity, a stored
// transmittance.
enum class Corruption : std::uint8_t { count, owner, link, opacity, transmittance };
}  // namespace plane_detail

struct VirtualPlane::Impl {
  virtual ~Impl() = default;
  explicit Impl(const PlaneConfig& c) : config(c), path(c.rate, c.path) {}
  PlaneConfig config;
  SearchPath path;
  // The image VirtualPlane keeps (config.width x config.height), which
  // edit_noting resolves as it goes: a pixel's header is still in cache
  // right after its edit, and not after a band's pass.
  glm::vec4* image = nullptr;

  virtual std::size_t fill(int x, int y, std::span<const Sample> s) = 0;
  virtual EditStats set_opacities(int x, int y, std::span<const std::pair<std::uint32_t, double>> e) = 0;
  virtual EditStats set_opacities_at(int x, int y, std::span<const std::pair<std::size_t, double>> e) = 0;
  virtual EditStats refine(int x, int y, std::span<const Replacement> r) = 0;
  virtual EditStats insert(int x, int y, std::span<const Sample> s) = 0;
  virtual EditStats drop_behind_full(int, int) { return {}; }
  virtual std::unique_ptr<Impl> clone() const = 0;
  // The selective edit on one pixel (`folded`: the selection's classes as
  // fold_classes gives them); VirtualPlane::scale_pixel and scale_region
  // check the call, scale_region walks the rows.
  virtual void scale_at(int x, int y, const Selection& sel, std::uint64_t folded, double factor, EditStats& st) = 0;
  // The same over the pixels [x0, x1) x [y0, y1), row by row (the
  // selection's mask, if any, tested here), each changed pixel appended to
  // `changed`. The rectangle is non-empty and inside the plane.
  virtual void scale_rect(int x0, int y0, int x1, int y1, const Selection& sel, std::uint64_t folded, double factor,
                          EditStats& st, std::vector<PixelChange>& changed) {
    for (int y = y0; y < y1; ++y) {
      const std::size_t row = static_cast<std::size_t>(y) * static_cast<std::size_t>(config.width);
      for (int x = x0; x < x1; ++x)
        if (!sel.mask || (*sel.mask)[row + static_cast<std::size_t>(x)])
          edit_noting(x, y, st, changed, [&] { scale_at(x, y, sel, folded, factor, st); });
    }
  }
  // Runs edit() on pixel (x, y), which adds to `st`, and lists the pixel in
  // `changed` if it edited a sample or dropped some (st.dropped_from is the
  // pixel's own meanwhile, and none afterwards); a listed pixel is resolved
  // into `image`.
  template <class Edit>
  void edit_noting(int x, int y, EditStats& st, std::vector<PixelChange>& changed, Edit&& edit) {
    const std::size_t pixels = st.pixels, reopened = st.reopened;
    st.dropped_from = UINT32_MAX;
    edit();
    if (st.pixels > pixels || st.dropped_from != UINT32_MAX) {
      const glm::vec4 p = pixel(x, y);
      // alpha = filled / N is 1 exactly when the net is full.
      changed.push_back({x, y, st.pixels > pixels, st.reopened > reopened, st.dropped_from, p.a >= 1.0f});
      image[static_cast<std::size_t>(y) * static_cast<std::size_t>(config.width) + static_cast<std::size_t>(x)] = p;
    }
    st.dropped_from = UINT32_MAX;
  }
  virtual glm::vec4 pixel(int x, int y) const = 0;
  virtual bool allocated(int x, int y) const = 0;
  virtual int filled(int x, int y) const = 0;
  virtual double transmittance(int x, int y) const = 0;
  virtual std::span<const SampleRecord> samples(int x, int y) const = 0;
  virtual std::int64_t cell_owner(int x, int y, int c) const = 0;
  virtual PlaneBytes bytes() const = 0;
  virtual std::size_t allocated_pixels() const = 0;
  virtual std::string validate() const = 0;
  // Breaks `what` in pixel (x, y) (tests only); false when the layout has
  // no such thing or the pixel too few owning samples.
  virtual bool corrupt(int x, int y, plane_detail::Corruption what) = 0;
};

// What tests reach behind the interface with.
struct PlaneTesting {
  static bool corrupt(VirtualPlane& v, int x, int y, plane_detail::Corruption what) {
    return v.impl_->corrupt(x, y, what);
  }
};

namespace plane_detail {

constexpr std::uint16_t no_slot = 0xFFFF;
// The faithful cell stores the depth key in the paper's int object_num.
constexpr std::uint32_t max_sample_id = INT32_MAX;

// A pixel's colour and alpha from its sums (count x rgb over its samples,
// an integer s <= 255 N) and its filled cells, by multiplying with
// reciprocals made once per plane: the same floats as dividing by 255 N
// and N. The quotient s / d (d <= 255 x 64^2 < 2^20) is a float itself or
// lies at least 2^-45 (relative) from every midpoint between two floats,
// and s x RN(1 / d) is within 2^-52 of it, so both round to the same float.
// (The divisions were a sixth of the samples of a Table I intensification's
// row pass in a profile; its times did not move beyond the noise.)
struct PixelScale {
  explicit PixelScale(int cells) : colour(1.0 / (255.0 * cells)), alpha(1.0 / cells) {}
  template <class Sum>
  glm::vec4 operator()(const Sum* sum, int filled) const {
    return glm::vec4(static_cast<float>(double(sum[0]) * colour), static_cast<float>(double(sum[1]) * colour),
                     static_cast<float>(double(sum[2]) * colour), static_cast<float>(double(filled) * alpha));
  }
  double colour, alpha;
};

inline SampleRecord record(const Sample& s) {
  SampleRecord r{};
  r.opacity = static_cast<float>(sanitize_opacity(s.opacity));
  r.id = s.id;
  quantize_rgb(s.colour, r.rgb);
  r.class_id = s.class_id;
  r.count = 0;
  r.slot = no_slot;
  return r;
}

// The checks both implementations make before touching a pixel, so that a
// bad call changes nothing. The factor of a scaling edit:
void check_factor(double factor);
// A batch to append behind the sample with depth key `last` (-1: none).
inline void check_fill(std::span<const Sample> in, std::int64_t last) {
  for (const Sample& s : in) {
    if (std::int64_t(s.id) <= last) throw std::invalid_argument("virtual plane: sample ids must increase front to back");
    if (s.id > max_sample_id) throw std::invalid_argument("virtual plane: sample id above 2^31 - 1");
    last = s.id;
  }
}
// Samples to insert; holds(id): the pixel already has a sample with that key.
template <class Holds>
void check_insert(std::span<const Sample> in, Holds&& holds) {
  for (std::size_t i = 0; i < in.size(); ++i) {
    if (in[i].id > max_sample_id) throw std::invalid_argument("virtual plane: sample id above 2^31 - 1");
    if (i > 0 && in[i].id <= in[i - 1].id)
      throw std::invalid_argument("virtual plane: insert: ids must increase front to back");
    if (holds(in[i].id))
      throw std::invalid_argument("virtual plane: insert: the pixel already holds a sample with that id");
  }
}

}  // namespace plane_detail

std::unique_ptr<VirtualPlane::Impl> make_run_plane(const PlaneConfig& config);

}  // namespace vplane::engine
