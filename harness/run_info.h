// What every result file records about the run that made it: commit, build
// type, compiler, thread count, CPU model and date.
#pragma once

#include <string>
#include <utility>
#include <vector>

namespace vplane::harness {

struct RunInfo {
  std::string commit, build_type, compiler, cpu, date;
  int threads = 0;
  std::vector<std::pair<std::string, std::string>> fields() const;
  std::string csv_comment() const;     // "# commit: ...\n# ..." lines
  std::string markdown_line() const;   // one italic line
};

RunInfo run_info();

// Median of a sample (NaN when empty): what every timing in the results is.
double median(std::vector<double> v);

// Numbers as the result files print them: %.Ng ("0.0123", "1.5e-07").
std::string format_number(double v, int digits = 6);

// Where results go when --out is not given: $VPLANE_ROOT/results under
// harness/run (the checkout's results/), ./results otherwise.
std::string results_dir(const std::string& out_flag);

}  // namespace vplane::harness
