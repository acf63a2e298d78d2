#pragma once
// The model options (what a mesh's precompute is told: ModelOptions) as text: one table that
// the command line's flags (`--inner 64`), the server's flags and upload query parameters
// (`?inner=64`), the help of `deformd info`, `apply` and `serve`, and the tests of PROTOCOL.md
// and the OpenAPI document all read. Names, ranges, defaults and messages live here only.

#include <optional>
#include <span>
#include <string>
#include <string_view>
#include <utility>
#include <vector>

#include "core/model.hpp"

namespace deformd::protocol {

enum class ModelOptionKind {
  count,   ///< an unsigned integer in [minimum, maximum]
  number,  ///< a finite number in [minimum, maximum], or (minimum, maximum] if exclusive_minimum
  choice,  ///< one of two words: choices[0] or choices[1]
};

/// One model option. get/set read and write the option in ModelOptions as a double (a count as
/// an integer value, a choice as its index 0 or 1); set is only called with checked values.
struct ModelOptionSpec {
  std::string_view name;        ///< without dashes: "inner"
  std::string_view value_name;  ///< for the help: "N"
  std::string_view help;        ///< one line; the help adds the default
  ModelOptionKind kind = ModelOptionKind::number;
  double minimum = 0;
  double maximum = 0;
  bool exclusive_minimum = false;
  std::string_view choices[2] = {};
  double (*get)(const ModelOptions&) = nullptr;
  void (*set)(ModelOptions&, double) = nullptr;
};

/// inner, outer, radius-factor, offset, inside, sigma-factor, falloff: in the order the help
/// lists them.
std::span<const ModelOptionSpec> model_option_table();

/// The table's entry named `name` (without dashes), or nullptr.
const ModelOptionSpec* find_model_option(std::string_view name);

/// What an option accepts, in words: "an integer from 0 to 10000000", "a number > 0 and <= 10",
/// "robust or paper".
std::string model_option_accepts(const ModelOptionSpec& spec);

/// `spec`'s value in `options` as text that set_model_option reads back to the same value
/// (numbers with 17 significant digits). Throws only std::bad_alloc.
std::string model_option_text(const ModelOptionSpec& spec, const ModelOptions& options);

/// `spec`'s default (ModelOptions{}) as the help shows it: the shortest text of the number.
std::string model_option_default_text(const ModelOptionSpec& spec);

/// Sets one model option from text. Returns nullopt, or a message naming the option and what it
/// accepts (then `options` is unchanged); an unknown name is "unknown model option ...".
/// Never throws.
std::optional<std::string> set_model_option(ModelOptions& options, std::string_view name,
                                            std::string_view value);

/// Every model option as (name, value) text that set_model_option reads back to the same
/// options. Throws only std::bad_alloc.
std::vector<std::pair<std::string, std::string>> model_option_values(const ModelOptions& options);

/// What single options cannot check: the inner and outer counts are not both 0. Returns
/// nullopt or "inner and outer: not both 0".
std::optional<std::string> check_model_options(const ModelOptions& options);

/// The options' help for a command line: one "  --name VALUE    help (default D)" line each,
/// the help text starting at column `column`.
std::string model_options_help(std::size_t column = 30);

}  // namespace deformd::protocol
