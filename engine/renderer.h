// Three renderers on one sampler (engine/scene.h), so that differences in
// time and memory come from their data structures alone:
//
//   exact     the exact compositor; every change re-renders from scratch
//             (what a transfer-function change costs in today's tools);
//   vp        the virtual plane with its tools (engine/virtual_plane.h);
//   sb        the sample buffer of Ke and Chang (1993) as the paper built it:
//             a linked list of sample nodes per ray, one for every sample
//             (transparent ones too, unless asked for visible ones only); an
//             edit changes node opacities and recomposites the list front to
//             back;
//   sb-array  the same algorithm on one contiguous array per ray.
//
// Every renderer keeps its own SceneState: edits and refinements apply
// cumulatively, in order, and the exact renderer's image of the same state
// is the truth the others are measured against.
#pragma once

#include <memory>
#include <optional>
#include <span>
#include <string>
#include <string_view>
#include <utility>
#include <vector>

#include <glm/vec4.hpp>

#include "engine/scene.h"
#include "engine/splat.h"
#include "engine/virtual_plane.h"

namespace vplane::engine {

enum class Method : std::uint8_t { exact, vp, sb, sb_array, splat_exact, splat_vp };
std::string_view method_name(Method);
std::optional<Method> method_from_name(std::string_view);
std::vector<std::string_view> method_names();
// Splatting (engine/splat.h) rather than ray casting.
inline bool is_splat(Method m) { return m == Method::splat_exact || m == Method::splat_vp; }
// The exact renderer a method's images are measured against: the exact ray
// caster for ray casting, the exact splat for splatting.
inline Method reference_method(Method m) { return is_splat(m) ? Method::splat_exact : Method::exact; }

// Bytes held, by structure, as the structures count them. `parts` add up
// to the total; `info` are other views of the same bytes (e.g. nodes by
// sizeof, where `parts` has them as the heap holds them) or the sizes they
// are made of (bytes per node), not added.
struct Bytes {
  std::vector<std::pair<std::string, std::size_t>> parts;
  std::vector<std::pair<std::string, std::size_t>> info;
  std::size_t total() const;
  std::size_t part(const std::string& name) const;  // parts, then info; 0 if absent
  std::string describe() const;  // "cells 123, samples 456 (nodes by sizeof 789)"
};

// Depth keys [lo, hi) of one ray.
struct KeySpan {
  std::uint32_t lo, hi;
};

class Renderer {
 public:
  virtual ~Renderer() = default;
  virtual Method method() const = 0;
  // Renders the scene in the renderer's state from scratch (the initial
  // image: the state's base level, no refinements yet).
  virtual void render(Counters& counters) = 0;
  // Reduction or intensification of the selected samples.
  virtual void edit(const OpacityEdit& edit, Counters& counters) = 0;
  // Refinement of a region and depth range to a finer level.
  virtual void refine(const Refinement& refinement, Counters& counters) = 0;
  // Progressive refinement, pixel by pixel: every listed pixel (index
  // y * width + x) samples its whole ray at `level` from now on (the
  // state's pixel-level table); pixels already at that level or finer are
  // left alone. The same image as one full-depth Refinement per pixel.
  // Throws std::invalid_argument for a bad level or pixel index.
  virtual void refine_pixels(std::span<const std::uint32_t> pixels, int level, Counters& counters) = 0;
  // Adaptive progressive refinement, front to back: each listed pixel
  // samples level 0 in front of depth key `until` from now on (the state's
  // fine_until; `until` a multiple of the coarsest level's factor, beyond
  // the pixel's present front). vp replaces the coarse samples there
  // through newstp, sb inserts nodes, exact re-renders the pixel. Throws
  // std::invalid_argument for a bad pixel or key, std::logic_error where
  // the renderer does not offer it (splatting).
  struct FrontRefinement {
    std::uint32_t pixel;  // y * width + x
    std::uint32_t until;
  };
  virtual void refine_fronts(std::span<const FrontRefinement> list, Counters& counters);
  // Adaptive progressive refinement out of order: each listed pixel
  // samples level 0 in its segments of keys [lo, hi) from now on, wherever
  // they lie behind its front (SceneState::fine_bits; lo and hi multiples
  // of the coarsest level's factor, lo < hi). Segments already at level 0
  // stay so. The structures replace the coarse samples there as for
  // refine_fronts. Throws std::invalid_argument for a bad pixel or key,
  // std::logic_error where the renderer does not offer it (splatting).
  struct SegmentRefinement {
    std::uint32_t pixel;  // y * width + x
    std::uint32_t lo, hi;
  };
  virtual void refine_segments(std::span<const SegmentRefinement> list, Counters& counters);
  // What each sample of pixel (x, y) contributes to it, front to back, as
  // the structure knows it: vp the fraction of the K x K cells the sample
  // owns, sb its opacity times the transmittance in front of it. False
  // when the renderer keeps no samples (exact). The progressive schedule's
  // error estimate reads it.
  struct Contribution {
    std::uint32_t key;
    float weight;
    float opacity = 0.0f;          // the stored sample's
    std::uint8_t rgb[3] = {0, 0, 0};  // its colour, 8 bits a channel
  };
  virtual bool contributions(int x, int y, std::vector<Contribution>& out) const {
    (void)x, (void)y;
    out.clear();
    return false;
  }
  // The transmittance of pixel (x, y) in front of depth key `key`, as the
  // structure composites it (1 when it keeps no samples), and a bound on
  // how far its image can lie from the exact composite of its own samples
  // (vp: the carry rounding and 8-bit colours; 0 for the others). What the
  // adaptive progressive schedule's error bound reads.
  virtual double transmittance_before(int x, int y, std::uint32_t key) const {
    (void)x, (void)y, (void)key;
    return 1.0;
  }
  // The key just behind the first sample at or past key `from` after which
  // the structure's transmittance of pixel (x, y) is below t; UINT32_MAX
  // when it never falls that low (or the renderer keeps no samples).
  virtual std::uint32_t key_below(int x, int y, std::uint32_t from, double t) const {
    (void)x, (void)y, (void)from, (void)t;
    return UINT32_MAX;
  }
  virtual double rounding_bound(int x, int y) const {
    (void)x, (void)y;
    return 0.0;
  }
  // Premultiplied RGBA, row 0 at the top.
  virtual std::vector<glm::vec4> image() const = 0;
  // The image `zoom` times the scene's size per axis, from the same
  // structure (splatting: a compression frame of K / zoom cells); zoom 1
  // is image(). Throws std::invalid_argument for a zoom not offered.
  virtual int max_zoom() const { return 1; }
  virtual std::vector<glm::vec4> image_at(int zoom) const;
  virtual Bytes bytes() const = 0;
  // The structure's own invariants (the virtual plane's cells); the first
  // violation, empty when none.
  virtual std::string validate() const { return {}; }
  virtual std::unique_ptr<Renderer> clone() const = 0;

