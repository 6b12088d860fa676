// Shared by the fuzz targets: a scratch file per process for the loaders
// that read from a path, and the rule that bad input may throw InputError
// (or std::invalid_argument / std::runtime_error naming the problem) but
// never crash, hang or leak.
#pragma once

#include <cmath>
#include <cstddef>
#include <cstdint>
#include <cstdio>
#include <fstream>
#include <iterator>
#include <string>
#include <fcntl.h>
#include <unistd.h>

#include <glm/vec3.hpp>

#include "datasets/volume.h"

namespace vplane_fuzz {

// A path under $TMPDIR (or /tmp) unique to this process, ending in `suffix`.
inline std::string scratch_path(const std::string& suffix) {
  const char* t = std::getenv("TMPDIR");
  return std::string(t && *t ? t : "/tmp") + "/vplane_fuzz_" + std::to_string(::getpid()) + suffix;
}

inline void write_file(const std::string& path, const std::uint8_t* data, std::size_t size) {
  std::ofstream f(path, std::ios::binary | std::ios::trunc);
  f.write(reinterpret_cast<const char*>(data), static_cast<std::streamsize>(size));
}

// Sends fd 2 to a scratch file while alive: for the readers whose libraries
// might print on their own (nifticlib, teem), an error must come out as one
// InputError line, never as library output. printed() is what was written.
class StderrCapture {
 public:
  StderrCapture() : path_(scratch_path(".stderr")) {
    std::fflush(stderr);
    saved_ = ::dup(2);
    const int fd = ::open(path_.c_str(), O_RDWR | O_CREAT | O_TRUNC, 0600);
    if (saved_ >= 0 && fd >= 0) ::dup2(fd, 2);
    if (fd >= 0) ::close(fd);
  }
  ~StderrCapture() { restore(); }
  // Restores fd 2 and returns what was written meanwhile.
  std::string printed() {
    restore();
    std::ifstream in(path_, std::ios::binary);
    return {std::istreambuf_iterator<char>(in), std::istreambuf_iterator<char>()};
  }

 private:
  void restore() {
    if (saved_ < 0) return;
    std::fflush(stderr);
    ::dup2(saved_, 2);
    ::close(saved_);
    saved_ = -1;
  }
  std::string path_;
  int saved_ = -1;
};

// Traps if a library printed anything while `capture` was alive.
inline void check_silent(StderrCapture& capture) {
  const std::string printed = capture.printed();
  if (!printed.empty()) {
    std::fprintf(stderr, "the reader printed to stderr: %s\n", printed.substr(0, 500).c_str());
    __builtin_trap();
  }
}

// [lo, hi] of an integer type name ("u8" ... "i32"), or false for a float type.
inline bool integer_range(const std::string& type, double& lo, double& hi) {
  if (type == "u8") return lo = 0, hi = 255, true;
  if (type == "i8") return lo = -128, hi = 127, true;
  if (type == "u16") return lo = 0, hi = 65535, true;
  if (type == "i16") return lo = -32768, hi = 32767, true;
  if (type == "u32") return lo = 0, hi = 4294967296.0, true;  // 2^32 - 1 rounds up as a float
  if (type == "i32") return lo = -2147483648.0, hi = 2147483648.0, true;
  return false;
}

// What a volume that read without error must satisfy against its own
// header: its dims and spacing, finite positive spacing, finite voxels (the
// default policy refuses others) and, when `integers` names an integer type
// whose values are stored unscaled, every voxel an integer in its range.
// Traps otherwise.
inline void check_read(const vplane::datasets::Volume& v, const vplane::datasets::Dims& dims,
                       const glm::dvec3& spacing, const std::string& integers) {
  if (v.dims() != dims || v.spacing() != spacing) __builtin_trap();
  if (v.dims().count() != static_cast<std::int64_t>(v.size())) __builtin_trap();
  for (int a = 0; a < 3; ++a)
    if (!std::isfinite(v.spacing()[a]) || !(v.spacing()[a] > 0)) __builtin_trap();
  double lo = 0, hi = 0;
  const bool exact = integer_range(integers, lo, hi);
  for (float f : v.data()) {
    if (!std::isfinite(f)) __builtin_trap();
    if (exact && (f < lo || f > hi || f != std::nearbyint(f))) __builtin_trap();
  }
}

}  // namespace vplane_fuzz
