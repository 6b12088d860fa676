#include "harness/fit.h"

#include <cmath>
#include <cstdio>
#include <limits>
#include <sstream>

#include <ceres/ceres.h>
#include <glog/logging.h>

#include <mutex>

namespace vplane::harness {

namespace {

// Parameters are logs of the positive coefficients, so they stay positive.
struct TimeResidual {
  double k, samples, seconds;
  template <class T>
  bool operator()(const T* la, const T* lb, const T* lc, T* r) const {
    const T model = exp(la[0]) + exp(lb[0]) * T(k * k) + exp(lc[0]) * T(samples);
    r[0] = (model - T(seconds)) / T(seconds);
    return true;
  }
};

struct ErrorResidual {
  double k, h, rmse;
  template <class T>
  bool operator()(const T* ld, const T* p, const T* le, const T* q, T* r) const {
    const T model = exp(ld[0]) * pow(T(k), -p[0]) + exp(le[0]) * pow(T(h), q[0]);
    r[0] = log(model) - T(std::log(rmse));
    return true;
  }
};

struct StepErrorResidual {
  double h, rmse;
  template <class T>
  bool operator()(const T* le, const T* q, T* r) const {
    r[0] = le[0] + q[0] * T(std::log(h)) - T(std::log(rmse));
    return true;
  }
};

// Ceres logs through glog: keep it to errors, on stderr, set up once.
void quiet_glog() {
  static std::once_flag once;
  std::call_once(once, [] {
    FLAGS_logtostderr = true;
    FLAGS_minloglevel = 2;
    google::InitGoogleLogging("vplane");
  });
}

void solve(ceres::Problem& problem, Fit& f) {
  quiet_glog();
  ceres::Solver::Options o;
  o.linear_solver_type = ceres::DENSE_QR;
  o.max_num_iterations = 200;
  o.logging_type = ceres::SILENT;
  ceres::Solver::Summary s;
  ceres::Solve(o, &problem, &s);
  f.converged = s.termination_type == ceres::CONVERGENCE;
}

// Standard deviations of the given blocks (each one scalar).
std::vector<double> stddevs(ceres::Problem& problem, const std::vector<double*>& blocks) {
  ceres::Covariance::Options o;
  ceres::Covariance cov(o);
  std::vector<std::pair<const double*, const double*>> pairs;
  for (double* b : blocks) pairs.emplace_back(b, b);
  std::vector<double> out(blocks.size(), std::numeric_limits<double>::quiet_NaN());
  if (!cov.Compute(pairs, &problem)) return out;
  for (std::size_t i = 0; i < blocks.size(); ++i) {
    double c = 0.0;
    cov.GetCovarianceBlock(blocks[i], blocks[i], &c);
    out[i] = std::sqrt(std::max(c, 0.0));
  }
  return out;
}

}  // namespace

std::string Fit::describe() const {
  std::ostringstream s;
  for (std::size_t i = 0; i < names.size(); ++i) {
    char b[96];
    std::snprintf(b, sizeof b, "%s = %.4g ± %.2g", names[i].c_str(), value[i], stddev[i]);
    s << (i ? ", " : "") << b;
  }
  char b[96];
  std::snprintf(b, sizeof b, " (%d points, rms log residual %.3f%s)", points, rms_log_residual,
                converged ? "" : ", not converged");
  s << b;
  return s.str();
}

Fit fit_time(const std::vector<double>& k, const std::vector<double>& samples, const std::vector<double>& seconds) {
  Fit f;
  f.names = {"a (s)", "b (s per K^2)", "c (s per sample)"};
  double la = std::log(1e-4), lb = std::log(1e-6), lc = std::log(1e-8);
  ceres::Problem problem;
  for (std::size_t i = 0; i < seconds.size(); ++i) {
    if (!(seconds[i] > 0.0)) continue;
    problem.AddResidualBlock(new ceres::AutoDiffCostFunction<TimeResidual, 1, 1, 1, 1>(
                                 new TimeResidual{k[i], samples[i], seconds[i]}),
                             new ceres::HuberLoss(0.2), &la, &lb, &lc);
    ++f.points;
  }
  if (f.points < 3) return f;
  solve(problem, f);
  const std::vector<double> sd = stddevs(problem, {&la, &lb, &lc});
  // d(exp x) = exp(x) dx.
  f.value = {std::exp(la), std::exp(lb), std::exp(lc)};
  f.stddev = {f.value[0] * sd[0], f.value[1] * sd[1], f.value[2] * sd[2]};
  double ss = 0.0;
  for (std::size_t i = 0; i < seconds.size(); ++i)
    if (seconds[i] > 0.0) {
      const double r = std::log(predict_time(f, k[i], samples[i])) - std::log(seconds[i]);
      ss += r * r;
    }
  f.rms_log_residual = std::sqrt(ss / f.points);
  return f;
}

Fit fit_error(const std::vector<double>& k, const std::vector<double>& h, const std::vector<double>& rmse) {
  Fit f;
  bool cells = false;
  for (double v : k) cells = cells || v > 0.0;
  ceres::Problem problem;
  double ld = std::log(0.02), p = 1.0, le = std::log(0.005), q = 1.0;
  for (std::size_t i = 0; i < rmse.size(); ++i) {
    if (!(rmse[i] > 0.0)) continue;
    if (cells)
      problem.AddResidualBlock(new ceres::AutoDiffCostFunction<ErrorResidual, 1, 1, 1, 1, 1>(
                                   new ErrorResidual{k[i], h[i], rmse[i]}),
                               new ceres::HuberLoss(0.3), &ld, &p, &le, &q);
    else
      problem.AddResidualBlock(new ceres::AutoDiffCostFunction<StepErrorResidual, 1, 1, 1>(
                                   new StepErrorResidual{h[i], rmse[i]}),
                               new ceres::HuberLoss(0.3), &le, &q);
    ++f.points;
  }
  if (f.points < (cells ? 4 : 2)) return f;
  solve(problem, f);
  if (cells) {
    f.names = {"d", "p", "e", "q"};
    const std::vector<double> sd = stddevs(problem, {&ld, &p, &le, &q});
    f.value = {std::exp(ld), p, std::exp(le), q};
    f.stddev = {f.value[0] * sd[0], sd[1], f.value[2] * sd[2], sd[3]};
  } else {
    f.names = {"e", "q"};
    const std::vector<double> sd = stddevs(problem, {&le, &q});
    f.value = {std::exp(le), q};
    f.stddev = {f.value[0] * sd[0], sd[1]};
  }
  double ss = 0.0;
  for (std::size_t i = 0; i < rmse.size(); ++i)
    if (rmse[i] > 0.0) {
      const double r = std::log(predict_error(f, cells ? k[i] : 0.0, h[i])) - std::log(rmse[i]);
      ss += r * r;
    }
  f.rms_log_residual = std::sqrt(ss / f.points);
  return f;
}

double predict_time(const Fit& f, double k, double samples) {
  if (f.value.size() != 3) return std::numeric_limits<double>::quiet_NaN();
  return f.value[0] + f.value[1] * k * k + f.value[2] * samples;
}

double predict_error(const Fit& f, double k, double h) {
  if (f.value.size() == 4) return f.value[0] * std::pow(k, -f.value[1]) + f.value[2] * std::pow(h, f.value[3]);
  if (f.value.size() == 2) return f.value[0] * std::pow(h, f.value[1]);
  return std::numeric_limits<double>::quiet_NaN();
}

}  // namespace vplane::harness
