// The virtual plane (the paper's section "Virtual Plane"): every pixel is a
// net of K x K cells; samples arriving front to back fill vacant cells and
// own them, so a sample can later be reduced, intensified or refined without
// touching the samples in front of it (section "Tools for Selective
// Rendering", design notes section 1).
#pragma once

#include <bitset>
#include <climits>
#include <cstddef>
#include <cstdint>
#include <memory>
#include <span>
#include <string>
#include <string_view>
#include <utility>
#include <vector>

#include <glm/vec4.hpp>

#include "engine/sample.h"
#include "engine/search_path.h"

namespace vplane::engine {

enum class Layout : std::uint8_t {
  faithful,  // the paper's Virtual_cell, links included (28 bytes a cell here)
  // On the Bayer path: no cell storage at all. Sample j owns the path
  // positions [cum_{j-1}, cum_j), cum kept in its record, so an edit
  // rewrites counts, not cells (engine/run_plane.cpp). On the scan path,
  // where a share is spread over the net, a 2-byte owner slot per cell plus
  // a per-pixel slot table.
  compact,
};
enum class Policy : std::uint8_t {
  // Default. After sample j the filled count is round(N (1 - T_j)), T_j
  // exact: each count is within 1/2 cell at every depth, and the colour
  // error is at most the colour's total variation along the ray over 2N.
  carry,
  // The paper's: each sample takes floor(vacant * O) cells on its own;
  // samples with vacant * O < 1 get nothing (a thin fog renders empty).
  paper,
};
std::string_view layout_name(Layout);
std::string_view policy_name(Policy);

struct PlaneConfig {
  int width = 0;
  int height = 0;
  int rate = 8;  // K: cells per pixel side, 2..64
  Layout layout = Layout::compact;
  Policy policy = Policy::carry;
  PathKind path = PathKind::bayer;
  // Carry policy, compact layout on the Bayer path: once an edit or a
  // refinement fills the net, the samples behind the sample that filled it
  // own no cell and are dropped (EditStats::dropped_from names the first);
  // the owner of the plane continues the ray from there if cells reopen.
  // Ignored elsewhere (samples behind a full net are kept).
  bool stop_at_full = false;
};

// The paper's cell structure, field for field (natural alignment here).
struct VirtualCell {
  unsigned char red, green, blue;
  int object_num;  // depth key of the owning sample; -1 when vacant
  unsigned char class_id;
  int nearx, neary;  // next cell of the same owner along the path (-1: none)
  int hindx, hindy;  // first cell of the next owner along the ray (-1: none)
};

// What a pixel keeps of each sample it received (both layouts): opacity,
// colour, class and depth key, and how many cells the sample owns. The
// tools need the opacities of the samples behind an edited one.
struct SampleRecord {
  float opacity;
  std::uint32_t id;
  std::uint8_t rgb[3];
  std::uint8_t class_id;
  std::uint16_t count;  // cells owned
  // Compact layout on the scan path: owner slot, 0xFFFF when none. On the
  // Bayer path: the cells filled up to and including this sample (its
  // path positions are [slot - count, slot)).
  std::uint16_t slot;
};

// Which samples a selective edit applies to: pixels in a screen rectangle
// (and an optional mask), samples of the given classes (none = all) whose
// depth key lies in [id_lo, id_hi].
struct Selection {
  int x0 = 0, y0 = 0, x1 = INT_MAX, y1 = INT_MAX;  // [x0, x1) x [y0, y1)
  const std::vector<std::uint8_t>* mask = nullptr;  // width*height, non-zero = in
  std::bitset<256> classes;
  std::uint32_t id_lo = 0, id_hi = UINT32_MAX;
  // fold_classes(classes), set once by a caller that selects pixel by
  // pixel (scale_pixel); 0: folded on every call.
  std::uint64_t folded = 0;

