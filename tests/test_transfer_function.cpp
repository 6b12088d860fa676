// Transfer functions: JSON round trips, analytic ramp values, classification
// at range edges, every validation error, the default sloth function against
// materials.h, and the shipped datasets/sloth.tf.json against the code.
// VPLANE_SHOW_ERRORS=1 prints every expected error message.
#include <gtest/gtest.h>

#include <unistd.h>

#include <cmath>
#include <cstdio>
#include <cstdlib>
#include <filesystem>
#include <fstream>
#include <limits>
#include <sstream>
#include <string>
#include <string_view>
#include <vector>

#include "datasets/error.h"
#include "datasets/materials.h"
#include "datasets/transfer_function.h"

namespace fs = std::filesystem;
using namespace vplane::datasets;

namespace {

const char* const three_classes = R"({
  "unit_distance": 0.5,
  "classes": [
    {"name": "low", "range": [0, 10], "color": [1, 0, 0], "opacity": [[2, 0], [6, 0.4]]},
    {"name": "mid", "range": [10, 20], "color": [0, 1, 0], "opacity": [[10, 0.1]]},
    {"name": "high", "range": [25, 30], "color": [0, 0, 0.5],
     "opacity": [[25, 0], [26, 1], [28, 0.5], [30, 0]]}
  ]
})";

// A one-class function with `field` replaced by `value` (JSON text).
std::string one_class(const std::string& field, const std::string& value) {
  std::string name = "\"skin\"", range = "[-30, 30]", color = "[0.9, 0.7, 0.6]",
              opacity = "[[-30, 0.0], [0, 0.05], [30, 0.05]]";
  if (field == "name") name = value;
  if (field == "range") range = value;
  if (field == "color") color = value;
  if (field == "opacity") opacity = value;
  return "{\"unit_distance\": 1.0, \"classes\": [{\"name\": " + name + ", \"range\": " + range +
         ", \"color\": " + color + ", \"opacity\": " + opacity + "}]}";
}

void expect_invalid(const std::string& text, const std::vector<std::string>& fragments) {
  try {
    TransferFunction::parse(text, "bad.tf.json");
    ADD_FAILURE() << "accepted: " << text;
  } catch (const InputError& e) {
    const std::string msg = e.what();
    if (std::getenv("VPLANE_SHOW_ERRORS")) std::fprintf(stderr, "  %s\n", msg.c_str());
    EXPECT_EQ(msg.rfind("bad.tf.json: ", 0), 0u) << msg;
    for (const auto& f : fragments)
      EXPECT_NE(msg.find(f), std::string::npos) << "message '" << msg << "' lacks '" << f << "'";
  }
}

void expect_same(const TransferFunction& a, const TransferFunction& b) {
  EXPECT_EQ(a.unit_distance(), b.unit_distance());
  ASSERT_EQ(a.class_count(), b.class_count());
  for (int i = 0; i < a.class_count(); ++i) {
    const MaterialClass &x = a.at(i), &y = b.at(i);
    EXPECT_EQ(x.name, y.name);
    EXPECT_EQ(x.lo, y.lo);
    EXPECT_EQ(x.hi, y.hi);
    EXPECT_EQ(x.colour, y.colour);
    EXPECT_EQ(x.opacity, y.opacity);
  }
}

std::string read_file(const fs::path& p) {
  std::ifstream in(p, std::ios::binary);
  std::ostringstream s;
  s << in.rdbuf();
  return s.str();
}

// The source tree: $VPLANE_SOURCE_ROOT, else two levels up from the test's
// working directory (build/tests).
fs::path source_root() {
  if (const char* root = std::getenv("VPLANE_SOURCE_ROOT")) return root;
  return fs::current_path() / ".." / "..";
}

}  // namespace

TEST(TransferFunction, ParseAndSerialiseRoundTrip) {
  const auto tf = TransferFunction::parse(three_classes, "three");
  EXPECT_EQ(tf.unit_distance(), 0.5);
  ASSERT_EQ(tf.class_count(), 3);
  EXPECT_EQ(tf.at(0).name, "low");
  EXPECT_EQ(tf.at(2).colour, glm::vec3(0, 0, 0.5f));
  EXPECT_EQ(tf.at(2).opacity.size(), 4u);
  const std::string text = tf.to_json();
  const auto again = TransferFunction::parse(text, "again");
  expect_same(tf, again);
  EXPECT_EQ(again.to_json(), text);

  const auto sloth = TransferFunction::sloth_default();
  expect_same(sloth, TransferFunction::parse(sloth.to_json(), "sloth"));

  // unit_distance may be left out (1), and an empty class list is valid.
  const auto none = TransferFunction::parse(R"({"classes": []})", "none");
  EXPECT_EQ(none.unit_distance(), 1.0);
  EXPECT_EQ(none.class_count(), 0);
  EXPECT_EQ(none.classify(0.0f), -1);
  expect_same(none, TransferFunction::parse(none.to_json(), "none again"));
}

