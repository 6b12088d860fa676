// Axis-aligned parallel ray casting through voxel centres.
#include "engine/axis_caster.h"

#include <algorithm>
#include <cmath>
#include <stdexcept>

#include <glm/common.hpp>
#include <glm/geometric.hpp>
#include <tbb/blocked_range.h>
#include <tbb/parallel_for.h>

#include "engine/compositor.h"

namespace vplane::engine {

AxisCaster::AxisCaster(const datasets::Volume& volume, const datasets::TransferFunction& tf, CastOptions options)
    : volume_(volume), tf_(tf), options_(options) {
  const auto& d = volume.dims();
  if (d.x <= 0 || d.y <= 0 || d.z <= 0) throw std::invalid_argument("ray caster: empty volume");
  if (d.x > 65535 || d.y > 65535 || d.z > UINT32_MAX) throw std::invalid_argument("ray caster: volume too large");
  spacing_ratio_ = volume.spacing().z / tf.unit_distance();
}

Sample AxisCaster::shade(std::int64_t x, std::int64_t y, std::int64_t z,
                         const datasets::TransferFunction::Sample& s) const {
  Sample out;
  out.opacity = correct_opacity(s.opacity, spacing_ratio_);
  out.class_id = static_cast<std::uint8_t>(s.class_id);
  out.id = static_cast<std::uint32_t>(z);
  glm::vec3 c = s.colour;
  if (options_.shading.enabled) {
    const auto& d = volume_.dims();
    auto at = [&](std::int64_t i, std::int64_t j, std::int64_t k) {
      i = std::clamp<std::int64_t>(i, 0, d.x - 1);
      j = std::clamp<std::int64_t>(j, 0, d.y - 1);
      k = std::clamp<std::int64_t>(k, 0, d.z - 1);
      const float v = volume_.at(i, j, k);
      return std::isfinite(v) ? v : 0.0f;
    };
    const glm::dvec3 sp = volume_.spacing();
    glm::vec3 g(static_cast<float>((at(x + 1, y, z) - at(x - 1, y, z)) / (2.0 * sp.x)),
                static_cast<float>((at(x, y + 1, z) - at(x, y - 1, z)) / (2.0 * sp.y)),
                static_cast<float>((at(x, y, z + 1) - at(x, y, z - 1)) / (2.0 * sp.z)));
    const float len = glm::length(g);
    // Headlight along the view direction (-z seen from the viewer).
    const ShadingOptions& sh = options_.shading;
    float lit = sh.ambient + sh.diffuse;
    if (len > 1e-6f) {
      const glm::vec3 n = g / len;
      const float ndl = std::abs(n.z);  // light = view = z axis, two-sided
      lit = sh.ambient + sh.diffuse * ndl;
      c = c * lit + glm::vec3(sh.specular * std::pow(ndl, sh.shininess));
    } else {
      c = c * lit;
    }
    c = glm::clamp(c, glm::vec3(0.0f), glm::vec3(1.0f));
  }
  out.colour = c;
  return out;
}

void AxisCaster::cast(int x, int y, std::int64_t z0, double t0, std::vector<Sample>& out, CastStats& stats) const {
  const std::int64_t nz = volume_.dims().z;
  double log_t = std::log(std::max(t0, 1e-300));
  const double stop = options_.termination > 0.0 ? std::log(options_.termination) : -INFINITY;
  for (std::int64_t z = z0; z < nz; ++z) {
    ++stats.samples;
    const auto s = tf_.lookup(volume_.at(x, y, z));
    if (s.class_id < 0 || !(s.opacity > 0.0f)) continue;
    out.push_back(shade(x, y, z, s));
    ++stats.composited;
    log_t += std::log1p(-out.back().opacity);
    if (log_t < stop) {
      ++stats.terminated;
      break;
    }
  }
}

std::vector<glm::vec4> AxisCaster::render_exact(CastStats& stats) const {
  const int w = width(), h = height();
  std::vector<glm::vec4> img(static_cast<std::size_t>(w) * h);
  std::vector<CastStats> rows(static_cast<std::size_t>(h));
  // Rows are independent; per-row counters are summed in row order, so the
  // image and the counters do not depend on the thread count.
  tbb::parallel_for(tbb::blocked_range<int>(0, h), [&](const tbb::blocked_range<int>& r) {
    std::vector<Sample> s;
    for (int y = r.begin(); y < r.end(); ++y)
      for (int x = 0; x < w; ++x) {
        s.clear();
        cast(x, y, 0, 1.0, s, rows[static_cast<std::size_t>(y)]);
        const glm::dvec4 c = composite(s);
        img[static_cast<std::size_t>(y) * w + x] = glm::vec4(c);
      }
  });
  for (const auto& r : rows) {
    stats.samples += r.samples;
    stats.composited += r.composited;
    stats.terminated += r.terminated;
  }
  return img;
}

VirtualPlane AxisCaster::render_plane(const PlaneConfig& config, CastStats& stats) const {
  PlaneConfig c = config;
  c.width = width();
  c.height = height();
  VirtualPlane vp(c);
  std::vector<Sample> s;
  for (int y = 0; y < c.height; ++y)
    for (int x = 0; x < c.width; ++x) {
      s.clear();
      cast(x, y, 0, 1.0, s, stats);
      vp.fill(x, y, s);
    }
  return vp;
}

}  // namespace vplane::engine
