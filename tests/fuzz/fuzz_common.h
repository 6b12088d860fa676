// Shared by the fuzz targets: a scratch file per process for the loaders
// that read from a path, and the rule that bad input may throw InputError
// (or std::invalid_argument / std::runtime_error naming the problem) but
// never crash, hang or leak.
#pragma once

#include <cstddef>
#include <cstdint>
#include <cstdio>
#include <fstream>
#include <string>
#include <unistd.h>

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

}  // namespace vplane_fuzz