TEST(TransferFunction, SaveAndLoad) {
  const fs::path dir = fs::temp_directory_path() / ("vplane_tf_" + std::to_string(::getpid()));
  fs::remove_all(dir);
  fs::create_directories(dir);
  const auto tf = TransferFunction::parse(three_classes, "three");
  tf.save((dir / "t.json").string());
  expect_same(tf, TransferFunction::load((dir / "t.json").string()));
  EXPECT_EQ(std::distance(fs::directory_iterator(dir), fs::directory_iterator()), 1);  // no temporary
  const std::string missing = (dir / "missing.json").string();
  try {
    TransferFunction::load(missing);
    ADD_FAILURE() << "loaded a missing file";
  } catch (const InputError& e) {
    EXPECT_NE(std::string(e.what()).find(missing), std::string::npos);
  }
  EXPECT_THROW(tf.save((dir / "no" / "dir.json").string()), InputError);
  fs::remove_all(dir);
}

TEST(TransferFunction, LookupInterpolatesTheRamp) {
  const auto tf = TransferFunction::parse(three_classes, "three");
  // low: 0 up to value 2, linear to 0.4 at 6, held to the range end.
  EXPECT_FLOAT_EQ(tf.lookup(0.0f).opacity, 0.0f);
  EXPECT_FLOAT_EQ(tf.lookup(2.0f).opacity, 0.0f);
  EXPECT_FLOAT_EQ(tf.lookup(3.0f).opacity, 0.1f);
  EXPECT_FLOAT_EQ(tf.lookup(4.0f).opacity, 0.2f);
  EXPECT_FLOAT_EQ(tf.lookup(5.5f).opacity, 0.35f);
  EXPECT_FLOAT_EQ(tf.lookup(6.0f).opacity, 0.4f);
  EXPECT_FLOAT_EQ(tf.lookup(9.99f).opacity, 0.4f);
  EXPECT_EQ(tf.lookup(4.0f).class_id, 0);
  EXPECT_EQ(tf.lookup(4.0f).colour, glm::vec3(1, 0, 0));
  // mid: a single point is a constant.
  EXPECT_FLOAT_EQ(tf.lookup(10.0f).opacity, 0.1f);
  EXPECT_FLOAT_EQ(tf.lookup(19.5f).opacity, 0.1f);
  // high: up, down, down.
  EXPECT_FLOAT_EQ(tf.lookup(25.5f).opacity, 0.5f);
  EXPECT_FLOAT_EQ(tf.lookup(26.0f).opacity, 1.0f);
  EXPECT_FLOAT_EQ(tf.lookup(27.0f).opacity, 0.75f);
  EXPECT_FLOAT_EQ(tf.lookup(29.0f).opacity, 0.25f);
  // Between and outside classes: fully transparent.
  for (float v : {-1.0f, 22.0f, 30.0f, 1e6f}) {
    const auto s = tf.lookup(v);
    EXPECT_EQ(s.class_id, -1) << v;
    EXPECT_EQ(s.opacity, 0.0f);
    EXPECT_EQ(s.colour, glm::vec3(0.0f));
  }
}

TEST(TransferFunction, ClassifyAtRangeEdges) {
  const auto tf = TransferFunction::parse(three_classes, "three");
  EXPECT_EQ(tf.classify(std::nextafter(0.0f, -1.0f)), -1);
  EXPECT_EQ(tf.classify(0.0f), 0);  // lo is inside
  EXPECT_EQ(tf.classify(-0.0f), 0);
  EXPECT_EQ(tf.classify(std::nextafter(10.0f, 0.0f)), 0);
  EXPECT_EQ(tf.classify(10.0f), 1);  // hi is outside, and the next class's lo
  EXPECT_EQ(tf.classify(std::nextafter(20.0f, 0.0f)), 1);
  EXPECT_EQ(tf.classify(20.0f), -1);
  EXPECT_EQ(tf.classify(24.99f), -1);
  EXPECT_EQ(tf.classify(25.0f), 2);
  EXPECT_EQ(tf.classify(30.0f), -1);
  EXPECT_EQ(tf.classify(std::numeric_limits<float>::quiet_NaN()), -1);
  EXPECT_EQ(tf.classify(std::numeric_limits<float>::infinity()), -1);
  EXPECT_EQ(tf.classify(-std::numeric_limits<float>::infinity()), -1);
  EXPECT_EQ(tf.find("mid"), 1);
  EXPECT_EQ(tf.find("absent"), -1);
}

