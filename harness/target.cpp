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
  const auto& m = j[phantom];
  Fit time, error;
  try {
    time.value = {m["time"]["a"].get<double>(), m["time"]["b"].get<double>(), m["time"]["c"].get<double>()};
    error.value = {m["error"]["d"].get<double>(), m["error"]["p"].get<double>(), m["error"]["e"].get<double>(),
                   m["error"]["q"].get<double>()};
  } catch (const nlohmann::json::exception&) {
    throw datasets::InputError(file, "model for '" + phantom + "' is incomplete (a fit did not converge?)");
  }
  for (double v : time.value)
    if (!std::isfinite(v)) throw datasets::InputError(file, "model for '" + phantom + "' has a non-finite time parameter");
  for (double v : error.value)
    if (!std::isfinite(v)) throw datasets::InputError(file, "model for '" + phantom + "' has a non-finite error parameter");
  double voxels_model = 1.0;
  for (const auto& d : m["dims"]) voxels_model *= d.get<double>();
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
