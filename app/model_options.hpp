#pragma once
// The options that set a mesh's precompute (ModelOptions), parsed from text: the command line's
// --inner 64 and, later, the server's upload parameters use the same names and checks.

#include <optional>
#include <span>
#include <string>
#include <string_view>

#include "core/model.hpp"

namespace deformd::app {

struct ModelOptionInfo {
  std::string_view name;        ///< without dashes: "inner"
  std::string_view value_name;  ///< for help: "N"
  std::string_view help;        ///< one line; the help adds the default from ModelOptions{}
};

/// inner, outer, radius-factor, offset, inside, sigma-factor, falloff.
std::span<const ModelOptionInfo> model_option_table();

/// Sets option `name` (as in the table) from `value` with protocol::set_model_option (the same
/// names and checks as the server's upload parameters). Returns nullopt, or a message naming
/// the flag and what it accepts (then `options` is unchanged). Never throws.
std::optional<std::string> set_model_option(ModelOptions& options, std::string_view name,
                                            std::string_view value);

/// Checks what single options cannot: inner and outer counts not both 0.
std::optional<std::string> check_model_options(const ModelOptions& options);

/// The options' help, one "  --name VALUE  help" line each.
std::string model_options_help();

}  // namespace deformd::app