TEST(TransferFunction, TransparentEverywhere) {
  const auto tf = TransferFunction::parse(three_classes, "three");
  EXPECT_TRUE(tf.transparent_everywhere(-100.0f, -1.0f));  // below every class
  EXPECT_TRUE(tf.transparent_everywhere(-5.0f, 2.0f));     // low's ramp is 0 up to 2
  EXPECT_FALSE(tf.transparent_everywhere(-5.0f, 2.5f));
  EXPECT_TRUE(tf.transparent_everywhere(20.0f, 25.0f));    // gap, then high's ramp starts at 0
  EXPECT_FALSE(tf.transparent_everywhere(20.0f, 25.1f));
  EXPECT_FALSE(tf.transparent_everywhere(9.0f, 9.0f));
  EXPECT_FALSE(tf.transparent_everywhere(11.0f, 12.0f));   // inside mid
  EXPECT_FALSE(tf.transparent_everywhere(-1e9f, 1e9f));
  EXPECT_TRUE(tf.transparent_everywhere(31.0f, 1e9f));
  EXPECT_TRUE(tf.transparent_everywhere(5.0f, 4.0f));      // empty interval
  EXPECT_FALSE(tf.transparent_everywhere(std::numeric_limits<float>::quiet_NaN(), 1.0f));

  const auto sloth = TransferFunction::sloth_default();
  EXPECT_TRUE(sloth.transparent_everywhere(-1000.0f, -900.0f));  // air, lung ramp starts at 0
  EXPECT_FALSE(sloth.transparent_everywhere(-1000.0f, -890.0f));
}

