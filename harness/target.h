// Choosing K and the level for an error target from the models fitted by
// `vplane error-time` (harness/fit.h).
#pragma once

#include <string>

#include "datasets/volume.h"

namespace vplane::harness {

struct TargetChoice {
  int rate = 8;
  int factor = 1;  // 1: the full data, 2: averaged in pairs along z
  double predicted_rmse = 0.0, predicted_seconds = 0.0;
  bool feasible = false;  // some candidate is predicted to meet the target
};

// Among K in {2, 4, ..., 64} and the full and z/2 levels at sample step
// `step`, the cheapest the model predicts meets `rmse`; if none does, the
// most accurate. Seconds scale with the volume's voxels against the model's.
// Throws InputError(model_file, ...) for a missing or unusable model.
TargetChoice choose_for_target(double rmse, const std::string& model_file, const std::string& phantom,
                               const datasets::Dims& dims, double step);

}  // namespace vplane::harness