  const Scene& scene() const { return scene_; }
  const SceneState& state() const { return state_; }

 protected:
  Renderer(const Scene& scene, SceneState state) : scene_(scene), state_(std::move(state)) {
    // Room for the edits and refinements that follow: a copied list has no
    // spare capacity, and recording an edit would allocate inside it.
    state_.edits.reserve(state_.edits.size() + 8);
    state_.refinements.reserve(state_.refinements.size() + 8);
  }
  // Every method's clone, made by copying or through the constructor
  // above, gets that room.
  Renderer(const Renderer& o) : Renderer(o.scene_, o.state_) {}
  // Throws std::invalid_argument for an edit or refinement the scene cannot
  // take (factor not finite or < 0, region outside the image, level not
  // finer than the base).
  void check(const OpacityEdit& e) const;
  void check(const Refinement& r) const;
  // Lowers the pixel levels of `pixels` to `level` in the state; returns the
  // pixels whose level changed (each once). Throws for a bad level or index.
  std::vector<std::uint32_t> lower_pixel_levels(std::span<const std::uint32_t> pixels, int level);
  // A refinement of the whole image and depth to `level` (what a pixel in
  // refine_pixels goes through).
  Refinement whole(int level) const;
  // For renderers that refine pixel by pixel: records the refinement (or
  // the new pixel levels) in the state and calls
  // f(x, y, state before, refinement, counters) for each pixel concerned.
  template <class F>
  void refine_region(const Refinement& r, Counters& counters, F&& f);
  template <class F>
  void refine_listed(std::span<const std::uint32_t> pixels, int level, Counters& counters, F&& f);
  // Checks `list` and moves the fronts in the state; returns the pixels
  // whose front moved, each once, in index order.
  std::vector<std::uint32_t> advance_fronts(std::span<const FrontRefinement> list);
  template <class F>
  void refine_listed_fronts(std::span<const FrontRefinement> list, Counters& counters, F&& f);
  // Checks `list` and sets the segments' bits in the state. Returns the
  // pixels with a segment that became fine, each once, in index order;
  // `spans` gets their new fine key spans (front to back, adjacent ones
  // merged), pixel i's from starts[i] to starts[i + 1].
  std::vector<std::uint32_t> advance_segments(std::span<const SegmentRefinement> list, std::vector<KeySpan>& spans,
                                              std::vector<std::size_t>& starts);
  // Calls f(x, y, state before, new fine spans, counters) for each pixel
  // whose segments changed.
  template <class F>
  void refine_listed_segments(std::span<const SegmentRefinement> list, Counters& counters, F&& f);

