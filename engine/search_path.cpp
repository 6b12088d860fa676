// Scan and Bayer search paths.
#include "engine/search_path.h"

#include <algorithm>
#include <numeric>
#include <stdexcept>

namespace vplane::engine {

std::string_view path_kind_name(PathKind k) { return k == PathKind::scan ? "scan" : "bayer"; }

namespace {

// Bayer index of (x, y) in a 2^bits square, most significant coordinate bit
// in the least significant base-4 digit: consecutive indices alternate
// between the quadrants first, then between sub-quadrants.
std::uint32_t bayer_index(std::uint32_t x, std::uint32_t y, int bits) {
  static constexpr std::uint32_t digit[2][2] = {{0, 2}, {3, 1}};  // [y][x]
  std::uint32_t v = 0;
  for (int i = 0; i < bits; ++i) {
    const int b = bits - 1 - i;  // coordinate bit, coarsest first
    v |= digit[(y >> b) & 1u][(x >> b) & 1u] << (2 * i);
  }
  return v;
}

}  // namespace

SearchPath::SearchPath(int rate, PathKind kind) : rate_(rate), kind_(kind) {
  if (rate < 2 || rate > 64) throw std::invalid_argument("search path: rate must be in [2, 64]");
  const int n = rate * rate;
  order_.resize(static_cast<std::size_t>(n));
  std::iota(order_.begin(), order_.end(), std::uint16_t{0});
  if (kind == PathKind::bayer) {
    int bits = 0;
    while ((1 << bits) < rate) ++bits;
    std::vector<std::uint32_t> key(static_cast<std::size_t>(n));
    for (int c = 0; c < n; ++c)
      key[static_cast<std::size_t>(c)] = bayer_index(static_cast<std::uint32_t>(c % rate),
                                                     static_cast<std::uint32_t>(c / rate), bits);
    std::stable_sort(order_.begin(), order_.end(),
                     [&](std::uint16_t a, std::uint16_t b) { return key[a] < key[b]; });
  }
  position_.resize(static_cast<std::size_t>(n));
  for (int p = 0; p < n; ++p) position_[order_[static_cast<std::size_t>(p)]] = static_cast<std::uint16_t>(p);
}

}  // namespace vplane::engine
