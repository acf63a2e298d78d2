#include "app/model_options.hpp"

#include <algorithm>
#include <charconv>

#include "protocol/messages.hpp"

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

}  // namespace

std::span<const ModelOptionInfo> model_option_table() {
  return table;
}

std::optional<std::string> set_model_option(ModelOptions& options, std::string_view name,
                                            std::string_view value) {
  if (auto problem = protocol::set_model_option(options, name, value)) return "--" + *problem;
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
