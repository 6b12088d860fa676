#include "harness/target.h"

#include <cmath>
#include <fstream>
#include <sstream>

#include <nlohmann/json.hpp>

#include "datasets/error.h"
#include "harness/fit.h"

namespace vplane::harness {

TargetChoice choose_for_target(double rmse, const std::string& file, const std::string& phantom,
                               const datasets::Dims& dims, double step) {
  std::ifstream in(file);
  if (!in) throw datasets::InputError(file, "cannot open (run `harness/run error-time` first)");
  nlohmann::json j;
  try {
    in >> j;
  } catch (const nlohmann::json::exception&) {
    throw datasets::InputError(file, "not a model file written by vplane error-time");
  }
  if (!j.contains(phantom)) throw datasets::InputError(file, "has no model for phantom '" + phantom + "'");
  const nlohmann::json& m = j.at(phantom);
  Fit time, error;
  double voxels_model = 1.0;
  // at() throws on a missing key (const operator[] would be undefined).
  try {
    const nlohmann::json &t = m.at("time"), &e = m.at("error");
    time.value = {t.at("a").get<double>(), t.at("b").get<double>(), t.at("c").get<double>()};
    error.value = {e.at("d").get<double>(), e.at("p").get<double>(), e.at("e").get<double>(), e.at("q").get<double>()};
    const nlohmann::json& dims_model = m.at("dims");
    if (!dims_model.is_array() || dims_model.size() != 3)
      throw datasets::InputError(file, "model for '" + phantom + "' has no dims [x, y, z]");
    for (const auto& d : dims_model) voxels_model *= d.get<double>();
  } catch (const nlohmann::json::exception&) {
    throw datasets::InputError(file, "model for '" + phantom + "' is incomplete (a fit did not converge?)");
  }
  if (!(voxels_model > 0.0) || !std::isfinite(voxels_model))
    throw datasets::InputError(file, "model for '" + phantom + "' has dims that are not positive");
  for (double v : time.value)
    if (!std::isfinite(v)) throw datasets::InputError(file, "model for '" + phantom + "' has a non-finite time parameter");
  for (double v : error.value)
    if (!std::isfinite(v)) throw datasets::InputError(file, "model for '" + phantom + "' has a non-finite error parameter");
  const double scale = double(dims.count()) / voxels_model;
  const double samples_h = m.value("samples_times_h", 0.0) * scale;
  TargetChoice best, most_accurate;
  best.predicted_seconds = INFINITY;
  most_accurate.predicted_rmse = INFINITY;
  for (int factor : {1, 2})
    for (int k = 2; k <= 64; k *= 2) {
      const double h = step * factor;
      const double e = predict_error(error, k, h);
      const double t = time.value[0] + (time.value[1] * k * k + time.value[2] * samples_h / h) * scale;
      if (e <= rmse && t < best.predicted_seconds) best = {k, factor, e, t, true};
      if (e < most_accurate.predicted_rmse) most_accurate = {k, factor, e, t, false};
    }
  return best.feasible ? best : most_accurate;
}

}  // namespace vplane::harness
