// Cameras: one ray per pixel, in world coordinates (voxel index times
// spacing; the volume occupies the box [0, dims * spacing] and voxel i has
// its centre at (i + 1/2) * spacing). Pixel rows go from the top of the image
// down. Along every ray, t = 0 is where depth keys start counting, so a
// sample's depth key is its distance from there in sample steps.
#pragma once

#include <cstdint>
#include <string>

#include <glm/vec3.hpp>

#include "datasets/volume.h"

namespace vplane::engine {

enum class CameraKind : std::uint8_t {
  ortho_z,      // the paper's set-up: parallel rays along +z, one per voxel column
  ortho,        // parallel rays along any direction
  perspective,  // rays from an eye point
};
std::string camera_kind_name(CameraKind);

struct Ray {
  glm::dvec3 origin{0.0};
  glm::dvec3 dir{0.0, 0.0, 1.0};  // unit length
  double t0 = 0.0, t1 = 0.0;      // the part inside the volume box; empty if t0 >= t1
  bool hits() const { return t0 < t1; }
};

class Camera {
 public:
  // Width x height = dims.x x dims.y; pixel (px, py) looks down voxel column
  // (px, dims.y - 1 - py), so the volume's +y is up in the image.
  static Camera ortho_z(const datasets::Dims& dims, const glm::dvec3& spacing);
  // Parallel rays along `direction`, `up` towards the top of the image. The
  // image spans the volume's bounding sphere, divided by `zoom`.
  static Camera ortho(const datasets::Dims& dims, const glm::dvec3& spacing, const glm::dvec3& direction,
                      const glm::dvec3& up, int width, int height, double zoom = 1.0);
  // Rays from `eye` through the pixel centres, vertical field of view
  // `fovy_degrees`; eye and target in voxel coordinates (index units).
  static Camera perspective(const datasets::Dims& dims, const glm::dvec3& spacing, const glm::dvec3& eye,
                            const glm::dvec3& target, const glm::dvec3& up, double fovy_degrees, int width,
                            int height);

  CameraKind kind() const { return kind_; }
  int width() const { return width_; }
  int height() const { return height_; }
  // World length of one voxel step: the z spacing for ortho_z (samples land
  // on voxel centres), the smallest spacing otherwise.
  double voxel() const { return voxel_; }
  // Largest t at which a ray can still be inside the volume.
  double max_depth() const { return max_depth_; }
  Ray ray(int px, int py) const { return ray_at(px + 0.5, py + 0.5); }
  // The ray through a point of the image in pixel units (pixel (px, py)
  // spans [px, px + 1) x [py, py + 1)): sub-pixel rays for splatting.
  Ray ray_at(double u, double v) const;
  // Perspective: the eye; ortho: a point of the image plane.
  const glm::dvec3& origin() const { return origin_; }
  // The central view direction (unit length).
  const glm::dvec3& direction() const { return dir_; }
  // World extent of the volume box.
  const glm::dvec3& box() const { return box_; }
  std::string describe() const;

 private:
  // What every camera shares: checked volume and size, the box, the voxel.
  static Camera base(CameraKind kind, const datasets::Dims& dims, const glm::dvec3& spacing, int width, int height);

  CameraKind kind_ = CameraKind::ortho_z;
  int width_ = 0, height_ = 0;
  glm::dvec3 box_{0.0};  // world extent of the volume
  glm::dvec3 spacing_{1.0};
  glm::dvec3 origin_{0.0}, dir_{0.0, 0.0, 1.0}, right_{1.0, 0.0, 0.0}, up_{0.0, 1.0, 0.0};
  double pixel_ = 1.0;  // ortho: world size of a pixel; perspective: tan(fovy/2) * 2 / height
  double voxel_ = 1.0, max_depth_ = 0.0;
};

}  // namespace vplane::engine
