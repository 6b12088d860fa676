// What the two implementations of the virtual plane share: the interface
// VirtualPlane dispatches to once per call, and the record a sample becomes.
// virtual_plane.cpp holds the explicit nets (the faithful layout, and the
// compact layout on the scan path); run_plane.cpp holds the compact layout
// on the Bayer path, whose cells are implied by cumulative counts.
#pragma once

#include <memory>

#include "engine/virtual_plane.h"

namespace vplane::engine {

struct VirtualPlane::Impl {
  virtual ~Impl() = default;
  explicit Impl(const PlaneConfig& c) : config(c), path(c.rate, c.path) {}
  PlaneConfig config;
  SearchPath path;

  virtual std::size_t fill(int x, int y, std::span<const Sample> s, std::span<const double> terms) = 0;
  virtual EditStats set_opacities(int x, int y, std::span<const std::pair<std::uint32_t, double>> e) = 0;
  virtual EditStats set_opacities_at(int x, int y, std::span<const std::pair<std::size_t, double>> e) = 0;
  virtual EditStats refine(int x, int y, std::span<const Replacement> r) = 0;
  virtual EditStats insert(int x, int y, std::span<const Sample> s) = 0;
  virtual EditStats drop_behind_full(int, int) { return {}; }
  virtual void prefetch(int, int) const {}
  virtual std::unique_ptr<Impl> clone() const = 0;
  virtual EditStats scale_opacity(const Selection& sel, double factor) = 0;
  virtual EditStats scale_pixel(int x, int y, const Selection& sel, double factor) = 0;
  virtual glm::vec4 pixel(int x, int y) const = 0;
  virtual bool allocated(int x, int y) const = 0;
  virtual int filled(int x, int y) const = 0;
  virtual double log_t(int x, int y) const = 0;
  virtual std::span<const SampleRecord> samples(int x, int y) const = 0;
  virtual std::int64_t cell_owner(int x, int y, int c) const = 0;
  virtual PlaneBytes bytes() const = 0;
  virtual std::size_t allocated_pixels() const = 0;
  virtual std::string validate() const = 0;
};

namespace plane_detail {

constexpr std::uint16_t no_slot = 0xFFFF;
// The faithful cell stores the depth key in the paper's int object_num.
constexpr std::uint32_t max_sample_id = INT32_MAX;

inline SampleRecord record(const Sample& s) {
  SampleRecord r{};
  r.opacity = static_cast<float>(sanitize_opacity(s.opacity));
  r.id = s.id;
  r.rgb[0] = quantize_channel(s.colour.r);
  r.rgb[1] = quantize_channel(s.colour.g);
  r.rgb[2] = quantize_channel(s.colour.b);
  r.class_id = s.class_id;
  r.count = 0;
  r.slot = no_slot;
  return r;
}

// The factor edit's checks, shared by both implementations.
void check_factor(double factor);

}  // namespace plane_detail

std::unique_ptr<VirtualPlane::Impl> make_run_plane(const PlaneConfig& config);

}  // namespace vplane::engine