  bool takes_class(std::uint8_t c) const { return classes.none() || classes.test(c); }
  bool takes_sample(const SampleRecord& r) const {
    return r.id >= id_lo && r.id <= id_hi && takes_class(r.class_id);
  }
};

// The classes folded onto 64 bits (bit c mod 64; all ones for no classes =
// every class): what a pixel's class mask is tested against.
std::uint64_t fold_classes(const std::bitset<256>& classes);

// A pixel whose vacant cells grew: its ray must be continued from where it
// stopped, into `vacant` cells (the reduction tool's "continue this ray").
struct Continuation {
  int x, y;
  int vacant;
};

// A pixel that a region edit (VirtualPlane::scale_region) changed.
struct PixelChange {
  int x, y;
  bool edited;                 // a selected sample changed (else samples were only dropped)
  bool reopened;               // its vacant cells grew
  std::uint32_t dropped_from;  // as EditStats::dropped_from, for this pixel
  // Its net is full after the edit: told here so that the caller need not
  // read the pixel's block again (by then out of cache in a large edit).
  bool full = false;
};

struct EditStats {
  std::size_t pixels = 0;         // pixels that held a selected sample
  std::size_t samples = 0;        // samples edited or refined
  std::size_t cells_written = 0;  // cells that changed owner
  std::size_t reopened = 0;       // pixels whose vacant cells grew
  // Whole-plane calls (scale_opacity) list the pixels to continue; the
  // per-pixel calls only count them in `reopened`.
  std::vector<Continuation> continuations;
  // Per-pixel calls with PlaneConfig::stop_at_full: the depth key of the
  // first sample dropped behind a full net (UINT32_MAX: none dropped).
  std::uint32_t dropped_from = UINT32_MAX;
  EditStats& operator+=(const EditStats& o);
};

// One coarse sample (by depth key) and the finer samples that replace it.
struct Replacement {
  std::uint32_t id;
  std::span<const Sample> fine;
};

struct PlaneBytes {
  std::size_t cells = 0;    // cell storage
  std::size_t samples = 0;  // sample records
  std::size_t index = 0;    // pixel table, slot tables, bookkeeping
  std::size_t spare = 0;    // held but unused: capacity, freed blocks, chunk ends
  std::size_t image = 0;    // the resolved image the plane keeps (16 bytes a pixel)
  std::size_t total() const { return cells + samples + index + spare + image; }
};

class VirtualPlane {
 public:
  explicit VirtualPlane(const PlaneConfig& config);
  ~VirtualPlane();
  VirtualPlane(VirtualPlane&&) noexcept;
  VirtualPlane& operator=(VirtualPlane&&) noexcept;

  // A deep copy (for timing an edit repeatedly from the same state).
  VirtualPlane clone() const;

  const PlaneConfig& config() const;
  int cells_per_pixel() const { return config().rate * config().rate; }
  const SearchPath& path() const;

  // Append samples to a pixel, front to back (ids strictly increasing).
  // Returns the cells written. A pixel gets memory on its first sample.
  std::size_t fill(int x, int y, std::span<const Sample> samples);

  // The tools on one sample (by depth key) of one pixel.
  EditStats set_opacity(int x, int y, std::uint32_t id, double opacity);
  EditStats reduce(int x, int y, std::uint32_t id, double opacity);     // opacity <= current
  EditStats intensify(int x, int y, std::uint32_t id, double opacity);  // opacity >= current
  EditStats refine(int x, int y, std::span<const Replacement> replacements);
  // Samples at depth keys the pixel does not hold yet, placed between the
  // ones it holds (a refined segment whose coarse sample was transparent):
  // each is a zero-opacity sample intensified to its opacity. Allocates the
  // pixel if it had no samples.
  EditStats insert(int x, int y, std::span<const Sample> samples);
  // With PlaneConfig::stop_at_full: drops the samples behind the one that
  // fills the net (they own no cell), e.g. before a refinement, so that no
  // finer sample is taken where none can own a cell; EditStats::dropped_from
  // names the first. Does nothing otherwise.
  EditStats drop_behind_full(int x, int y);
  // The same with samples given by their index in samples(x, y), front to
  // back (no search by depth key).
  EditStats set_opacities_at(int x, int y, std::span<const std::pair<std::size_t, double>> edits);
  // Several samples of one pixel at once, (id, opacity) front to back: one
  // rebalance of the pixel instead of one per sample.
  EditStats set_opacities(int x, int y, std::span<const std::pair<std::uint32_t, double>> edits);

