#include "harness/run_info.h"

#include <algorithm>

#include <cstdio>
#include <cstdlib>
#include <ctime>
#include <fstream>
#include <limits>
#include <sstream>

#include <tbb/info.h>
#include <tbb/global_control.h>

#include "harness/build_info.h"

namespace vplane::harness {

RunInfo run_info() {
  RunInfo r;
  r.commit = VPLANE_COMMIT;
  r.build_type = VPLANE_BUILD_TYPE;
#if defined(__clang__)
  r.compiler = "clang " __clang_version__;
#elif defined(__GNUC__)
  r.compiler = "g++ " __VERSION__;
#else
  r.compiler = "unknown";
#endif
  r.threads = static_cast<int>(tbb::global_control::active_value(tbb::global_control::max_allowed_parallelism));
  std::ifstream cpu("/proc/cpuinfo");
  for (std::string line; std::getline(cpu, line);)
    if (line.rfind("model name", 0) == 0) {
      const auto k = line.find(':');
      r.cpu = k == std::string::npos ? line : line.substr(k + 2);
      break;
    }
  if (r.cpu.empty()) r.cpu = "unknown";
  const std::time_t now = std::time(nullptr);
  char buf[32];
  std::strftime(buf, sizeof buf, "%Y-%m-%dT%H:%M:%SZ", std::gmtime(&now));
  r.date = buf;
  return r;
}

double median(std::vector<double> v) {
  if (v.empty()) return std::numeric_limits<double>::quiet_NaN();
  std::sort(v.begin(), v.end());
  const std::size_t n = v.size();
  return n % 2 ? v[n / 2] : 0.5 * (v[n / 2 - 1] + v[n / 2]);
}

std::string format_number(double v, int digits) {
  char b[40];
  std::snprintf(b, sizeof b, "%.*g", digits, v);
  return b;
}

std::string results_dir(const std::string& out_flag) {
  if (!out_flag.empty()) return out_flag;
  const char* root = std::getenv("VPLANE_ROOT");
  return root && *root ? std::string(root) + "/results" : std::string("results");
}

std::vector<std::pair<std::string, std::string>> RunInfo::fields() const {
  return {{"commit", commit}, {"build", build_type}, {"compiler", compiler},
          {"threads", std::to_string(threads)}, {"cpu", cpu}, {"date", date}};
}

std::string RunInfo::csv_comment() const {
  std::ostringstream s;
  for (const auto& [k, v] : fields()) s << "# " << k << ": " << v << "\n";
  return s.str();
}

std::string RunInfo::markdown_line() const {
  std::ostringstream s;
  s << "_Commit " << commit << ", " << build_type << " build, " << compiler << ", " << threads << " threads, " << cpu
    << ", " << date << "._\n";
  return s.str();
}

}  // namespace vplane::harness
