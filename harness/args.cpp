// Strict option parsing for the vplane subcommands.
#include "harness/args.h"

#include <algorithm>
#include <cerrno>
#include <cmath>
#include <cstdlib>

#include "datasets/error.h"
#include "datasets/memory_limit.h"

namespace vplane::harness {

using datasets::InputError;

Args::Args(std::string command, std::vector<std::string> argv)
    : command_(std::move(command)), argv_(std::move(argv)) {}

void Args::accept(const std::vector<std::string>& valued_in, const std::vector<std::string>& flags) {
  auto is = [](const std::vector<std::string>& v, const std::string& s) {
    return std::find(v.begin(), v.end(), s) != v.end();
  };
  // Every command takes --max-memory: the limit each big allocation is
  // checked against before it is made (datasets/memory_limit.h).
  std::vector<std::string> valued = valued_in;
  valued.push_back("max-memory");
  for (std::size_t i = 0; i < argv_.size(); ++i) {
    const std::string& a = argv_[i];
    if (a == "--help" || a == "-h") {
      help_ = true;
      continue;
    }
    if (a.rfind("--", 0) == 0 && a.size() > 2) {
      std::string name = a.substr(2), value;
      bool has_value = false;
      if (auto eq = name.find('='); eq != std::string::npos) {
        value = name.substr(eq + 1);
        name = name.substr(0, eq);
        has_value = true;
      }
      if (is(flags, name)) {
        if (has_value) throw InputError(command_, "option --" + name + " takes no value");
        flags_[name] = true;
      } else if (is(valued, name)) {
        if (!has_value) {
          if (i + 1 >= argv_.size()) throw InputError(command_, "option --" + name + " needs a value");
          value = argv_[++i];
        }
        values_[name] = value;
      } else {
        throw InputError(command_, "unknown option --" + name + " (see --help)");
      }
    } else {
      positional_.push_back(a);
    }
  }
  if (auto m = get("max-memory")) datasets::set_memory_limit(datasets::parse_bytes(*m, command_));
}

bool Args::flag(const std::string& name) const { return flags_.count(name) > 0; }

std::optional<std::string> Args::get(const std::string& name) const {
  auto it = values_.find(name);
  if (it == values_.end()) return std::nullopt;
  return it->second;
}

std::string Args::require(const std::string& name) const {
  auto v = get(name);
  if (!v) throw InputError(command_, "missing required option --" + name);
  return *v;
}

std::string Args::get_or(const std::string& name, const std::string& fallback) const {
  return get(name).value_or(fallback);
}

long long Args::get_int(const std::string& name, long long fallback, long long lo, long long hi) const {
  auto v = get(name);
  if (!v) return fallback;
  errno = 0;
  char* end = nullptr;
  const long long r = std::strtoll(v->c_str(), &end, 10);
  if (errno != 0 || end == v->c_str() || *end != '\0')
    throw InputError(command_, "--" + name + " expects an integer, got '" + *v + "'");
  if (r < lo || r > hi)
    throw InputError(command_, "--" + name + " must be in [" + std::to_string(lo) + ", " +
                                   std::to_string(hi) + "], got " + *v);
  return r;
}

double Args::get_double(const std::string& name, double fallback, double lo, double hi) const {
  auto v = get(name);
  if (!v) return fallback;
  errno = 0;
  char* end = nullptr;
  const double r = std::strtod(v->c_str(), &end);
  if (errno != 0 || end == v->c_str() || *end != '\0' || !std::isfinite(r))
    throw InputError(command_, "--" + name + " expects a number, got '" + *v + "'");
  if (r < lo || r > hi)
    throw InputError(command_, "--" + name + " must be in [" + std::to_string(lo) + ", " +
                                   std::to_string(hi) + "], got " + *v);
  return r;
}

}  // namespace vplane::harness
