// Search paths over a pixel's K x K net of cells: the order in which vacant
// cells are visited when samples fill them.
#pragma once

#include <cstdint>
#include <string_view>
#include <vector>

namespace vplane::engine {

enum class PathKind : std::uint8_t {
  // The paper's Figure 2: row by row. A sample's share is spread over the
  // net by stepping (one cell every stp vacant cells).
  scan,
  // Low-discrepancy: cells sorted by a Bayer index whose fastest digit is
  // the coarsest quadrant, so any run of 4^k consecutive positions visits
  // each of the 4^k blocks of (K/2^k)^2 cells equally often. A sample takes
  // a run of consecutive vacant cells, and a compression frame of
  // K/2 x K/2 cells sees each sample's share within one cell.
  bayer,
};

std::string_view path_kind_name(PathKind);

class SearchPath {
 public:
  SearchPath(int rate, PathKind kind);

  int rate() const { return rate_; }
  int cells() const { return rate_ * rate_; }
  PathKind kind() const { return kind_; }
  // Cell index (x + K * y) at path position p, and the inverse.
  std::uint16_t cell(int p) const { return order_[static_cast<std::size_t>(p)]; }
  std::uint16_t position(int cell) const { return position_[static_cast<std::size_t>(cell)]; }
  const std::vector<std::uint16_t>& order() const { return order_; }

 private:
  int rate_;
  PathKind kind_;
  std::vector<std::uint16_t> order_;
  std::vector<std::uint16_t> position_;
};

}  // namespace vplane::engine
