#pragma once
// Command-line parsing for the subcommands: flags, options with a value, positionals.

#include <optional>
#include <span>
#include <string_view>
#include <utility>
#include <vector>

namespace deformd::app {

/// The options a subcommand knows, spelt with their dashes ("--json").
struct ArgumentSpec {
  std::vector<std::string_view> flags;   ///< take no value
  std::vector<std::string_view> valued;  ///< take a value: "--out FILE" or "--out=FILE"
};

/// Parsed arguments; the views point into the original arguments.
struct Arguments {
  std::vector<std::string_view> positional;
  std::vector<std::string_view> flags;
  std::vector<std::pair<std::string_view, std::string_view>> values;  ///< in command-line order

  bool has(std::string_view flag) const;
  /// The value of the last occurrence of `option`, if given.
  std::optional<std::string_view> value(std::string_view option) const;
};

/// Splits `args` by `spec`; "--" ends the options. Throws UsageError for an unknown option or
/// a missing value.
Arguments parse_arguments(std::span<const std::string_view> args, const ArgumentSpec& spec);

}  // namespace deformd::app