TEST(TransferFunction, RejectsInvalidInput) {
  expect_invalid("{\"classes\": [", {"malformed JSON", "line 1, column"});
  expect_invalid("{\"classes\": []}\n}", {"malformed JSON", "line 2"});
  expect_invalid("[]", {"expected a JSON object"});
  expect_invalid("{}", {"missing field 'classes'"});
  expect_invalid("{\"classes\": {}}", {"'classes' must be a list"});
  expect_invalid("{\"classes\": [], \"colour\": 1}", {"unknown field 'colour'"});
  expect_invalid("{\"classes\": [3]}", {"class 0 must be an object"});
  expect_invalid(R"({"classes": [{"name": "a", "range": [0, 1], "color": [0, 0, 0]}]})",
                 {"class 0 ('a')", "missing field 'opacity'"});
  expect_invalid(R"({"classes": [{"range": [0, 1], "color": [0, 0, 0], "opacity": [[0, 0]]}]})",
                 {"missing field 'name'"});
  expect_invalid(R"({"classes": [{"name": "a", "color": [0, 0, 0], "opacity": [[0, 0]]}]})",
                 {"missing field 'range'"});
  expect_invalid(R"({"classes": [{"name": "a", "range": [0, 1], "opacity": [[0, 0]]}]})",
                 {"missing field 'color'"});
  expect_invalid(R"({"classes": [{"name": "a", "range": [0, 1], "color": [0, 0, 0],
                     "opacity": [[0, 0]], "colour": [0, 0, 0]}]})",
                 {"unknown field 'colour'"});

  for (const char* v : {"\"1.0\"", "0", "-1", "\"\"", "null"}) {
    const std::string u = std::string("{\"unit_distance\": ") + v + ", \"classes\": []}";
    expect_invalid(u, {"unit_distance"});
  }

  expect_invalid(one_class("name", "\"\""), {"'name' is empty"});
  expect_invalid(one_class("name", "7"), {"'name' must be a string"});
  expect_invalid(one_class("range", "[30, -30]"), {"'skin'", "empty (needs lo < hi)"});
  expect_invalid(one_class("range", "[0, 0]"), {"empty (needs lo < hi)"});
  expect_invalid(one_class("range", "[0]"), {"'range' must be [lo, hi]"});
  expect_invalid(one_class("range", "[0, \"30\"]"), {"'range' must be [lo, hi]"});
  expect_invalid(one_class("range", "[-30, 1e39]"), {"'range' must be [lo, hi]"});  // not a float
  expect_invalid(one_class("color", "[0.5, 0.5]"), {"'color'"});
  expect_invalid(one_class("color", "[0.5, 1.01, 0.5]"), {"'color'", "[0, 1]"});
  expect_invalid(one_class("color", "[0.5, -0.1, 0.5]"), {"'color'"});
  expect_invalid(one_class("opacity", "[]"), {"non-empty list"});
  expect_invalid(one_class("opacity", "[[0, 1.5]]"), {"'skin'", "opacity 1.5", "outside [0, 1]"});
  expect_invalid(one_class("opacity", "[[0, -0.01]]"), {"outside [0, 1]"});
  expect_invalid(one_class("opacity", "[[0, \"0.5\"]]"), {"finite numbers"});
  expect_invalid(one_class("opacity", "[[0, 0.5, 1]]"), {"finite numbers"});
  expect_invalid(one_class("opacity", "[[0, 1e999]]"), {"malformed JSON"});  // JSON has no Inf
  expect_invalid(one_class("opacity", "[[-10, 0], [-10, 0.1]]"), {"must increase", "-10 follows -10"});
  expect_invalid(one_class("opacity", "[[10, 0], [0, 0.1]]"), {"must increase"});
  expect_invalid(one_class("opacity", "[[-31, 0], [0, 0.1]]"), {"value -31", "outside the class range"});
  expect_invalid(one_class("opacity", "[[0, 0], [30.5, 0.1]]"), {"value 30.5", "outside the class range"});

  const char* duplicate = R"({"classes": [
      {"name": "a", "range": [0, 1], "color": [0, 0, 0], "opacity": [[0, 0]]},
      {"name": "a", "range": [1, 2], "color": [0, 0, 0], "opacity": [[1, 0]]}]})";
  expect_invalid(duplicate, {"duplicate class name 'a'"});
  const char* unsorted = R"({"classes": [
      {"name": "b", "range": [5, 6], "color": [0, 0, 0], "opacity": [[5, 0]]},
      {"name": "a", "range": [0, 1], "color": [0, 0, 0], "opacity": [[0, 0]]}]})";
  expect_invalid(unsorted, {"not sorted", "'a'", "'b'"});
  const char* overlapping = R"({"classes": [
      {"name": "fat", "range": [-300, -20], "color": [0, 0, 0], "opacity": [[-300, 0]]},
      {"name": "skin", "range": [-30, 30], "color": [0, 0, 0], "opacity": [[0, 0]]}]})";
  expect_invalid(overlapping, {"overlap", "'fat' [-300, -20)", "'skin' [-30, 30)"});

  auto many = [](int n) {
    std::string s = "{\"classes\": [";
    for (int i = 0; i < n; ++i) {
      const std::string k = std::to_string(i);
      if (i) s += ",";
      s += "{\"name\": \"c" + k + "\", \"range\": [" + k + ", " + std::to_string(i + 1) +
           "], \"color\": [0, 0, 0], \"opacity\": [[" + k + ", 0.5]]}";
    }
    return s + "]}";
  };
  EXPECT_EQ(TransferFunction::parse(many(254), "many").class_count(), 254);
  expect_invalid(many(255), {"255 classes", "at most 254"});
}

TEST(TransferFunction, SlothDefaultMatchesMaterials) {
  const auto tf = TransferFunction::sloth_default();
  ASSERT_EQ(tf.class_count(), 6);
  EXPECT_EQ(tf.unit_distance(), 1.0);
  for (const MaterialInfo& m : materials) {
    const int id = tf.classify(m.nominal);
    if (m.id == Material::air) {
      EXPECT_EQ(id, -1);
      EXPECT_EQ(tf.lookup(m.nominal).opacity, 0.0f);
      continue;
    }
    ASSERT_GE(id, 0) << m.name;
    EXPECT_EQ(tf.at(id).name, m.name);
    EXPECT_EQ(tf.find(m.name), id);
    EXPECT_EQ(tf.at(id).lo, m.range_lo);
    EXPECT_EQ(tf.at(id).hi, m.range_hi);
    EXPECT_EQ(tf.classify(m.range_lo), id);
    EXPECT_EQ(tf.lookup(m.range_lo).opacity, 0.0f) << m.name;  // ramps rise from 0
  }
  auto peak = [&](std::string_view name) {
    for (const auto& m : materials)
      if (m.name == name) return tf.lookup(m.nominal);
    ADD_FAILURE() << "no material " << name;
    return tf.lookup(0.0f);
  };
  EXPECT_FLOAT_EQ(peak("skin").opacity, 0.03f);
  EXPECT_FLOAT_EQ(peak("fat").opacity, 0.01f);
  EXPECT_FLOAT_EQ(peak("soft").opacity, 0.02f);
  EXPECT_FLOAT_EQ(peak("lung").opacity, 0.004f);
  EXPECT_FLOAT_EQ(peak("heart").opacity, 0.35f);
  EXPECT_FLOAT_EQ(peak("bone").opacity, 0.7f);
  EXPECT_EQ(peak("heart").colour, glm::vec3(0.95f, 0.12f, 0.12f));
  EXPECT_EQ(peak("bone").colour, glm::vec3(1.0f, 0.98f, 0.92f));
  EXPECT_EQ(peak("skin").colour, glm::vec3(0.90f, 0.72f, 0.62f));
  EXPECT_FLOAT_EQ(tf.lookup(3000.0f).opacity, 0.7f);  // held above the nominal value
}

