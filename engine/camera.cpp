#include "engine/camera.h"

#include <algorithm>
#include <cmath>
#include <sstream>
#include <stdexcept>

#include <glm/geometric.hpp>

namespace vplane::engine {

namespace {

void check_volume(const datasets::Dims& d, const glm::dvec3& sp) {
  if (d.x <= 0 || d.y <= 0 || d.z <= 0) throw std::invalid_argument("camera: empty volume");
  if (!(sp.x > 0 && sp.y > 0 && sp.z > 0) || !std::isfinite(sp.x + sp.y + sp.z))
    throw std::invalid_argument("camera: voxel spacing must be positive");
}

void check_size(int w, int h) {
  if (w <= 0 || h <= 0 || w > 65535 || h > 65535)
    throw std::invalid_argument("camera: image size must be between 1x1 and 65535x65535");
}

// Ray against the box [0, b]: the parameter interval inside it.
void clip(Ray& r, const glm::dvec3& b) {
  double t0 = -INFINITY, t1 = INFINITY;
  for (int a = 0; a < 3; ++a) {
    if (r.dir[a] == 0.0) {
      if (r.origin[a] < 0.0 || r.origin[a] > b[a]) {
        r.t0 = r.t1 = 0.0;
        return;
      }
      continue;
    }
    double u = (0.0 - r.origin[a]) / r.dir[a], v = (b[a] - r.origin[a]) / r.dir[a];
    if (u > v) std::swap(u, v);
    t0 = std::max(t0, u);
    t1 = std::min(t1, v);
  }
  r.t0 = std::max(t0, 0.0);
  r.t1 = t1;
  if (!(r.t0 < r.t1)) r.t0 = r.t1 = 0.0;
}

glm::dvec3 unit_or_throw(const glm::dvec3& v, const char* what) {
  const double l = glm::length(v);
  if (!std::isfinite(l)) throw std::invalid_argument(std::string("camera: ") + what + " is too long (coordinates beyond 1e150)");
  if (!(l > 1e-12)) throw std::invalid_argument(std::string("camera: ") + what + " must be a non-zero vector");
  return v / l;
}

// Right and up vectors for a view direction; `up` need not be orthogonal.
void frame(const glm::dvec3& dir, const glm::dvec3& up_hint, glm::dvec3& right, glm::dvec3& up) {
  glm::dvec3 u = unit_or_throw(up_hint, "up");
  if (std::abs(glm::dot(u, dir)) > 0.999999) throw std::invalid_argument("camera: up must not be parallel to the view direction");
  right = glm::normalize(glm::cross(dir, u));
  up = glm::cross(right, dir);
}

}  // namespace

std::string camera_kind_name(CameraKind k) {
  switch (k) {
    case CameraKind::ortho_z: return "ortho-z";
    case CameraKind::ortho: return "ortho";
    case CameraKind::perspective: return "persp";
  }
  return "?";
}

Camera Camera::base(CameraKind kind, const datasets::Dims& d, const glm::dvec3& sp, int w, int h) {
  check_volume(d, sp);
  check_size(w, h);
  Camera c;
  c.kind_ = kind;
  c.width_ = w;
  c.height_ = h;
  c.spacing_ = sp;
  c.box_ = glm::dvec3(double(d.x), double(d.y), double(d.z)) * sp;
  c.voxel_ = std::min({sp.x, sp.y, sp.z});
  return c;
}

Camera Camera::ortho_z(const datasets::Dims& d, const glm::dvec3& sp) {
  Camera c = base(CameraKind::ortho_z, d, sp, static_cast<int>(std::min<std::int64_t>(d.x, 1 << 20)),
                  static_cast<int>(std::min<std::int64_t>(d.y, 1 << 20)));
  c.voxel_ = sp.z;  // samples land on voxel centres
  c.max_depth_ = c.box_.z;
  return c;
}

Camera Camera::ortho(const datasets::Dims& d, const glm::dvec3& sp, const glm::dvec3& direction,
                     const glm::dvec3& up, int w, int h, double zoom) {
  if (!(zoom > 0.0) || !std::isfinite(zoom)) throw std::invalid_argument("camera: zoom must be positive");
  Camera c = base(CameraKind::ortho, d, sp, w, h);
  c.dir_ = unit_or_throw(direction, "view direction");
  frame(c.dir_, up, c.right_, c.up_);
  const double radius = 0.5 * glm::length(c.box_);
  // The image plane touches the bounding sphere in front of the volume.
  c.origin_ = 0.5 * c.box_ - c.dir_ * radius;
  c.pixel_ = 2.0 * radius / zoom / std::max(w, h);
  c.max_depth_ = 2.0 * radius;
  return c;
}

Camera Camera::perspective(const datasets::Dims& d, const glm::dvec3& sp, const glm::dvec3& eye,
                           const glm::dvec3& target, const glm::dvec3& up, double fovy, int w, int h) {
  if (!(fovy > 0.0 && fovy < 180.0)) throw std::invalid_argument("camera: field of view must be in (0, 180) degrees");
  if (!std::isfinite(eye.x + eye.y + eye.z) || !std::isfinite(target.x + target.y + target.z))
    throw std::invalid_argument("camera: eye and target must be finite");
  Camera c = base(CameraKind::perspective, d, sp, w, h);
  c.origin_ = eye * sp;
  c.dir_ = unit_or_throw(target * sp - c.origin_, "target - eye");
  frame(c.dir_, up, c.right_, c.up_);
  c.pixel_ = 2.0 * std::tan(fovy * M_PI / 360.0) / h;
  // Farthest box corner from the eye.
  double far = 0.0;
  for (int i = 0; i < 8; ++i) {
    const glm::dvec3 corner((i & 1) ? c.box_.x : 0.0, (i & 2) ? c.box_.y : 0.0, (i & 4) ? c.box_.z : 0.0);
    far = std::max(far, glm::length(corner - c.origin_));
  }
  c.max_depth_ = far;
  return c;
}

Ray Camera::ray_at(double pu, double pv) const {
  Ray r;
  switch (kind_) {
    case CameraKind::ortho_z: {
      r.origin = glm::dvec3(pu * spacing_.x, (height_ - pv) * spacing_.y, 0.0);
      r.dir = glm::dvec3(0.0, 0.0, 1.0);
      if (r.origin.x < 0.0 || r.origin.x > box_.x || r.origin.y < 0.0 || r.origin.y > box_.y) return r;
      r.t0 = 0.0;
      r.t1 = box_.z;
      return r;
    }
    case CameraKind::ortho: {
      const double u = (pu - 0.5 * width_) * pixel_, v = (0.5 * height_ - pv) * pixel_;
      r.origin = origin_ + right_ * u + up_ * v;
      r.dir = dir_;
      break;
    }
    case CameraKind::perspective: {
      const double u = (pu - 0.5 * width_) * pixel_, v = (0.5 * height_ - pv) * pixel_;
      r.origin = origin_;
      r.dir = glm::normalize(dir_ + right_ * u + up_ * v);
      break;
    }
  }
  clip(r, box_);
  return r;
}

std::string Camera::describe() const {
  std::ostringstream s;
  s << camera_kind_name(kind_) << " " << width_ << "x" << height_;
  if (kind_ != CameraKind::ortho_z)
    s << " dir (" << dir_.x << ", " << dir_.y << ", " << dir_.z << ") up (" << up_.x << ", " << up_.y << ", " << up_.z << ")";
  return s.str();
}

}  // namespace vplane::engine
