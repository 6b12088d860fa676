// Shared by the fuzz targets: a scratch file per process for the loaders
// that read from a path, and the rule that bad input may throw InputError
// (or std::invalid_argument / std::runtime_error naming the problem) but
// never crash, hang or leak.
#pragma once

#include <cmath>
#include <cstddef>
#include <cstdint>
#include <cstdio>
#include <cstring>
#include <vector>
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

// ---- Round trips: a valid volume made from the input, written by the
// format's own library (nifticlib, teem, OpenVDB), must read back as written.

// The scalar types the readers take, by the name read_*_header reports.
inline constexpr const char* kTypeNames[] = {"u8", "i8", "u16", "i16", "u32", "i32", "f32", "f64"};
inline constexpr std::size_t kTypeSizes[] = {1, 1, 2, 2, 4, 4, 4, 8};

// A small volume of one type built from fuzz bytes: dims from the first
// three, the type from the fourth, spacing from the fifth, each voxel's bits
// from the bytes after (cyclically). Floats that are not finite or above
// 1e37 in magnitude become 0, so that the volume, scaled by at most 2 in
// magnitude, is one the readers must accept (finite as float). `values` holds each voxel as the file stores it, `bytes` the same
// in native byte order.
struct Generated {
  vplane::datasets::Dims dims;
  int type = 0;
  glm::dvec3 spacing{1.0};
  std::vector<double> values;
  std::vector<unsigned char> bytes;
  std::string type_name() const { return kTypeNames[type]; }
};

inline Generated generate(const std::uint8_t* data, std::size_t size) {
  Generated g;
  auto at = [&](std::size_t i) -> std::uint8_t { return size ? data[i % size] : 0; };
  g.dims = {1 + at(0) % 6, 1 + at(1) % 5, 1 + at(2) % 4};
  g.type = at(3) % 8;
  // Spacings a float holds exactly (NIfTI-1 stores pixdim as float).
  const double steps[] = {0.25, 0.5, 0.75, 1.0, 1.25, 2.0, 3.0, 0.125};
  g.spacing = {steps[at(4) % 8], steps[(at(4) >> 3) % 8], steps[(at(4) >> 5) % 8]};
  const std::size_t n = static_cast<std::size_t>(g.dims.count());
  const std::size_t w = kTypeSizes[g.type];
  g.bytes.resize(n * w);
  g.values.resize(n);
  for (std::size_t i = 0; i < n; ++i) {
    unsigned char b[8];
    for (std::size_t k = 0; k < w; ++k) b[k] = at(5 + i * w + k);
    double d = 0;
    switch (g.type) {
      case 0: { std::uint8_t v; std::memcpy(&v, b, 1); d = v; break; }
      case 1: { std::int8_t v; std::memcpy(&v, b, 1); d = v; break; }
      case 2: { std::uint16_t v; std::memcpy(&v, b, 2); d = v; break; }
      case 3: { std::int16_t v; std::memcpy(&v, b, 2); d = v; break; }
      case 4: { std::uint32_t v; std::memcpy(&v, b, 4); d = v; break; }
      case 5: { std::int32_t v; std::memcpy(&v, b, 4); d = v; break; }
      case 6: {
        float v; std::memcpy(&v, b, 4);
        if (!std::isfinite(v) || std::fabs(v) > 1e37f) { v = 0; std::memset(b, 0, 4); }
        d = v; break;
      }
      case 7: {
        double v; std::memcpy(&v, b, 8);
        if (!std::isfinite(v) || std::fabs(v) > 1e37) { v = 0; std::memset(b, 0, 8); }
        d = v; break;
      }
    }
    std::memcpy(g.bytes.data() + i * w, b, w);
    g.values[i] = d;
  }
  return g;
}

// Traps unless `v` has g's dims and spacing and every voxel equals the
// stored value (times slope plus inter when slope is not 0) converted to
// float once.
inline void check_round_trip(const vplane::datasets::Volume& v, const Generated& g,
                             double slope = 0, double inter = 0) {
  if (v.dims() != g.dims || v.spacing() != g.spacing) {
    std::fprintf(stderr, "round trip: dims or spacing differ (%s)\n", g.type_name().c_str());
    __builtin_trap();
  }
  for (std::size_t i = 0; i < g.values.size(); ++i) {
    const double d = slope != 0 ? g.values[i] * slope + inter : g.values[i];
    const float want = static_cast<float>(d);
    if (!(v.data()[i] == want)) {
      std::fprintf(stderr, "round trip: %s voxel %zu read %.9g, written %.17g\n",
                   g.type_name().c_str(), i, double(v.data()[i]), d);
      __builtin_trap();
    }
  }
}

}  // namespace vplane_fuzz
