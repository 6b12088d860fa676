// Transfer functions: strict JSON parsing (every problem is an InputError
// naming the file), serialisation that reads back exactly, and the fast
// per-sample queries the renderers use.
#include "datasets/transfer_function.h"

#include <algorithm>
#include <array>
#include <charconv>
#include <cmath>
#include <filesystem>
#include <fstream>
#include <optional>
#include <sstream>
#include <limits>
#include <system_error>

#include <glm/common.hpp>

#include <nlohmann/json.hpp>

#include "datasets/atomic_file.h"
#include "datasets/error.h"
#include "datasets/materials.h"

namespace vplane::datasets {

namespace {

using nlohmann::json;

// Floats are printed in their shortest decimal form ("0.03", not
// "0.029999999329447746"), which parses back to the same float.
std::string fmt(float f) {
  std::array<char, 32> buf{};
  auto [end, ec] = std::to_chars(buf.data(), buf.data() + buf.size(), f);
  return ec == std::errc() ? std::string(buf.data(), end) : json(static_cast<double>(f)).dump();
}

std::string range_text(const MaterialClass& c) {
  return "[" + fmt(c.lo) + ", " + fmt(c.hi) + ")";
}

std::string short_dump(const json& j) {
  std::string s = j.dump();
  if (s.size() > 60) s = s.substr(0, 57) + "...";
  return s;
}

// A JSON number as a finite float; nullopt for anything else (including
// doubles too large for a float).
std::optional<float> finite_float(const json& j) {
  if (!j.is_number()) return std::nullopt;
  const double d = j.get<double>();
  const float f = static_cast<float>(d);
  if (!std::isfinite(d) || !std::isfinite(f)) return std::nullopt;
  return f;
}

// The slope of the ramp between two of its points: what ramp_at and the
// bin table (which keeps it per segment) both multiply by, so that they
// agree bit for bit.
double ramp_slope(const glm::vec2& a, const glm::vec2& b) {
  return (static_cast<double>(b.y) - a.y) / (static_cast<double>(b.x) - a.x);
}

// Opacity of class `c` at `v`, with the ramp held constant beyond its end
// points (v need not lie inside the class range).
float ramp_at(const MaterialClass& c, float v) {
  const auto& p = c.opacity;
  if (p.empty()) return 0.0f;
  if (v <= p.front().x) return p.front().y;
  if (v >= p.back().x) return p.back().y;
  auto it = std::upper_bound(p.begin(), p.end(), v,
                             [](float value, const glm::vec2& q) { return value < q.x; });
  const glm::vec2 b = *it, a = *(it - 1);
  return static_cast<float>(a.y + (static_cast<double>(v) - a.x) * ramp_slope(a, b));
}

MaterialClass parse_class(const json& j, std::size_t index, const std::string& where) {
  // Errors name the class by index until its name is known.
  std::string at = "class " + std::to_string(index);
  if (!j.is_object()) throw InputError(where, at + " must be an object, got " + short_dump(j));
  static const std::array<std::string_view, 4> known = {"name", "range", "color", "opacity"};
  for (const auto& [key, value] : j.items())
    if (std::find(known.begin(), known.end(), key) == known.end())
      throw InputError(where, at + ": unknown field '" + key + "' (fields: name, range, color, opacity)");
  auto field = [&](const char* name) -> const json& {
    if (!j.contains(name)) throw InputError(where, at + ": missing field '" + name + "'");
    return j.at(name);
  };

  MaterialClass c;
  const json& name = field("name");
  if (!name.is_string()) throw InputError(where, at + ": 'name' must be a string");
  c.name = name.get<std::string>();
  if (c.name.empty()) throw InputError(where, at + ": 'name' is empty");
  at += " ('" + c.name + "')";
  const std::string& who = at;

  const json& range = field("range");
  std::optional<float> lo, hi;
  if (range.is_array() && range.size() == 2) {
    lo = finite_float(range[0]);
    hi = finite_float(range[1]);
  }
  if (!lo || !hi)
    throw InputError(where, who + ": 'range' must be [lo, hi], two finite numbers, got " +
                                short_dump(range));
  c.lo = *lo;
  c.hi = *hi;
  if (!(c.lo < c.hi))
    throw InputError(where, who + ": range " + range_text(c) + " is empty (needs lo < hi)");

  const json& colour = field("color");
  bool colour_ok = colour.is_array() && colour.size() == 3;
  for (std::size_t k = 0; colour_ok && k < 3; ++k) {
    auto f = finite_float(colour[k]);
    colour_ok = f && *f >= 0.0f && *f <= 1.0f;
    if (colour_ok) c.colour[static_cast<int>(k)] = *f;
  }
  if (!colour_ok)
    throw InputError(where, who + ": 'color' must be [r, g, b] with components in [0, 1], got " +
                                short_dump(colour));

  const json& ramp = field("opacity");
  if (!ramp.is_array() || ramp.empty())
    throw InputError(where, who + ": 'opacity' must be a non-empty list of [value, opacity] points");
  for (const json& point : ramp) {
    std::optional<float> v, a;
    if (point.is_array() && point.size() == 2) {
      v = finite_float(point[0]);
      a = finite_float(point[1]);
    }
    if (!v || !a)
      throw InputError(where, who + ": opacity point " + short_dump(point) +
                                  " is not [value, opacity] with finite numbers");
    if (*a < 0.0f || *a > 1.0f)
      throw InputError(where, who + ": opacity " + fmt(*a) + " at value " + fmt(*v) +
                                  " is outside [0, 1]");
    if (*v < c.lo || *v > c.hi)
      throw InputError(where, who + ": opacity point at value " + fmt(*v) +
                                  " lies outside the class range [" + fmt(c.lo) + ", " + fmt(c.hi) + "]");
    if (!c.opacity.empty() && !(*v > c.opacity.back().x))
      throw InputError(where, who + ": opacity point values must increase (" + fmt(*v) +
                                  " follows " + fmt(c.opacity.back().x) + ")");
    c.opacity.emplace_back(*v, *a);
  }
  return c;
}

}  // namespace

TransferFunction TransferFunction::parse(std::string_view json_text, const std::string& where) {
  json j;
  try {
    j = json::parse(json_text.begin(), json_text.end());
  } catch (const json::exception& e) {
    // Drop nlohmann's "[json.exception.parse_error.101] " prefix; keep the
    // line and column.
    std::string msg = e.what();
    if (!msg.empty() && msg[0] == '[')
      if (auto p = msg.find("] "); p != std::string::npos) msg = msg.substr(p + 2);
    throw InputError(where, "malformed JSON: " + msg);
  }
  if (!j.is_object()) throw InputError(where, "expected a JSON object, got " + short_dump(j));
  for (const auto& [key, value] : j.items())
    if (key != "unit_distance" && key != "classes")
      throw InputError(where, "unknown field '" + key + "' (fields: unit_distance, classes)");

  TransferFunction tf;
  if (j.contains("unit_distance")) {
    const json& u = j["unit_distance"];
    if (!u.is_number() || !std::isfinite(u.get<double>()) || !(u.get<double>() > 0))
      throw InputError(where, "'unit_distance' must be a positive number, got " + short_dump(u));
    tf.unit_distance_ = u.get<double>();
  }
  if (!j.contains("classes")) throw InputError(where, "missing field 'classes'");
  const json& classes = j["classes"];
  if (!classes.is_array()) throw InputError(where, "'classes' must be a list of classes");
  if (classes.size() > static_cast<std::size_t>(max_classes))
    throw InputError(where, std::to_string(classes.size()) + " classes; at most " +
                                std::to_string(max_classes) + " fit in a byte-sized class id");

  for (std::size_t i = 0; i < classes.size(); ++i) {
    MaterialClass c = parse_class(classes[i], i, where);
    if (tf.find(c.name) >= 0) throw InputError(where, "duplicate class name '" + c.name + "'");
    if (!tf.classes_.empty()) {
      const MaterialClass& prev = tf.classes_.back();
      // Sorted, disjoint ranges make classify() a binary search and the class
      // order in the file the class ids.
      if (c.lo < prev.lo)
        throw InputError(where, "classes are not sorted by range: '" + c.name + "' " +
                                    range_text(c) + " comes after '" + prev.name + "' " +
                                    range_text(prev));
      if (c.lo < prev.hi)
        throw InputError(where, "class ranges overlap: '" + prev.name + "' " + range_text(prev) +
                                    " and '" + c.name + "' " + range_text(c));
    }
    tf.classes_.push_back(std::move(c));
    tf.los_.push_back(tf.classes_.back().lo);
  }
  tf.build_lut();
  return tf;
}

TransferFunction TransferFunction::load(const std::string& path) {
  std::error_code ec;
  if (!std::filesystem::exists(path, ec)) throw InputError(path, "no such file");
  if (std::filesystem::is_directory(path, ec)) throw InputError(path, "is a directory, not a file");
  std::ifstream in(path, std::ios::binary);
  if (!in) throw InputError(path, "cannot read");
  std::ostringstream text;
  text << in.rdbuf();
  if (in.bad()) throw InputError(path, "read failed");
  return parse(text.str(), path);
}

TransferFunction TransferFunction::sloth_default() {
  struct Look {
    Material id;
    float peak;  // opacity per voxel of travel at the nominal value
    glm::vec3 colour;
  };
  // Bone and heart are the structures the experiments look at; the soft
  // tissues are faint enough that a ray crosses the body without saturating.
  static const std::array<Look, 6> looks = {{
      {Material::skin, 0.03f, {0.90f, 0.72f, 0.62f}},
      {Material::fat, 0.01f, {0.95f, 0.88f, 0.55f}},
      {Material::soft, 0.02f, {0.80f, 0.32f, 0.30f}},
      {Material::lung, 0.004f, {0.62f, 0.66f, 0.92f}},
      {Material::heart, 0.35f, {0.95f, 0.12f, 0.12f}},
      {Material::bone, 0.7f, {1.0f, 0.98f, 0.92f}},
  }};
  std::vector<MaterialClass> classes;
  for (const Look& look : looks) {
    const MaterialInfo& m = material_info(look.id);
    // Zero at the bottom of the range, full at the nominal value, held to
    // the top: partial-volume voxels at a boundary with a less dense
    // material fade in instead of drawing a hard shell.
    classes.push_back({std::string(m.name), m.range_lo, m.range_hi, look.colour,
                       {{m.range_lo, 0.0f}, {m.nominal, look.peak}, {m.range_hi, look.peak}}});
  }
  std::sort(classes.begin(), classes.end(),
            [](const MaterialClass& a, const MaterialClass& b) { return a.lo < b.lo; });
  TransferFunction tf;
  tf.classes_ = std::move(classes);
  for (const auto& c : tf.classes_) tf.los_.push_back(c.lo);
  tf.build_lut();
  return tf;
}

std::string TransferFunction::to_json() const {
  // Written by hand so that each class stays on two readable lines.
  std::ostringstream s;
  s << "{\n  \"unit_distance\": " << json(unit_distance_).dump() << ",\n  \"classes\": [";
  for (std::size_t i = 0; i < classes_.size(); ++i) {
    const MaterialClass& c = classes_[i];
    s << (i ? ",\n" : "\n") << "    {\"name\": " << json(c.name).dump() << ", \"range\": ["
      << fmt(c.lo) << ", " << fmt(c.hi) << "], \"color\": [" << fmt(c.colour.r) << ", "
      << fmt(c.colour.g) << ", " << fmt(c.colour.b) << "],\n     \"opacity\": [";
    for (std::size_t k = 0; k < c.opacity.size(); ++k)
      s << (k ? ", " : "") << "[" << fmt(c.opacity[k].x) << ", " << fmt(c.opacity[k].y) << "]";
    s << "]}";
  }
  s << (classes_.empty() ? "]\n}\n" : "\n  ]\n}\n");
  return s.str();
}

void TransferFunction::save(const std::string& path) const {
  const std::string text = to_json();
  write_file_atomically(path, [&](std::ostream& out) { out << text; });
}

int TransferFunction::find(std::string_view name) const {
  for (std::size_t i = 0; i < classes_.size(); ++i)
    if (classes_[i].name == name) return static_cast<int>(i);
  return -1;
}

int TransferFunction::classify(float v) const {
  // The last class whose lo <= v is the only candidate; NaN compares false
  // everywhere and ends up outside every class.
  auto it = std::upper_bound(los_.begin(), los_.end(), v);
  if (it == los_.begin()) return -1;
  const auto i = static_cast<std::size_t>(it - los_.begin()) - 1;
  return v < classes_[i].hi ? static_cast<int>(i) : -1;
}

void TransferFunction::build_lut() {
  lut_.clear();
  segments_.clear();
  if (classes_.empty()) return;
  const double lo = classes_.front().lo, hi = classes_.back().hi;
  if (!(hi > lo) || !std::isfinite(hi - lo)) return;
  constexpr std::size_t bins = 4096;
  lut_lo_ = lo;
  lut_scale_ = double(bins) / (hi - lo);
  // Every class end and ramp point: a bin is answered from the table only
  // if none lies in it or its two neighbours (a value's computed bin may be
  // off by one from rounding), so a whole three-bin stretch has one class
  // and one ramp segment.
  std::vector<double> edges;
  for (const MaterialClass& c : classes_) {
    edges.push_back(c.lo);
    edges.push_back(c.hi);
    for (const glm::vec2& q : c.opacity) edges.push_back(q.x);
  }
  std::sort(edges.begin(), edges.end());
  // Segments: per class, the held start, the ramp's pieces, the held end
  // (a held value is a segment of slope 0).
  std::vector<std::size_t> first(classes_.size());
  for (std::size_t c = 0; c < classes_.size(); ++c) {
    first[c] = segments_.size();
    const auto& p = classes_[c].opacity;
    if (p.empty()) {
      segments_.push_back({0.0, 0.0, 0.0});
      continue;
    }
    segments_.push_back({p.front().x, p.front().y, 0.0});
    for (std::size_t k = 1; k < p.size(); ++k) segments_.push_back({p[k - 1].x, p[k - 1].y, ramp_slope(p[k - 1], p[k])});
    segments_.push_back({p.back().x, p.back().y, 0.0});
  }
  if (segments_.size() >= (std::size_t{1} << 23)) {
    segments_.clear();
    return;  // entries keep 23 bits of segment (the top bit marks a split bin)
  }
  // The entry of a value's class and ramp segment, as classify() and
  // ramp_at() find them.
  auto entry_at = [&](float v) -> std::uint32_t {
    const int id = classify(v);
    if (id < 0) return 0;
    const auto& p = classes_[static_cast<std::size_t>(id)].opacity;
    std::size_t seg = first[static_cast<std::size_t>(id)];
    if (!p.empty() && v > p.front().x)
      seg += v >= p.back().x ? p.size()
                             : static_cast<std::size_t>(std::upper_bound(p.begin(), p.end(), v,
                                                                         [](float value, const glm::vec2& q) {
                                                                           return value < q.x;
                                                                         }) -
                                                        p.begin());
    return static_cast<std::uint32_t>(id + 1) | static_cast<std::uint32_t>(seg) << 8;
  };
  lut_.assign(bins, lut_ambiguous);
  splits_.clear();
  const double w = (hi - lo) / double(bins);
  for (std::size_t k = 0; k < bins; ++k) {
    const double r0 = lo + (double(k) - 1.0) * w, r1 = lo + (double(k) + 2.0) * w;
    // The distinct edges in the bin's three-bin stretch: none, one (a split
    // bin: the entries on either side of it), or more (the search).
    auto e = std::lower_bound(edges.begin(), edges.end(), r0);
    if (e == edges.end() || *e > r1) {
      lut_[k] = entry_at(static_cast<float>(lo + (double(k) + 0.5) * w));
      continue;
    }
    const float at = static_cast<float>(*e);
    auto next = std::upper_bound(e, edges.end(), *e);
    if (next != edges.end() && *next <= r1) continue;  // two edges or more: ambiguous
    // Every value of the stretch below `at` lies in one class and segment,
    // and so does every value from `at` on (a value exactly at an edge
    // belongs above it: class ranges are [lo, hi), a ramp piece starts at
    // its point, and at a ramp's first point the held value and the
    // piece's formula agree).
    lut_[k] = lut_split | static_cast<std::uint32_t>(splits_.size());
    splits_.push_back({at, entry_at(std::nextafter(at, -INFINITY)), entry_at(std::nextafter(at, INFINITY))});
  }
  colours_.clear();
  for (const MaterialClass& c : classes_) colours_.push_back(c.colour);
}

TransferFunction::Sample TransferFunction::lookup_search(float v) const {
  const int id = classify(v);
  if (id < 0) return {-1, 0.0f, glm::vec3(0.0f)};
  const MaterialClass& c = classes_[static_cast<std::size_t>(id)];
  return {id, ramp_at(c, v), c.colour};
}

bool TransferFunction::transparent_everywhere(float lo, float hi) const {
  if (std::isnan(lo) || std::isnan(hi)) return false;  // unknown range: assume visible
  if (lo > hi) return true;                            // empty interval
  for (int i = 0; i < class_count(); ++i) {
    if (classes_[static_cast<std::size_t>(i)].lo > hi) break;  // sorted: no later class can overlap
    if (class_visible(i, lo, hi)) return false;
  }
  return true;
}

TransferFunction::Range TransferFunction::range(float lo, float hi) const {
  Range r;
  if (!std::isfinite(lo) || !std::isfinite(hi)) {
    lo = -std::numeric_limits<float>::infinity();
    hi = std::numeric_limits<float>::infinity();
  }
  if (!(lo <= hi)) return r;
  bool any = false, first = true;
  float covered = lo;  // values in [lo, covered) lie inside a class met so far
  bool gap = false;
  auto fold = [&](float o, const glm::vec3& c) {
    if (first) {
      r.opacity_lo = r.opacity_hi = o;
      first = false;
    } else {
      r.constant = r.constant && o == r.opacity_lo && o == r.opacity_hi;
      r.opacity_lo = std::min(r.opacity_lo, o);
      r.opacity_hi = std::max(r.opacity_hi, o);
    }
    if (o > 0.0f) {
      if (!any) {
        r.colour_lo = r.colour_hi = c;
      } else {
        r.constant = r.constant && c == r.colour_lo && c == r.colour_hi;
        r.colour_lo = glm::min(r.colour_lo, c);
        r.colour_hi = glm::max(r.colour_hi, c);
      }
      any = true;
    }
  };
  for (const MaterialClass& c : classes_) {
    if (c.hi <= lo) continue;
    if (c.lo > hi) break;  // sorted by range
    if (c.lo > covered) gap = true;
    const float a = std::max(lo, c.lo), b = std::min(hi, c.hi);
    fold(ramp_at(c, a), c.colour);
    fold(ramp_at(c, b), c.colour);
    for (const glm::vec2& p : c.opacity)
      if (p.x > a && p.x < b) fold(p.y, c.colour);
    covered = std::max(covered, c.hi);
  }
  // Values outside every class (below, between or above them) are transparent.
  if (first || gap || covered <= hi) fold(0.0f, glm::vec3(0.0f));
  return r;
}

bool TransferFunction::class_visible(int i, float lo, float hi) const {
  if (!(lo <= hi)) return false;
  const MaterialClass& c = classes_.at(static_cast<std::size_t>(i));
  if (c.lo > hi || c.hi <= lo) return false;
  // The ramp is piecewise linear, so its maximum over [a, b] is at an end
  // or at a ramp point in between. b may be the excluded class end: values
  // just below it have (almost) that opacity.
  const float a = std::max(lo, c.lo), b = std::min(hi, c.hi);
  if (ramp_at(c, a) > 0.0f || ramp_at(c, b) > 0.0f) return true;
  for (const glm::vec2& p : c.opacity)
    if (p.x > a && p.x < b && p.y > 0.0f) return true;
  return false;
}

}  // namespace vplane::datasets
