// Stable fractions of the refinement tool and the paper's newstp.
#include "engine/tool_math.h"

namespace vplane::engine {

double composite_opacity(std::span<const double> o) {
  double l = 0.0;
  for (double v : o) l += std::log1p(-std::clamp(v, 0.0, 1.0));
  return opacity_of_log_transmittance(l);
}

std::vector<double> refine_fractions(std::span<const double> o_b) {
  const std::size_t m = o_b.size();
  std::vector<double> f(m, 0.0);
  double suffix = 0.0;  // sum_{j>=i} log1p(-o_j)
  for (std::size_t k = m; k-- > 0;) {
    const double o = std::clamp(o_b[k], 0.0, 1.0);
    suffix += std::log1p(-o);
    const double q = opacity_of_log_transmittance(suffix);
    f[k] = q > 0.0 ? std::clamp(o / q, 0.0, 1.0) : 0.0;
  }
  return f;
}

std::vector<double> paper_newstp(double o_a, std::span<const double> o_b) {
  std::vector<double> r(o_b.size());
  double p = 1.0;  // P_{i-1} = prod_{j<i} (1 - o_j)
  for (std::size_t i = 0; i < o_b.size(); ++i) {
    r[i] = (1.0 / o_b[i]) * (o_a - 1.0 + p) / p;
    p *= 1.0 - o_b[i];
  }
  return r;
}

}  // namespace vplane::engine
