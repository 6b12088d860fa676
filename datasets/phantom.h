// Seeded procedural phantoms: the sloth (a CT-like animal with every material
// of materials.h) and small stress volumes that each exercise one behaviour
// of the renderers under the default transfer function.
//
// Sloth orientation (scale-1 voxel coordinates, 128 x 197 x 128):
//   x  left-right; the body is mirror-symmetric about x = 64 except the heart,
//      which sits slightly towards low x.
//   y  the long axis: tail and hind feet at low y, head and front claws at
//      high y (arms reach forward beside the head).
//   z  depth, the direction rays travel: the back faces -z, the belly +z. A ray
//      along +z through the chest meets skin, fat, muscle, the spine and then
//      the heart, which lies in front of the spine.
// A scale-S sloth has S times the voxels per axis and the same anatomy; its
// voxel (i, j, k) samples the scale-1 position ((i, j, k) + 0.5) / S. Voxel
// spacing is 1 at every scale (positions are in voxels of the output).
//
// Stress phantoms (exact values, no noise; scale and seed are ignored apart
// from the range check on scale):
//   empty         32x32x32   air (-1000) everywhere
//   opaque-block  32x32x32   bone (1000) for x, y, z in [8, 24), air elsewhere
//   fog           32x32x2048 lung (-700) everywhere: thousands of faint samples
//   thin-sheet    32x32x32   bone in the single slice z = 16, air elsewhere
//   slabs         32x32x64   along z, repeating every 6 slices: bone (z%6 == 0),
//                            air (1, 2), bone (3, 4), air (5)
//   alternating   32x32x64   heart (300) at even z, soft tissue (80) at odd z
//   bright-voxel  32x32x32   one bone voxel at (16, 16, 16) in air
//   nonfinite     32x32x32   soft tissue with NaN at (8, 8, 8), +Inf at
//                            (16, 16, 16), -Inf at (24, 24, 24) and NaN along
//                            the whole column x = 4, y = 4
// Their labels, when requested, give each voxel the material of its value
// (soft for the non-finite voxels).
#pragma once

#include <cstdint>
#include <functional>
#include <optional>
#include <string>
#include <string_view>
#include <vector>

#include <glm/vec3.hpp>

#include "datasets/volume.h"

namespace vplane::datasets {

enum class PhantomKind {
  sloth,
  empty,
  opaque_block,
  fog,
  thin_sheet,
  slabs,
  alternating,
  bright_voxel,
  nonfinite,
};

// Command-line names: "sloth", "empty", "opaque-block", "fog", "thin-sheet",
// "slabs", "alternating", "bright-voxel", "nonfinite".
std::optional<PhantomKind> phantom_kind_from_name(std::string_view name);
std::string_view phantom_kind_name(PhantomKind kind);
std::vector<std::string_view> phantom_kind_names();  // in enum order

struct PhantomOptions {
  PhantomKind kind = PhantomKind::sloth;
  int scale = 1;           // 1..8, voxels per scale-1 voxel along each axis
  std::uint64_t seed = 1;  // changes the noise only, never the anatomy
  bool labels = true;      // also fill Phantom::labels
  // Fraction done in [0, 1], non-decreasing, ending with 1. Called from the
  // worker that finished a slice, but never concurrently (calls are
  // serialised). May be empty.
  std::function<void(double)> progress;
};

struct Phantom {
  Volume volume;
  LabelVolume labels;  // Material per voxel; empty when !PhantomOptions::labels
  std::string description;
};

// Throws InputError("phantom", ...) for a scale outside [1, 8].
Phantom make_phantom(const PhantomOptions& options);

// Voxel-space axis-aligned box, hi exclusive.
struct Box {
  glm::dvec3 lo{0.0}, hi{0.0};
};

// Regions of the sloth the experiments aim at, in voxels of the scale-S
// volume (the scale-1 boxes times S), clamped to the volume.
struct SlothGeometry {
  Box body;    // everything that is not air, claws included
  Box heart;   // bounding box of the heart
  Box middle;  // the middle third of the body box along y, full x and z
  Box chest;   // bounding box of the rib cage (lungs and heart inside it)
};

// Throws InputError("phantom", ...) for a scale outside [1, 8].
SlothGeometry sloth_geometry(int scale = 1);

}  // namespace vplane::datasets
