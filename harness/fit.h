// Cost and error models fitted with Ceres (robust Huber loss), with the
// parameters' standard deviations from the covariance at the solution.
#pragma once

#include <string>
#include <vector>

namespace vplane::harness {

struct Fit {
  std::vector<std::string> names;
  std::vector<double> value, stddev;  // stddev NaN when the covariance is rank deficient
  double rms_log_residual = 0.0;      // of log(model) - log(measured)
  int points = 0;
  bool converged = false;
  std::string describe() const;  // "a = 1.2e-3 ± 4e-5, b = ..."
};

// seconds = a + b K^2 + c samples (all >= 0), relative residuals.
Fit fit_time(const std::vector<double>& k, const std::vector<double>& samples, const std::vector<double>& seconds);
// rmse = d K^-p + e h^q (d, e >= 0), h the effective sample step (step x
// level factor); pass k empty (or all 0) for renderers without cells:
// rmse = e h^q. Residuals in log space.
Fit fit_error(const std::vector<double>& k, const std::vector<double>& h, const std::vector<double>& rmse);

// The models' predictions.
double predict_time(const Fit& f, double k, double samples);
double predict_error(const Fit& f, double k, double h);

}  // namespace vplane::harness
