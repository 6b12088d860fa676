// Unit tests of harness pieces that every published number goes through:
// image_error (every rmse in results/) and the model reader behind
// `render --target-rmse` (harness/target.cpp).
#include <gtest/gtest.h>

#include <unistd.h>

#include <cmath>
#include <filesystem>
#include <fstream>
#include <stdexcept>
#include <string>
#include <vector>

#include "datasets/error.h"
#include "harness/fit.h"
#include "harness/image_io.h"
#include "harness/protocol_runner.h"
#include "harness/target.h"

namespace fs = std::filesystem;
using namespace vplane;

TEST(ImageError, KnownDifferencesGiveTheirRmseAndMaximum) {
  const std::size_t n = 50;
  std::vector<glm::vec4> a(n, glm::vec4(0.25f)), b = a;
  EXPECT_EQ(harness::image_error(a, b).rmse, 0.0);
  EXPECT_EQ(harness::image_error(a, b).max_abs, 0.0);
  // One channel of one pixel off by 0.5: rmse = sqrt(0.25 / (4 n)).
  b[7].g += 0.5f;
  auto e = harness::image_error(a, b);
  EXPECT_NEAR(e.rmse, std::sqrt(0.25 / (4.0 * n)), 1e-12);
  EXPECT_NEAR(e.max_abs, 0.5, 1e-7);
  // Symmetric, and every channel counts (alpha too).
  EXPECT_EQ(harness::image_error(b, a).rmse, e.rmse);
  b[30].a -= 0.25f;
  e = harness::image_error(a, b);
  EXPECT_NEAR(e.rmse, std::sqrt((0.25 + 0.0625) / (4.0 * n)), 1e-9);
  // Every pixel off by d: rmse d.
  std::vector<glm::vec4> c(n, glm::vec4(0.25f + 0.125f));
  EXPECT_NEAR(harness::image_error(a, c).rmse, 0.125, 1e-7);
  EXPECT_EQ(harness::image_error({}, {}).rmse, 0.0);
}

TEST(ImageError, ImagesOfDifferentSizesAreRefused) {
  const std::vector<glm::vec4> a(10, glm::vec4(0.0f)), b(11, glm::vec4(0.0f));
  EXPECT_THROW(harness::image_error(a, b), std::invalid_argument);
  EXPECT_THROW(harness::image_error(b, a), std::invalid_argument);
}

namespace {

struct ModelFile {
  fs::path path = fs::temp_directory_path() / ("vplane_test_model_" + std::to_string(::getpid()) + ".json");
  explicit ModelFile(const std::string& text) { std::ofstream(path) << text; }
  ~ModelFile() { fs::remove(path); }
};

const char* const good_model = R"({"sloth": {
  "time": {"a": 0.01, "b": 1e-6, "c": 1e-9},
  "error": {"d": 0.5, "p": 1.0, "e": 0.01, "q": 1.0},
  "dims": [128, 197, 128], "samples_times_h": 3e6}})";

}  // namespace

// A model missing a key, or with unusable dims, is one InputError naming
// the file, whatever is missing (not undefined behaviour).
TEST(TargetModel, IncompleteModelsAreInputErrors) {
  const std::vector<std::string> bad = {
      R"({"other": {}})",
      R"({"sloth": {}})",
      R"({"sloth": {"time": {"a": 1, "b": 1, "c": 1}, "dims": [1, 1, 1]}})",
      R"({"sloth": {"time": {"a": 1, "b": 1}, "error": {"d": 1, "p": 1, "e": 1, "q": 1}, "dims": [1, 1, 1]}})",
      R"({"sloth": {"time": {"a": 1, "b": 1, "c": 1}, "error": {"d": 1, "p": 1, "e": 1, "q": 1}}})",
      R"({"sloth": {"time": {"a": 1, "b": 1, "c": 1}, "error": {"d": 1, "p": 1, "e": 1, "q": 1}, "dims": [1, 1]}})",
      R"({"sloth": {"time": {"a": 1, "b": 1, "c": 1}, "error": {"d": 1, "p": 1, "e": 1, "q": 1}, "dims": [1, 0, 1]}})",
      R"({"sloth": {"time": {"a": "x", "b": 1, "c": 1}, "error": {"d": 1, "p": 1, "e": 1, "q": 1}, "dims": [1, 1, 1]}})",
      R"(not json)",
  };
  for (const std::string& text : bad) {
    const ModelFile f(text);
    try {
      harness::choose_for_target(0.01, f.path.string(), "sloth", {128, 197, 128}, 0.25);
      ADD_FAILURE() << "accepted: " << text;
    } catch (const datasets::InputError& e) {
      EXPECT_NE(std::string(e.what()).find(f.path.string()), std::string::npos) << e.what();
    }
  }
}

