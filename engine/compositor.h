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
  // in double, with the transmittance T = 1 - O_acc and the opacity O_acc
  // each kept as its own sum so that neither loses digits to the other:
  // O_acc accumulates the positive weights T O_new (a long chain of tiny
  // opacities keeps its digits, where 1 - T would round them away) and T
  // the products (1 - O_new) (T near 0 keeps its digits). An opacity below
  // 2^-40 (whose 1 - O may round to 1 or keep few of its digits) is
  // collected as log1p(-O), counted in T at once and folded into the
  // product once the sum reaches 2^-20, so that no chain of them is lost
  // either. T and alpha each carry a relative error of about n 2^-53
  // after n samples, as the sum of logs did. No log1p or exp for the rest:
  // the old log-transmittance form paid both per sample, about a fifth of
  // an exact render.
  void add(const glm::dvec3& colour, double opacity) {
    const double o = sanitize_opacity(opacity);
    ++count_;
    if (o == 0.0) return;
    const glm::dvec3 c(std::isfinite(colour.r) ? colour.r : 0.0, std::isfinite(colour.g) ? colour.g : 0.0,
                       std::isfinite(colour.b) ? colour.b : 0.0);  // no NaN reaches a pixel
    if (o >= tiny) {
      const double w = transmittance_ * o;
      colour_ += w * c;
      alpha_ += w;
      transmittance_ *= 1.0 - o;
    } else {
      const double w = transmittance() * o;
      colour_ += w * c;
      alpha_ += w;
      pending_ += std::log1p(-o);
      if (pending_ <= -fold_at) fold();
    }
  }
  void add(const Sample& s) { add(glm::dvec3(s.colour), s.opacity); }

  const glm::dvec3& colour() const { return colour_; }
  double alpha() const { return alpha_ < 1.0 ? alpha_ : 1.0; }
  double transmittance() const { return transmittance_ * (pending_ < 0.0 ? std::exp(pending_) : 1.0); }
  double log_transmittance() const { return std::log(transmittance_) + pending_; }
  std::size_t count() const { return count_; }
  glm::dvec4 rgba() const { return glm::dvec4(colour_, alpha()); }

 private:
  static constexpr double tiny = 0x1p-40, fold_at = 0x1p-20;
  void fold() {
    transmittance_ *= std::exp(pending_);
    pending_ = 0.0;
  }
  glm::dvec3 colour_{0.0};
  double transmittance_ = 1.0;
  double alpha_ = 0.0;
  double pending_ = 0.0;  // log1p(-O) of tiny opacities not yet in transmittance_
  std::size_t count_ = 0;
};

// Composite of a whole sequence, front to back.
glm::dvec4 composite(std::span<const Sample> samples);

}  // namespace vplane::engine
