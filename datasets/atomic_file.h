// Crash-safe output: every file vplane writes is first written to a temporary
// file in the same directory (".NAME.tmp.PID.N") and renamed into place only
// once it is complete. A failed write (an exception, a full disk, a missing
// directory) removes the temporary, so readers never see a half-written file
// and an older file of the same name survives intact.
#pragma once

#include <unistd.h>
#include <fcntl.h>

#include <atomic>
#include <cerrno>
#include <cstring>
#include <filesystem>
#include <fstream>
#include <functional>
#include <string>
#include <system_error>

#include "datasets/error.h"

namespace vplane::datasets {

// Throws InputError(path, ...) unless the directory `path` would be created in
// exists; commands call it before long computations so that a typo in --out
// fails in milliseconds rather than after the work is done.
inline void check_output_directory(const std::string& path) {
  namespace fs = std::filesystem;
  if (path.empty()) throw InputError("(empty path)", "no output file name given");
  const fs::path p(path);
  if (!p.has_filename()) throw InputError(path, "output path names a directory, not a file");
  const fs::path dir = p.parent_path().empty() ? fs::path(".") : p.parent_path();
  std::error_code ec;
  if (!fs::is_directory(dir, ec))
    throw InputError(path, "cannot write: directory '" + dir.string() + "' does not exist");
  if (fs::is_directory(p, ec)) throw InputError(path, "cannot write: it is a directory");
}

// One file being written. The constructor only picks the temporary name;
// whoever writes creates temp_path(). commit() makes it durable (fsync) and
// renames it to path(); the destructor removes the temporary if commit() was
// not reached, e.g. because the writer threw.
class AtomicFile {
 public:
  explicit AtomicFile(std::string path) : path_(std::move(path)) {
    check_output_directory(path_);
    // PID keeps concurrent processes apart, the counter concurrent writers
    // within one process.
    static std::atomic<unsigned> counter{0};
    const std::filesystem::path p(path_);
    // Appended piecewise: gcc 12 warns (-Wrestrict, falsely) about "." + string.
    std::string name(1, '.');
    name += p.filename().string();
    name += ".tmp.";
    name += std::to_string(::getpid());
    name += '.';
    name += std::to_string(counter.fetch_add(1));
    temp_ = (p.parent_path() / name).string();
  }
  AtomicFile(const AtomicFile&) = delete;
  AtomicFile& operator=(const AtomicFile&) = delete;
  ~AtomicFile() {
    if (!committed_) {
      std::error_code ec;
      std::filesystem::remove(temp_, ec);  // best effort; nothing to report from a destructor
    }
  }

  const std::string& path() const { return path_; }
  const std::string& temp_path() const { return temp_; }

  void commit() {
    // fsync before rename: otherwise a power cut can leave the new name
    // pointing at an empty file on some file systems.
    const int fd = ::open(temp_.c_str(), O_RDONLY);
    if (fd < 0) throw InputError(path_, std::string("cannot write: ") + std::strerror(errno));
    const bool synced = ::fsync(fd) == 0;
    const int sync_errno = errno;
    ::close(fd);
    if (!synced) throw InputError(path_, std::string("cannot write: ") + std::strerror(sync_errno));
    std::error_code ec;
    std::filesystem::rename(temp_, path_, ec);
    if (ec) throw InputError(path_, "cannot write: " + ec.message());
    committed_ = true;
  }

 private:
  std::string path_;
  std::string temp_;
  bool committed_ = false;
};

// Opens a binary stream on the file's temporary, hands it to `write`, checks
// that every byte reached the file and leaves the commit to the caller (so
// that several files can be committed together, e.g. raw + sidecar).
inline void write_stream_to(AtomicFile& file, const std::function<void(std::ostream&)>& write) {
  std::ofstream out(file.temp_path(), std::ios::binary | std::ios::trunc);
  if (!out) throw InputError(file.path(), std::string("cannot write: ") + std::strerror(errno));
  write(out);
  out.flush();
  if (!out) throw InputError(file.path(), std::string("cannot write: ") + std::strerror(errno));
  out.close();
  if (out.fail()) throw InputError(file.path(), std::string("cannot write: ") + std::strerror(errno));
}

// Writes `path` with a stream writer, atomically.
inline void write_file_atomically(const std::string& path,
                                  const std::function<void(std::ostream&)>& write) {
  AtomicFile file(path);
  write_stream_to(file, write);
  file.commit();
}

// Writes `path` with a writer that needs a file name (e.g. openvdb::io::File):
// `write` must create the file it is given, which is then renamed into place.
inline void write_path_atomically(const std::string& path,
                                  const std::function<void(const std::string& temp_path)>& write) {
  AtomicFile file(path);
  write(file.temp_path());
  file.commit();
}

}  // namespace vplane::datasets