// The choice is the cheapest predicted to meet the target when one is, and
// a tighter target never gets a cheaper choice.
TEST(TargetModel, ChoiceMeetsTheTargetAndTighterCostsMore) {
  const ModelFile f(good_model);
  double last_seconds = 0.0;
  for (double rmse : {0.5, 0.1, 0.05, 0.02, 0.01, 0.005}) {
    const auto c = harness::choose_for_target(rmse, f.path.string(), "sloth", {128, 197, 128}, 0.25);
    if (!c.feasible) continue;
    EXPECT_LE(c.predicted_rmse, rmse);
    EXPECT_GE(c.predicted_seconds, last_seconds) << rmse;
    last_seconds = c.predicted_seconds;
  }
  EXPECT_GT(last_seconds, 0.0) << "no target was feasible under the test model";
}

// The Ceres fits recover the parameters of data made from their own models
// (exactly, and with 2 % multiplicative noise), and their predictions are
// the model formulas.
TEST(Fits, TimeAndErrorModelsRecoverKnownParameters) {
  const double a = 0.004, b = 2e-5, c = 3e-8;
  const double d = 0.4, p = 1.0, e = 0.02, q = 1.5;
  std::vector<double> ks, samples, secs, hs, errs;
  std::uint32_t seed = 12345;
  auto noise = [&] {  // +-2 %, deterministic
    seed = seed * 1664525u + 1013904223u;
    return 1.0 + 0.04 * (double(seed >> 8) / double(1u << 24) - 0.5);
  };
  for (int pass = 0; pass < 2; ++pass) {
    ks.clear(), samples.clear(), secs.clear(), hs.clear(), errs.clear();
    for (double k : {2.0, 4.0, 8.0, 16.0, 32.0})
      for (double s : {1e5, 4e5, 1.6e6}) {
        ks.push_back(k);
        samples.push_back(s);
        secs.push_back((a + b * k * k + c * s) * (pass ? noise() : 1.0));
      }
    std::vector<double> ek;
    for (double k : {2.0, 4.0, 8.0, 16.0, 32.0})
      for (double h : {0.25, 0.5, 1.0, 2.0}) {
        ek.push_back(k);
        hs.push_back(h);
        errs.push_back((d * std::pow(k, -p) + e * std::pow(h, q)) * (pass ? noise() : 1.0));
      }
    const harness::Fit t = harness::fit_time(ks, samples, secs);
    const harness::Fit f = harness::fit_error(ek, hs, errs);
    ASSERT_TRUE(t.converged);
    ASSERT_TRUE(f.converged);
    const double tol = pass ? 0.15 : 1e-4;  // relative
    EXPECT_NEAR(t.value[0], a, tol * a);
    EXPECT_NEAR(t.value[1], b, tol * b);
    EXPECT_NEAR(t.value[2], c, tol * c);
    EXPECT_NEAR(f.value[0], d, tol * d);
    EXPECT_NEAR(f.value[1], p, tol * p);
    EXPECT_NEAR(f.value[2], e, tol * e);
    EXPECT_NEAR(f.value[3], q, tol * q);
    EXPECT_NEAR(harness::predict_time(t, 8.0, 4e5), t.value[0] + t.value[1] * 64.0 + t.value[2] * 4e5, 1e-15);
    EXPECT_NEAR(harness::predict_error(f, 8.0, 0.5),
                f.value[0] * std::pow(8.0, -f.value[1]) + f.value[2] * std::pow(0.5, f.value[3]), 1e-15);
  }
}

// Ratios run by run: a drift of the machine's speed that scales both
// methods of a run alike leaves each run's ratio, and so the median, exact;
// the ratio of the two medians would not be.
TEST(PairedRatio, RunByRunRatiosCancelADriftThatMediansKeep) {
  harness::MethodStep vp, sb;
  const double drift[] = {1.0, 1.5, 0.7, 2.0, 1.1, 0.9, 1.8};
  const double ratio[] = {2.0, 2.2, 1.9, 2.1, 2.0, 2.3, 1.8};  // sorted: 1.8 1.9 2.0 2.0 2.1 2.2 2.3
  for (int i = 0; i < 7; ++i) {
    vp.seconds.push_back(0.001 * drift[i]);
    sb.seconds.push_back(0.001 * drift[i] * ratio[i]);
  }
  const harness::PairedRatio r = harness::paired_ratio(sb, vp);
  EXPECT_EQ(r.runs, 7u);
  EXPECT_NEAR(r.median, 2.0, 1e-12);
  EXPECT_NEAR(r.q1, 1.95, 1e-12);  // between the 2nd and 3rd of 7 (position 1.5)
  EXPECT_NEAR(r.q3, 2.15, 1e-12);  // position 4.5
  // Unequal counts (an interrupted step): the runs both have.
  sb.seconds.push_back(1.0);
  EXPECT_EQ(harness::paired_ratio(sb, vp).runs, 7u);
  EXPECT_EQ(harness::paired_ratio(harness::MethodStep{}, vp).runs, 0u);
}
