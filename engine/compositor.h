// The exact front-to-back compositor (the paper's eqs. 2-3, accumulated in
// double): the truth every approximate image in vplane is measured against.
#pragma once

#include <cmath>
#include <span>

#include <glm/vec3.hpp>
#include <glm/vec4.hpp>

#include "engine/sample.h"

namespace vplane::engine {

// Opacity for a sample spacing `ratio` times the one `o` was defined for:
// 1 - (1 - o)^ratio, computed so that tiny opacities keep their digits:
// for a whole ratio up to 16 as a sum of positive terms, otherwise as
// -expm1(ratio * log1p(-o)); o = 1 stays 1, o = 0 stays 0.
double correct_opacity(double o, double ratio);

class ExactCompositor {
 public:
  // Eqs. 2-3: C += (1 - O_acc) C_new O_new, O_acc += (1 - O_acc) O_new,
  // with 1 - O_acc kept as log transmittance: a long chain of tiny
  // opacities keeps its digits (1 - O_acc alone would round them away).
  void add(const glm::dvec3& colour, double opacity) {
    const double o = sanitize_opacity(opacity);
    ++count_;
    if (o == 0.0) return;
    const glm::dvec3 c(std::isfinite(colour.r) ? colour.r : 0.0, std::isfinite(colour.g) ? colour.g : 0.0,
                       std::isfinite(colour.b) ? colour.b : 0.0);  // no NaN reaches a pixel
    colour_ += (transmittance_ * o) * c;
    log_t_ += std::log1p(-o);
    transmittance_ = std::exp(log_t_);
  }
  void add(const Sample& s) { add(glm::dvec3(s.colour), s.opacity); }
  // The same for a sample the sampler handed out with its term
  // log1p(-opacity) (Scene::walk_to): no log1p again. Falls back to add()
  // unless the opacity is one a sample can carry, in (0, 1].
  void add(const Sample& s, double term) {
    if (!(s.opacity > 0.0 && s.opacity <= 1.0)) return add(s);
    ++count_;
    const glm::dvec3 c(std::isfinite(s.colour.r) ? s.colour.r : 0.0, std::isfinite(s.colour.g) ? s.colour.g : 0.0,
                       std::isfinite(s.colour.b) ? s.colour.b : 0.0);
    colour_ += (transmittance_ * s.opacity) * c;
    log_t_ += term;
    transmittance_ = std::exp(log_t_);
  }

  const glm::dvec3& colour() const { return colour_; }
  double alpha() const { return -std::expm1(log_t_); }
  double log_transmittance() const { return log_t_; }
  double transmittance() const { return transmittance_; }
  std::size_t count() const { return count_; }
  glm::dvec4 rgba() const { return glm::dvec4(colour_, alpha()); }

 private:
  glm::dvec3 colour_{0.0};
  double transmittance_ = 1.0;
  double log_t_ = 0.0;
  std::size_t count_ = 0;
};

// Composite of a whole sequence, front to back.
glm::dvec4 composite(std::span<const Sample> samples);

}  // namespace vplane::engine
