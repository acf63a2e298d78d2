#include "app/model_options.hpp"

#include <algorithm>
#include <charconv>
#include <cmath>
#include <cstdint>

namespace deformd::app {
namespace {

constexpr ModelOptionInfo table[] = {
    {"inner", "N", "inner (Voronoi) control points wanted"},
    {"outer", "N", "outer control points wanted"},
    {"radius-factor", "F", "influence radius = F x distance to the nearest point"},
    {"offset", "F", "outer points' offset along the normal, x bbox diagonal"},
    {"inside", "robust|paper", "inside test for Voronoi points"},
    {"sigma-factor", "F", "Gaussian sigma = F x influence radius"},
    {"falloff", "smooth|paper", "weight falloff at the influence radius"},
};

constexpr std::uint64_t max_count = 10'000'000;

std::optional<std::uint64_t> parse_count(std::string_view text) {
  std::uint64_t value = 0;
  const auto [end, error] = std::from_chars(text.data(), text.data() + text.size(), value);
  if (error != std::errc() || end != text.data() + text.size() || value > max_count) {
    return std::nullopt;
  }
  return value;
}

std::optional<double> parse_number(std::string_view text) {
  double value = 0;
  const auto [end, error] = std::from_chars(text.data(), text.data() + text.size(), value);
  if (error != std::errc() || end != text.data() + text.size() || !std::isfinite(value)) {
    return std::nullopt;
  }
  return value;
}

std::string invalid(std::string_view name, std::string_view value, std::string_view expected) {
  return "--" + std::string(name) + ": invalid value '" + std::string(value) + "' (expected " +
         std::string(expected) + ")";
}

}  // namespace

std::span<const ModelOptionInfo> model_option_table() {
  return table;
}

std::optional<std::string> set_model_option(ModelOptions& options, std::string_view name,
                                            std::string_view value) {
  if (name == "inner" || name == "outer") {
    const auto count = parse_count(value);
    if (!count) return invalid(name, value, "an integer from 0 to 10000000");
    (name == "inner" ? options.control_points.inner_count : options.control_points.outer_count) =
        static_cast<std::size_t>(*count);
  } else if (name == "radius-factor" || name == "sigma-factor") {
    const auto number = parse_number(value);
    if (!number || !(*number > 0)) return invalid(name, value, "a number > 0");
    (name == "radius-factor" ? options.control_points.radius_factor
                             : options.weights.sigma_factor) = *number;
  } else if (name == "offset") {
    const auto number = parse_number(value);
    if (!number || !(*number >= 0)) return invalid(name, value, "a number >= 0");
    options.control_points.outer_offset = *number;
  } else if (name == "inside") {
    if (value != "robust" && value != "paper") return invalid(name, value, "robust or paper");
    options.control_points.inside_test = value == "robust" ? InsideTest::robust : InsideTest::paper;
  } else if (name == "falloff") {
    if (value != "smooth" && value != "paper") return invalid(name, value, "smooth or paper");
    options.weights.falloff = value == "smooth" ? Falloff::smooth : Falloff::paper;
  } else {
    return "unknown model option --" + std::string(name);
  }
  return std::nullopt;
}

std::optional<std::string> check_model_options(const ModelOptions& options) {
  if (options.control_points.inner_count == 0 && options.control_points.outer_count == 0) {
    return "--inner and --outer cannot both be 0";
  }
  return std::nullopt;
}

namespace {

std::string default_value(std::string_view name) {
  const ModelOptions defaults;
  const auto number = [](double value) {
    char buffer[32];
    const auto result = std::to_chars(buffer, buffer + sizeof buffer, value);
    return std::string(buffer, result.ptr);
  };
  if (name == "inner") return std::to_string(defaults.control_points.inner_count);
  if (name == "outer") return std::to_string(defaults.control_points.outer_count);
  if (name == "radius-factor") return number(defaults.control_points.radius_factor);
  if (name == "offset") return number(defaults.control_points.outer_offset);
  if (name == "sigma-factor") return number(defaults.weights.sigma_factor);
  if (name == "inside") {
    return defaults.control_points.inside_test == InsideTest::robust ? "robust" : "paper";
  }
  return defaults.weights.falloff == Falloff::smooth ? "smooth" : "paper";
}

}  // namespace

std::string model_options_help() {
  std::string help;
  for (const ModelOptionInfo& option : table) {
    std::string head = "  --" + std::string(option.name) + " " + std::string(option.value_name);
    head.resize(std::max<std::size_t>(head.size() + 2, 30), ' ');
    help += head + std::string(option.help) + " (default " + default_value(option.name) + ")\n";
  }
  return help;
}

}  // namespace deformd::app
