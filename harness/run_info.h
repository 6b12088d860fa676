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

}  // namespace vplane::harness
