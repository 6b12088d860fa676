// Dense 3D grids: the float volumes the renderers sample and the label
// volumes the phantoms come with. x varies fastest, then y, then z.
#pragma once

#include <cstddef>
#include <cstdint>
#include <limits>
#include <string>
#include <vector>

#include <glm/vec3.hpp>

namespace vplane::datasets {

struct Dims {
  std::int64_t x = 0, y = 0, z = 0;
  std::int64_t count() const { return x * y * z; }
  bool operator==(const Dims&) const = default;
};

// "WxHxD", the form every command prints dims in (e.g. 128x197x128).
std::string to_string(const Dims& d);

template <class T>
class Grid {
 public:
  Grid() = default;
  explicit Grid(Dims dims, T fill = T{}, glm::dvec3 spacing = glm::dvec3(1.0))
      : dims_(dims), spacing_(spacing),
        data_(static_cast<std::size_t>(dims.count()), fill) {}

  const Dims& dims() const { return dims_; }
  const glm::dvec3& spacing() const { return spacing_; }
  void set_spacing(const glm::dvec3& s) { spacing_ = s; }

  std::size_t index(std::int64_t x, std::int64_t y, std::int64_t z) const {
    return static_cast<std::size_t>((z * dims_.y + y) * dims_.x + x);
  }
  T& at(std::int64_t x, std::int64_t y, std::int64_t z) { return data_[index(x, y, z)]; }
  const T& at(std::int64_t x, std::int64_t y, std::int64_t z) const {
    return data_[index(x, y, z)];
  }
  std::vector<T>& data() { return data_; }
  const std::vector<T>& data() const { return data_; }
  std::size_t size() const { return data_.size(); }
  bool empty() const { return data_.empty(); }

 private:
  Dims dims_;
  glm::dvec3 spacing_{1.0};
  std::vector<T> data_;
};

using Volume = Grid<float>;
using LabelVolume = Grid<std::uint8_t>;

struct ValueRange {
  float min = std::numeric_limits<float>::infinity();
  float max = -std::numeric_limits<float>::infinity();
  std::size_t non_finite = 0;  // NaN or Inf voxels, excluded from min/max
};
ValueRange value_range(const Volume& v);

// The paper's preparation step: average pairs of voxels along one axis
// (128x197x128 -> 128x197x64 along z). An odd last voxel is kept as it is;
// the spacing along the axis doubles.
Volume compress_pairs(const Volume& v, int axis);

}  // namespace vplane::datasets
