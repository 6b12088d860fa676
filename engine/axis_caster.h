// Parallel rays along the z axis, one per pixel through voxel centres (the
// paper's set-up for Table I): classification by the transfer function,
// central-difference Blinn-Phong shading, opacity corrected for the voxel
// spacing. One sampler feeds both the exact compositor and the virtual
// plane, so their images differ only by how samples are composited.
#pragma once

#include <cstdint>
#include <vector>

#include <glm/vec4.hpp>

#include "datasets/transfer_function.h"
#include "datasets/volume.h"
#include "engine/sample.h"
#include "engine/virtual_plane.h"

namespace vplane::engine {

struct ShadingOptions {
  bool enabled = true;
  float ambient = 0.35f, diffuse = 0.65f, specular = 0.25f, shininess = 24.0f;
};

struct CastOptions {
  ShadingOptions shading;
  // A ray stops once its exact transmittance falls below this; explicit
  // and reported, 0 disables early termination.
  double termination = 1e-4;
};

struct CastStats {
  std::uint64_t samples = 0;       // voxels classified
  std::uint64_t composited = 0;    // non-transparent samples composited
  std::uint64_t terminated = 0;    // rays stopped by early termination
};

class AxisCaster {
 public:
  AxisCaster(const datasets::Volume& volume, const datasets::TransferFunction& tf, CastOptions options = {});

  int width() const { return static_cast<int>(volume_.dims().x); }
  int height() const { return static_cast<int>(volume_.dims().y); }

  // The samples of ray (x, y) from depth z0 on, front to back, transparent
  // ones left out; stops after the sample that brings the transmittance
  // (starting at `t0`) below the termination threshold. Depth key = z.
  void cast(int x, int y, std::int64_t z0, double t0, std::vector<Sample>& out, CastStats& stats) const;

  // The exact image (double-precision front-to-back compositing).
  std::vector<glm::vec4> render_exact(CastStats& stats) const;
  // The same rays composited on a virtual plane.
  VirtualPlane render_plane(const PlaneConfig& config, CastStats& stats) const;

 private:
  Sample shade(std::int64_t x, std::int64_t y, std::int64_t z, const datasets::TransferFunction::Sample& s) const;

  const datasets::Volume& volume_;
  const datasets::TransferFunction& tf_;
  CastOptions options_;
  double spacing_ratio_;  // z spacing over the transfer function's unit distance
};

}  // namespace vplane::engine