  const Scene& scene_;
  SceneState state_;
};

enum class VpRays : std::uint8_t {
  // Rays stop a little behind the point where the net is full (no later
  // sample can own a cell): where the transmittance falls to a quarter of
  // the full net's (full_reserve), the reserve an edit that raises it up
  // to 4 x finds in the plane. Edits and refinements drop what they leave
  // behind a full net, and a later edit that reopens cells continues the
  // ray.
  full,
  // Rays run to the scene's threshold, as the other methods' do, so that a
  // reduction finds the samples behind a full net in the plane instead of
  // walking the volume again; edits and refinements drop what lies behind
  // a full net, and a refinement takes no finer sample there.
  threshold,
  // Nothing is dropped (what the other two are checked against).
  keep,
};
std::string_view vp_rays_name(VpRays);
// VpRays::full's reserve, as a factor on the full net's transmittance,
// chosen by measurement (results/README.md: 1, 0.5, 0.25 and 0.1 side by
// side).
inline constexpr double full_reserve = 0.25;

struct RendererOptions {
  PlaneConfig plane;  // vp: rate, layout, policy, path (width/height from the scene)
  // sb, sb-array: a node for every sample along the ray, as the paper's
  // baseline (all), or for the visible samples only.
  Keep sb_samples = Keep::all;
  // splat-vp, splat-exact: the footprints and the zoom (splat-vp: nets of
  // K / zoom cells, images at zooms dividing it).
  SplatOptions splat;
  // vp, carry policy: where rays stop and what the plane keeps behind a
  // full net. The images are the same bit for bit in every mode. Rays
  // stop just behind the full net by default: 5 % fewer samples in the
  // sloth's first render, which brings it to within 3 % of exact's time, and a
  // reserve that spares the Table I reduction its re-walks
  // (results/README.md).
  VpRays vp_rays = VpRays::full;
};

std::unique_ptr<Renderer> make_renderer(Method method, const Scene& scene, const SceneState& state,
                                        const RendererOptions& options = {});

// ---- shared by the renderers ----------------------------------------------

// Below this many pixels an edit runs on the calling thread: starting the
// thread pool costs 50 to 90 us, more than a small edit (a few tens of ns a
// pixel). A refinement samples the volume, microseconds a pixel: it goes
// parallel from 64 pixels on.
inline constexpr std::int64_t serial_pixels = 1024;
inline constexpr std::int64_t serial_sampling_pixels = 64;

// Calls f(x, y, counters) for every pixel of [x0, x1) x [y0, y1), in
// parallel over tiles (on the calling thread below `serial_below` pixels);
// the counters are summed into `total`. f must touch only memory of its own
// pixel.
template <class F>
void for_pixels(int x0, int y0, int x1, int y1, Counters& total, F&& f, std::int64_t serial_below = serial_pixels);
// Calls f(ya, yb, counters) on bands of rows covering [y0, y1) of a region
// of `pixels` pixels: one band on the calling thread below serial_pixels,
// else bands of 8 rows in parallel.
template <class F>
void for_rows(int y0, int y1, std::int64_t pixels, Counters& total, F&& f);
// The same for a list of pixel indices (y * width + x).
template <class F>
void for_pixel_list(std::span<const std::uint32_t> pixels, int width, Counters& total, F&& f);

// The segments of pixel (x, y), under `before`, that refinement r replaces:
// keys in [r.key_lo, r.key_hi) below `end` (where the ray stopped), sampled
// coarser than r.level. Each as [lo, hi) in depth keys, front to back.
void refined_segments(const Scene& scene, const SceneState& before, const Refinement& r, int x, int y,
                      std::uint32_t end, std::vector<KeySpan>& out);
// The same for several spans of keys to level 0 (refine_segments), each
// span's segments appended in order.
void refined_spans(const Scene& scene, const SceneState& before, std::span<const KeySpan> spans, int x, int y,
                   std::uint32_t end, std::vector<KeySpan>& out);

// The bytes of a virtual plane and its ray ends, as vp and splat-vp report them.
Bytes plane_bytes(const VirtualPlane* plane, const std::vector<RayEnd>& ends);

// Resumable rays on a virtual plane (vp, splat-vp): a ray that stopped by
// early termination at `end` is continued if its pixel's transmittance is
// back at or above stop_t; walk(from, t, out) appends the samples from key
// `from` on, the transmittance so far t, and returns where the ray stops now.
template <class Walk>
void continue_reopened(VirtualPlane& plane, RayEnd& end, int x, int y, double stop_t, Counters& c, Walk&& walk);
// A refinement's result at one pixel: the coarse samples replaced, the fine
// samples of segments the pixel held nothing for inserted, the ray
// continued if it reopened. False (nothing done) when both lists are empty.
template <class Walk>
bool apply_refinement(VirtualPlane& plane, int x, int y, std::span<const Replacement> reps,
                      std::span<const Sample> added, RayEnd& end, double stop_t, Counters& c, Walk&& walk);

}  // namespace vplane::engine

#include "engine/renderer_impl.h"
