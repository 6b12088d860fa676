// Stable fractions of the refinement tool and the paper's newstp.
#include "engine/tool_math.h"

#include <algorithm>
#include <bit>
#include <cstdint>
#include <limits>
#include <map>
#include <mutex>

namespace vplane::engine {

namespace {

// u_ of CarryTable(n): N bisections over the doubles (42 us at N = 64, 153
// at 256), made once per N for the process: a plane is made per render
// and per clone, and its table was inside the timed first render.
std::vector<double> thresholds(int n) {
  static std::mutex mutex;
  static std::map<int, std::vector<double>> made;
  std::lock_guard<std::mutex> lock(mutex);
  auto it = made.find(n);
  if (it != made.end()) return it->second;
  std::vector<double> u(static_cast<std::size_t>(std::max(n, 0)));
  const auto bits = [](double d) { return std::bit_cast<std::uint64_t>(d); };
  for (int k = 1; k <= n; ++k) {
    // Non-negative doubles order like their bit patterns; carry_filled(0) =
    // N >= k and carry_filled(1) = 0 < k.
    std::uint64_t lo = bits(0.0), hi = bits(1.0);
    while (hi - lo > 1) {
      const std::uint64_t mid = lo + (hi - lo) / 2;
      if (carry_filled(std::bit_cast<double>(mid), n) >= k)
        lo = mid;
      else
        hi = mid;
    }
    u[static_cast<std::size_t>(k - 1)] = std::bit_cast<double>(lo);
  }
  return made.emplace(n, std::move(u)).first->second;
}

}  // namespace

CarryTable::CarryTable(int cells) : n_(cells), u_(thresholds(cells)) {}

int CarryTable::count(double t) const {
  if (!(t < 1.0)) return 0;
  return static_cast<int>(std::partition_point(u_.begin(), u_.end(), [t](double v) { return v >= t; }) - u_.begin());
}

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
