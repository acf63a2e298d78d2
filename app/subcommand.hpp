#pragma once
// The deformd binary's subcommands: each is one entry of the table in main.cpp.

#include <span>
#include <stdexcept>
#include <string>
#include <string_view>

namespace deformd::app {

/// Arguments that cannot be understood: main prints the message and a hint, exit code 2.
/// Any other exception out of a subcommand is a failure: main prints it, exit code 1.
class UsageError : public std::runtime_error {
 public:
  using std::runtime_error::runtime_error;
};

struct Subcommand {
  std::string_view name;
  std::string_view summary;  ///< one line for `deformd --help`
  std::string (*usage)();    ///< the full help of `deformd help NAME`
  /// Runs with the arguments after the name; returns the exit code.
  int (*run)(std::span<const std::string_view> args);
};

std::string info_usage();
int run_info(std::span<const std::string_view> args);

std::string apply_usage();
int run_apply(std::span<const std::string_view> args);

}  // namespace deformd::app
