#include "datasets/memory_limit.h"

#include <unistd.h>

#include <atomic>
#include <cctype>
#include <cmath>
#include <cstdio>
#include <cstdlib>

#include "datasets/error.h"

namespace vplane::datasets {

namespace {

std::atomic<std::size_t> limit{0};

}  // namespace

std::size_t physical_memory() {
  const long pages = sysconf(_SC_PHYS_PAGES), size = sysconf(_SC_PAGESIZE);
  return pages > 0 && size > 0 ? static_cast<std::size_t>(pages) * static_cast<std::size_t>(size) : 0;
}

void set_memory_limit(std::size_t bytes) { limit = bytes; }

std::size_t memory_limit() {
  const std::size_t l = limit;
  return l ? l : physical_memory();
}

std::string format_bytes(double b) {
  const char* units[] = {"B", "KiB", "MiB", "GiB", "TiB", "PiB"};
  int u = 0;
  while (b >= 1024.0 && u < 5) {
    b /= 1024.0;
    ++u;
  }
  char s[32];
  std::snprintf(s, sizeof s, u == 0 ? "%.0f %s" : "%.1f %s", b, units[u]);
  return s;
}

void check_allocation(double bytes, const std::string& where, const std::string& what) {
  const std::size_t l = memory_limit();
  if (l == 0 || bytes <= double(l)) return;
  throw InputError(where, what + " needs " + format_bytes(bytes) + ", more than the memory limit of " +
                              format_bytes(double(l)) +
                              (limit ? std::string(" (--max-memory)") : std::string(" (this machine's memory)")));
}

std::size_t parse_bytes(const std::string& text, const std::string& where) {
  const char* s = text.c_str();
  char* end = nullptr;
  const double v = std::strtod(s, &end);
  std::string unit(end ? end : "");
  for (auto& c : unit) c = static_cast<char>(std::toupper(static_cast<unsigned char>(c)));
  double m = 1.0;
  if (unit.empty() || unit == "B") m = 1.0;
  else if (unit == "K" || unit == "KB" || unit == "KIB") m = 1024.0;
  else if (unit == "M" || unit == "MB" || unit == "MIB") m = 1024.0 * 1024.0;
  else if (unit == "G" || unit == "GB" || unit == "GIB") m = 1024.0 * 1024.0 * 1024.0;
  else if (unit == "T" || unit == "TB" || unit == "TIB") m = 1024.0 * 1024.0 * 1024.0 * 1024.0;
  else m = -1.0;
  if (end == s || m < 0.0 || !(v > 0.0) || !std::isfinite(v) || v * m >= 1.8e19)
    throw InputError(where, "--max-memory expects a size such as 512M, 2G or 1000000 (bytes), got '" + text + "'");
  return static_cast<std::size_t>(v * m);
}

}  // namespace vplane::datasets
