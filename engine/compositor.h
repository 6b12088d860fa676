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
// -expm1(ratio * log1p(-o)); o = 1 stays 1, o = 0 stays 0. Inline: the
// sampler calls it for every sample (as a call it was about 3 % of a
// render).
inline double correct_opacity(double o, double ratio) {
  o = sanitize_opacity(o);
  if (!(ratio > 0.0) || !std::isfinite(ratio)) return ratio > 0.0 ? (o > 0.0 ? 1.0 : 0.0) : 0.0;
  if (o >= 1.0) return 1.0;
  if (o == 0.0) return 0.0;
  // 1 - (1 - o)^n for a whole n as o (1 + (1 - o) + ... + (1 - o)^(n-1)):
  // positive terms, no cancellation, and no log1p and expm1 per sample for
  // the usual ratios (1 at the full level, 2, 4, ... for coarser levels).
  if (ratio <= 16.0 && ratio == std::floor(ratio)) {
    const double t = 1.0 - o;
    double sum = 1.0;
    for (int k = 1; k < static_cast<int>(ratio); ++k) sum = 1.0 + t * sum;
    return sanitize_opacity(o * sum);
  }
  return sanitize_opacity(-std::expm1(ratio * std::log1p(-o)));
}

// The transmittance T = prod (1 - O) of a front-to-back sequence, as a
// product: T near 0 keeps its digits, and after n samples it carries a
// relative error of about n 2^-53, as a sum of logs does. An opacity below
// 2^-40 (whose 1 - O may round to 1 or keep few of its digits) is collected
// as log1p(-O), counted in value() at once and folded into the product
// once the sum reaches 2^-20, so that no chain of them is lost. No log1p
// or exp for the others (the log-transmittance form paid both per sample,
// about a fifth of an exact render). Shared by ExactCompositor and the
// walks that stop on it (Scene).
class Transmittance {
 public:
  explicit Transmittance(double t = 1.0) : product_(t) {}
  double value() const { return pending_ < 0.0 ? product_ * std::exp(pending_) : product_; }
  double log() const { return std::log(product_) + pending_; }
  // o in (0, 1].
  void absorb(double o) {
    if (o >= tiny) {
      product_ *= 1.0 - o;
      return;
    }
    pending_ += std::log1p(-o);
    if (pending_ <= -fold_at) {
      product_ *= std::exp(pending_);
      pending_ = 0.0;
    }
  }

 private:
  static constexpr double tiny = 0x1p-40, fold_at = 0x1p-20;
  double product_;
  double pending_ = 0.0;  // log1p(-O) of tiny opacities not yet in product_
};

class ExactCompositor {
 public:
  // Eqs. 2-3: C += (1 - O_acc) C_new O_new, O_acc += (1 - O_acc) O_new,
  // in double, with the transmittance T = 1 - O_acc and the opacity O_acc
  // each kept as its own sum so that neither loses digits to the other:
  // O_acc accumulates the positive weights T O_new (a long chain of tiny
  // opacities keeps its digits, where 1 - T would round them away) and T
  // the products (1 - O_new) (class Transmittance).
  void add(const glm::dvec3& colour, double opacity) {
    const double o = sanitize_opacity(opacity);
    ++count_;
    if (o == 0.0) return;
    const glm::dvec3 c(std::isfinite(colour.r) ? colour.r : 0.0, std::isfinite(colour.g) ? colour.g : 0.0,
                       std::isfinite(colour.b) ? colour.b : 0.0);  // no NaN reaches a pixel
    const double w = t_.value() * o;
    colour_ += w * c;
    alpha_ += w;
    t_.absorb(o);
  }
  void add(const Sample& s) { add(glm::dvec3(s.colour), s.opacity); }

  const glm::dvec3& colour() const { return colour_; }
  double alpha() const { return alpha_ < 1.0 ? alpha_ : 1.0; }
  double transmittance() const { return t_.value(); }
  double log_transmittance() const { return t_.log(); }
  std::size_t count() const { return count_; }
  glm::dvec4 rgba() const { return glm::dvec4(colour_, alpha()); }

 private:
  glm::dvec3 colour_{0.0};
  Transmittance t_;
  double alpha_ = 0.0;
  std::size_t count_ = 0;
};

// Composite of a whole sequence, front to back.
glm::dvec4 composite(std::span<const Sample> samples);

}  // namespace vplane::engine
