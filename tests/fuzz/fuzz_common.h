// Shared by the fuzz targets: a scratch file per process for the loaders
// that read from a path, and the rule that bad input may throw InputError
// (or std::invalid_argument / std::runtime_error naming the problem) but
// never crash, hang or leak.
#pragma once

#include <cstddef>
#include <cstdint>
#include <cstdio>
#include <fstream>
#include <iterator>
#include <string>
#include <fcntl.h>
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

}  // namespace vplane_fuzz