  // Selective edit: every selected sample gets O' = min(1, factor * O)
  // (factor < 1 reduces, > 1 intensifies), as one call.
  EditStats scale_opacity(const Selection& selection, double factor);
  // The same on one pixel, which the caller has found inside its region:
  // the selection's classes and depth range are tested inside the plane's
  // own pass (its rectangle and mask are not looked at). A pixel that holds
  // no sample the selection can take costs O(1).
  EditStats scale_pixel(int x, int y, const Selection& selection, double factor);
  // scale_opacity over the selection's rectangle and mask, on the calling
  // thread, without a call per pixel: each pixel it changed is appended to
  // `changed` (which keeps its capacity, so that a caller reusing it makes
  // no allocation). EditStats::continuations and dropped_from stay empty:
  // `changed` says it per pixel. Calls on disjoint rectangles may run on
  // different threads.
  EditStats scale_region(const Selection& selection, double factor, std::vector<PixelChange>& changed);

  // Pixel colour = mean of the cells' colours, alpha = filled / N. The
  // plane keeps its image: every call above that changes a pixel's cells
  // resolves that pixel before it returns (O(1) on the default layout,
  // whose colour sums the tools keep; O(N) on the explicit nets), so that
  // a tool's time includes the image it leaves, as the other methods'
  // renders and edits do. pixel() and image() read it.
  glm::vec4 pixel(int x, int y) const;
  const std::vector<glm::vec4>& image() const { return image_; }
  bool allocated(int x, int y) const;
  int filled(int x, int y) const;
  // Transmittance of everything the pixel received: the product of
  // (1 - O) in order (engine::absorb), from which the carry counts come.
  double transmittance(int x, int y) const;
  std::span<const SampleRecord> samples(int x, int y) const;
  // Depth key of the owner of cell c (x + K y) of a pixel, -1 when vacant.
  std::int64_t cell_owner(int x, int y, int c) const;

  PlaneBytes bytes() const;
  std::size_t allocated_pixels() const;
  // Filling and editing distinct pixels from different threads is safe;
  // whole-plane calls (scale_opacity, image, validate) are not concurrent.
  // Every invariant of the cells (counts, owners, links, slots, and the
  // policy's own counts); returns the first violation, empty when none.
  std::string validate() const;

  struct Impl;

 private:
  friend struct PlaneTesting;  // engine/plane_impl.h: corrupting a pixel, to test validate()
  explicit VirtualPlane(std::unique_ptr<Impl> impl);
  // image_[pixel] = impl_->pixel(x, y), after a call that may have changed it.
  void resolve(int x, int y);
  std::size_t at(int x, int y) const {
    return static_cast<std::size_t>(y) * static_cast<std::size_t>(config().width) + static_cast<std::size_t>(x);
  }
  std::unique_ptr<Impl> impl_;
  std::vector<glm::vec4> image_;
};

// The colour error bound of the carry policy for one ray, per channel:
// (1 / 2N) sum_j |C_j - C_{j+1}| (C_{n+1} = 0), the largest over channels,
// with colours as the cells hold them (8 bits).
double carry_bound(std::span<const SampleRecord> samples, int cells);
// The same for a ray's samples as a renderer produces them (colours
// quantized as the cells would hold them).
double carry_bound(std::span<const Sample> samples, int cells);

}  // namespace vplane::engine