TEST(TransferFunction, ShippedSlothFileMatchesTheDefault) {
  const fs::path file = source_root() / "datasets" / "sloth.tf.json";
  ASSERT_TRUE(fs::exists(file)) << file << " not found; set VPLANE_SOURCE_ROOT to the source tree";
  EXPECT_EQ(read_file(file), TransferFunction::sloth_default().to_json())
      << file << " differs from TransferFunction::sloth_default().to_json()";
  expect_same(TransferFunction::load(file.string()), TransferFunction::sloth_default());
}

// lookup() answers most values from its bin table; it must give classify()
// and the ramp's value bit for bit, at every class end and ramp point and
// the floats around them (where a bin's computed index may be off by one),
// and over a dense sweep. The reference ramp: linear between points as
// y_a + (v - x_a) (y_b - y_a) / (x_b - x_a) in double, held beyond the ends.
TEST(TransferFunction, LookupTableAgreesWithTheSearchBitForBit) {
  const auto reference = [](const TransferFunction& tf, float v) {
    const int id = tf.classify(v);
    if (id < 0) return std::pair<int, float>{-1, 0.0f};
    const auto& p = tf.at(id).opacity;
    if (p.empty()) return std::pair<int, float>{id, 0.0f};
    if (v <= p.front().x) return std::pair<int, float>{id, p.front().y};
    if (v >= p.back().x) return std::pair<int, float>{id, p.back().y};
    std::size_t k = 1;
    while (!(v < p[k].x)) ++k;
    const glm::vec2 a = p[k - 1], b = p[k];
    const double slope = (double(b.y) - a.y) / (double(b.x) - a.x);
    return std::pair<int, float>{id, static_cast<float>(a.y + (double(v) - a.x) * slope)};
  };
  const auto tf_gap = TransferFunction::parse(R"({"classes": [
      {"name": "a", "range": [0.1, 0.35], "color": [1, 0, 0], "opacity": [[0.1, 0.0], [0.2, 0.5], [0.3, 0.25]]},
      {"name": "b", "range": [0.5, 0.9], "color": [0, 1, 0], "opacity": [[0.6, 0.1]]},
      {"name": "c", "range": [0.9, 4000], "color": [0, 0, 1], "opacity": [[1000, 0.0], [3000, 1.0]]}]})",
                                                        "test");
  for (const auto& tf : {TransferFunction::sloth_default(), tf_gap}) {
    std::vector<float> values;
    for (int c = 0; c < tf.class_count(); ++c) {
      std::vector<float> edges = {tf.at(c).lo, tf.at(c).hi};
      for (const auto& q : tf.at(c).opacity) edges.push_back(q.x);
      for (float e : edges) {
        float v = e;
        for (int i = 0; i < 40; ++i) v = std::nextafter(v, -INFINITY);
        for (int i = 0; i < 80; ++i, v = std::nextafter(v, INFINITY)) values.push_back(v);
      }
    }
    const float lo = tf.at(0).lo, hi = tf.at(tf.class_count() - 1).hi, span = hi - lo;
    for (int i = -1000; i <= 1001000; ++i) values.push_back(lo + span * float(i) / 1e6f);
    // Whole and quarter numbers (an MRI's or a CT's values, and at
    // homogeneous voxels the interpolated ones): most class ends and ramp
    // points are whole, so these land on them (the split bins).
    for (float v = std::floor(lo) - 8.0f; v <= hi + 8.0f; v += 0.25f) values.push_back(v);
    values.push_back(std::numeric_limits<float>::quiet_NaN());
    values.push_back(INFINITY);
    values.push_back(-INFINITY);
    for (float v : values) {
      const auto got = tf.lookup(v);
      const auto want = reference(tf, v);
      ASSERT_EQ(got.class_id, want.first) << v;
      ASSERT_EQ(got.opacity, want.second) << v;
      if (got.class_id >= 0) ASSERT_EQ(got.colour, tf.at(got.class_id).colour);
    }
  }
}
