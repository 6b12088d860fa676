// The arithmetic of the selective tools in forms that cannot divide by zero,
// go negative or overflow (design notes sections 1-3).
#pragma once

#include <algorithm>
#include <cmath>
#include <cstdint>
#include <limits>
#include <span>
#include <vector>

namespace vplane::engine {

// 1 - prod(1 - o_i) for an accumulated L = sum log1p(-o_i) <= 0.
inline double opacity_of_log_transmittance(double log_t) {
  const double a = -std::expm1(log_t);
  return a > 0.0 ? (a < 1.0 ? a : 1.0) : 0.0;
}

// The bounded ("carry") rounding policy: after the samples whose
// transmittance is t, round(N (1 - t)) cells are filled. Each count is
// within 1/2 of the exact one, at every depth. The plane's t is the plain
// product of (1 - O) in double, in order (no log1p per sample): relative
// error at most n 2^-53 after n samples, which moves a count only at a
// rounding tie.
inline int carry_filled(double t, int cells) {
  const double f = t < 1.0 ? (t > 0.0 ? 1.0 - t : 1.0) : 0.0;  // in [0, 1]
  // f * cells + 1/2 >= 1/2: truncation is the floor (and cheaper than
  // std::floor on the x86-64 baseline, which lacks roundsd).
  const int c = static_cast<int>(f * cells + 0.5);
  return c >= cells ? cells : c;
}

// The transmittance after one more sample of opacity o, as the plane and
// the walks that fill it multiply it.
inline double absorb(double t, float o) { return t * (1.0 - double(o)); }

// carry_filled as compares: the exact thresholds of t at which each count
// is reached, found once per N by bisection over the doubles (carry_filled
// is non-increasing in t), so count(t) == carry_filled(t, N) bit for bit.
class CarryTable {
 public:
  explicit CarryTable(int cells);
  int cells() const { return n_; }
  int count(double t) const;
  // The same count, walking up from a count known not to exceed it (counts
  // only grow along a ray): amortised O(1) per sample.
  int count_from(double t, int at_least) const {
    int c = at_least;
    while (c < n_ && u_[static_cast<std::size_t>(c)] >= t) ++c;
    return c;
  }
  // The same count, given a guess (a sample's count before an edit, placed
  // after the new count in front of it) and a count known not to exceed
  // it: a few compares when the guess is near, then a binary search on the
  // side it is wrong.
  int count_near(double t, int guess, int at_least) const {
    const double* b = u_.data();
    const auto reached = [t](double v) { return v >= t; };
    int c = guess < at_least ? at_least : (guess > n_ ? n_ : guess);
    if (c > at_least && !(b[c - 1] >= t)) {  // count < c
      for (int i = 0; i < 3; ++i) {
        --c;
        if (c == at_least || b[c - 1] >= t) return c;
      }
      return static_cast<int>(std::partition_point(b + at_least, b + c - 1, reached) - b);
    }
    for (int i = 0; i < 3; ++i) {
      if (c == n_ || !(b[c] >= t)) return c;
      ++c;
    }
    return static_cast<int>(std::partition_point(b + c, b + n_, reached) - b);
  }
  // The net is full (count(t) == cells()) exactly when t <= full_at().
  double full_at() const { return u_.back(); }
  // A walk that stops once its transmittance falls below this stops
  // exactly where the net fills.
  double full_below() const { return std::nextafter(u_.back(), std::numeric_limits<double>::infinity()); }

 private:
  int n_;
  std::vector<double> u_;  // u_[k - 1]: the largest t with carry_filled(t) >= k (decreasing in k)
};

// The paper's rounding: of `cells` candidates, a sample of fraction f takes
// one every 1/f, i.e. floor(cells * f) of them, each sample on its own.
inline int paper_share(int cells, double f) {
  if (!(f > 0.0) || cells <= 0) return 0;
  if (f >= 1.0) return cells;
  const double c = std::floor(cells * f + 1e-9);  // 1e-9: exact products stay exact
  return c >= cells ? cells : static_cast<int>(c);
}

// Intensification of A from o_a to o_new > o_a: the fraction of every cell
// behind A (owned or vacant) that A takes, q = (o_new - o_a) / (1 - o_a).
inline double intensify_fraction(double o_a, double o_new) {
  if (!(o_new > o_a)) return 0.0;
  if (o_a >= 1.0) return 0.0;
  return std::clamp((o_new - o_a) / (1.0 - o_a), 0.0, 1.0);
}

// Refinement: the fraction f_i of A's cells not yet given to B_1..B_{i-1}
// that B_i takes, f_i = o_i / (1 - prod_{j>=i}(1 - o_j)) (f_m = 1). Stable:
// the suffix products come from sums of log1p, nothing divides by ~0.
std::vector<double> refine_fractions(std::span<const double> o_b);

// The paper's newstp recurrence in its general form (its printed case for
// B_2 is a typo), newstp_i = stp_i (o_a - 1 + P_{i-1}) / P_{i-1}, for
// checking that the stable fractions above are 1 / newstp with o_a = o_B.
std::vector<double> paper_newstp(double o_a, std::span<const double> o_b);

// Composite opacity of a run of samples, 1 - prod(1 - o_i).
double composite_opacity(std::span<const double> o);

}  // namespace vplane::engine
