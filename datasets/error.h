// Errors raised for bad input: one line that names the file and the problem.
#pragma once

#include <stdexcept>
#include <string>

namespace vplane::datasets {

// Bad input from a user (a file, a flag, a field). Never an assert: the
// command-line tool prints what() on one line and exits non-zero.
class InputError : public std::runtime_error {
 public:
  InputError(const std::string& where, const std::string& problem)
      : std::runtime_error(where + ": " + problem) {}
};

}  // namespace vplane::datasets
