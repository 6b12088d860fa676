// Transfer functions: named material classes, each a value range [lo, hi)
// with a colour and a piecewise-linear opacity ramp. Opacity is given per
// `unit_distance` of sample spacing (in voxels); renderers correct it for
// other spacings. Values outside every class are transparent (class -1).
// The JSON format is described in the README section "Transfer functions".
#pragma once

#include <cstdint>
#include <string>
#include <string_view>
#include <vector>

#include <glm/vec2.hpp>
#include <glm/vec3.hpp>

namespace vplane::datasets {

struct MaterialClass {
  std::string name;
  float lo = 0, hi = 0;  // value range [lo, hi)
  glm::vec3 colour{0.0f};
  // Ramp points (value, opacity) with strictly increasing values inside
  // [lo, hi]; opacity is interpolated linearly between points and held at
  // the end values towards the range ends.
  std::vector<glm::vec2> opacity;
};

class TransferFunction {
 public:
  // Class ids must fit in a byte, with one value left for "no class".
  static constexpr int max_classes = 254;

  // `where` names the source (a file name) in error messages. Throws
  // InputError(where, problem) for anything that is not a valid transfer
  // function.
  static TransferFunction parse(std::string_view json_text, const std::string& where);
  static TransferFunction load(const std::string& path);
  // The sloth phantom's classes from materials.h (also datasets/sloth.tf.json).
  static TransferFunction sloth_default();

  std::string to_json() const;
  void save(const std::string& path) const;  // atomic

  int class_count() const { return static_cast<int>(classes_.size()); }
  const MaterialClass& at(int i) const { return classes_.at(static_cast<std::size_t>(i)); }
  int find(std::string_view name) const;  // -1 if absent

  // Class index (classes are sorted by range) or -1 (outside every class, NaN).
  int classify(float v) const;

  struct Sample {
    int class_id;
    float opacity;  // per unit_distance
    glm::vec3 colour;
  };
  // Transparent values give {-1, 0, {0, 0, 0}}. Through a table of value
  // bins built once per function: a bin that no class end or ramp point
  // comes near answers with its class and ramp segment; the others (and
  // values outside the table) take the binary search. The same answer as
  // classify() and the ramp, bit for bit.
  Sample lookup(float v) const {
    const double kb = (double(v) - lut_lo_) * lut_scale_;
    if (kb >= 0.0 && kb < double(lut_.size())) {
      std::uint32_t e = lut_[static_cast<std::size_t>(kb)];
      if (e & lut_split && e != lut_ambiguous) {
        const Split& sp = splits_[e & ~lut_split];
        e = v < sp.at ? sp.below : sp.above;
      }
      if (e != lut_ambiguous) {
        const std::uint32_t id1 = e & 0xffu;
        if (id1 == 0) return {-1, 0.0f, glm::vec3(0.0f)};
        // ramp_at's formula on the segment it would find.
        const Segment& g = segments_[e >> 8];
        return {static_cast<int>(id1) - 1, static_cast<float>(g.y + (double(v) - g.x) * g.slope), colours_[id1 - 1]};
      }
    } else if (!lut_.empty() && (v < classes_.front().lo || v >= classes_.back().hi)) {
      return {-1, 0.0f, glm::vec3(0.0f)};  // below or above every class (air, say)
    }
    return lookup_search(v);
  }

  double unit_distance() const { return unit_distance_; }

  // True if every value in [lo, hi] has zero opacity, e.g. for skipping a
  // brick whose value range is [lo, hi]. Conservative: a class whose ramp is
  // positive anywhere in the interval (or arbitrarily close to it from
  // inside the class) makes it false.
  bool transparent_everywhere(float lo, float hi) const;
  // True if class c has positive opacity somewhere in [lo, hi] (or
  // arbitrarily close to it from inside the class); the same conservative
  // test for one class. Empty or NaN-bounded intervals hold no class.
  bool class_visible(int c, float lo, float hi) const;
  // What the values in [lo, hi] can map to: the least and greatest opacity
  // (0 where a value lies outside every class), the least and greatest
  // colour per channel over the classes with a positive opacity there
  // (black when none), and whether every value maps to one and the same
  // opacity and colour. Bounds that are NaN or infinite stand for every
  // value. What the adaptive progressive schedule bounds a segment by.
  struct Range {
    float opacity_lo = 0.0f, opacity_hi = 0.0f;
    glm::vec3 colour_lo{0.0f}, colour_hi{0.0f};
    bool constant = true;
  };
  Range range(float lo, float hi) const;

 private:
  double unit_distance_ = 1.0;
  std::vector<MaterialClass> classes_;  // sorted, disjoint ranges
  std::vector<float> los_;              // classes_[i].lo, for the binary search
  // The bin table: bin k covers [lut_lo_ + k / lut_scale_, ...); an entry
  // is (class + 1) | segment << 8 (class 0 = no class); split | i, a bin
  // with one class end or ramp point near it, whose values below
  // splits_[i].at take one entry and the others another (MRI and CT values
  // are whole numbers, and so are the usual points: about half of an MRI's
  // samples fell on one); or ambiguous (take the search). A segment is a
  // piece of a ramp: y + (v - x) slope, the held ends with slope 0.
  void build_lut();
  Sample lookup_search(float v) const;  // classify() and the ramp
  static constexpr std::uint32_t lut_ambiguous = 0xffffffffu;
  static constexpr std::uint32_t lut_split = 0x80000000u;
  struct Split {
    float at;
    std::uint32_t below, above;
  };
  std::vector<Split> splits_;
  struct Segment {
    double x, y, slope;
  };
  double lut_lo_ = 0.0, lut_scale_ = 0.0;
  std::vector<std::uint32_t> lut_;
  std::vector<Segment> segments_;
  std::vector<glm::vec3> colours_;  // classes_[i].colour
};

}  // namespace vplane::datasets
