// A small, strict command-line parser shared by the vplane subcommands:
// "--name value" and "--flag", unknown options are errors, values are checked.
#pragma once

#include <map>
#include <optional>
#include <string>
#include <vector>

namespace vplane::harness {

class Args {
 public:
  // `command` names the subcommand in error messages ("vplane phantom").
  Args(std::string command, std::vector<std::string> argv);

  // Declare the options a command accepts before reading any; `flag` options
  // take no value. Throws InputError for unknown options or missing values.
  void accept(const std::vector<std::string>& valued, const std::vector<std::string>& flags = {});

  bool help() const { return help_; }
  bool flag(const std::string& name) const;
  std::optional<std::string> get(const std::string& name) const;
  std::string require(const std::string& name) const;
  std::string get_or(const std::string& name, const std::string& fallback) const;
  long long get_int(const std::string& name, long long fallback, long long lo, long long hi) const;
  double get_double(const std::string& name, double fallback, double lo, double hi) const;
  const std::vector<std::string>& positional() const { return positional_; }
  const std::string& command() const { return command_; }

 private:
  std::string command_;
  std::vector<std::string> argv_;
  std::map<std::string, std::string> values_;
  std::map<std::string, bool> flags_;
  std::vector<std::string> positional_;
  bool help_ = false;
};

}  // namespace vplane::harness
