#include "protocol/model_options.hpp"

#include <algorithm>
#include <charconv>
#include <cmath>
#include <cstdio>

#include "protocol/messages.hpp"
#include "protocol/number_text.hpp"

namespace deformd::protocol {
namespace {

constexpr double max_model_count = 10'000'000;
constexpr double max_sigma_factor = 100;  // sigma beyond 100 radii: phi is flat, as at 100
constexpr double max_outer_offset = 10;   // x the bounding-box diagonal

using Kind = ModelOptionKind;

constexpr ModelOptionSpec table[] = {
    {"inner",
     "N",
     "inner (Voronoi) control points wanted",
     Kind::count,
     0,
     max_model_count,
     false,
     {},
     [](const ModelOptions& o) { return double(o.control_points.inner_count); },
     [](ModelOptions& o, double v) { o.control_points.inner_count = std::size_t(v); }},
    {"outer",
     "N",
     "outer control points wanted",
     Kind::count,
     0,
     max_model_count,
     false,
     {},
     [](const ModelOptions& o) { return double(o.control_points.outer_count); },
     [](ModelOptions& o, double v) { o.control_points.outer_count = std::size_t(v); }},
    {"radius-factor",
     "F",
     "influence radius = F x distance to the nearest point",
     Kind::number,
     0,
     max_radius_factor,
     true,
     {},
     [](const ModelOptions& o) { return o.control_points.radius_factor; },
     [](ModelOptions& o, double v) { o.control_points.radius_factor = v; }},
    {"offset",
     "F",
     "outer points' offset along the normal, x bbox diagonal",
     Kind::number,
     0,
     max_outer_offset,
     false,
     {},
     [](const ModelOptions& o) { return o.control_points.outer_offset; },
     [](ModelOptions& o, double v) { o.control_points.outer_offset = v; }},
    {"inside",
     "robust|paper",
     "inside test for Voronoi points",
     Kind::choice,
     0,
     1,
     false,
     {"robust", "paper"},
     [](const ModelOptions& o) {
       return o.control_points.inside_test == InsideTest::robust ? 0.0 : 1.0;
     },
     [](ModelOptions& o, double v) {
       o.control_points.inside_test = v == 0 ? InsideTest::robust : InsideTest::paper;
     }},
    {"sigma-factor",
     "F",
     "Gaussian sigma = F x influence radius",
     Kind::number,
     0,
     max_sigma_factor,
     true,
     {},
     [](const ModelOptions& o) { return o.weights.sigma_factor; },
     [](ModelOptions& o, double v) { o.weights.sigma_factor = v; }},
    {"falloff",
     "smooth|paper",
     "weight falloff at the influence radius",
     Kind::choice,
     0,
     1,
     false,
     {"smooth", "paper"},
     [](const ModelOptions& o) { return o.weights.falloff == Falloff::smooth ? 0.0 : 1.0; },
     [](ModelOptions& o, double v) {
       o.weights.falloff = v == 0 ? Falloff::smooth : Falloff::paper;
     }},
};

/// The value `text` gives `spec`, or nullopt when it is not one `spec` accepts.
std::optional<double> parse_value(const ModelOptionSpec& spec, std::string_view text) {
  switch (spec.kind) {
    case Kind::count:
      if (const auto value = read_count(text, static_cast<std::uint64_t>(spec.minimum),
                                        static_cast<std::uint64_t>(spec.maximum))) {
        return double(*value);
      }
      return std::nullopt;
    case Kind::number:
      return read_number(text, spec.minimum, spec.maximum, spec.exclusive_minimum);
    case Kind::choice:
      for (int k = 0; k < 2; ++k) {
        if (text == spec.choices[k]) return double(k);
      }
      return std::nullopt;
  }
  return std::nullopt;
}

}  // namespace

std::span<const ModelOptionSpec> model_option_table() {
  return table;
}

const ModelOptionSpec* find_model_option(std::string_view name) {
  for (const ModelOptionSpec& spec : table) {
    if (spec.name == name) return &spec;
  }
  return nullptr;
}

std::string model_option_accepts(const ModelOptionSpec& spec) {
  switch (spec.kind) {
    case Kind::count:
      return "an integer from " + number_text(spec.minimum) + " to " + number_text(spec.maximum);
    case Kind::number:
      return std::string("a number ") + (spec.exclusive_minimum ? "> " : ">= ") +
             number_text(spec.minimum) + " and <= " + number_text(spec.maximum);
    case Kind::choice:
      return std::string(spec.choices[0]) + " or " + std::string(spec.choices[1]);
  }
  return {};
}

std::string model_option_text(const ModelOptionSpec& spec, const ModelOptions& options) {
  const double value = spec.get(options);
  switch (spec.kind) {
    case Kind::count:
      return std::to_string(static_cast<std::size_t>(value));
    case Kind::number: {
      char text[40];
      std::snprintf(text, sizeof text, "%.17g", value);
      return text;
    }
    case Kind::choice:
      return std::string(spec.choices[value == 0 ? 0 : 1]);
  }
  return {};
}

std::string model_option_default_text(const ModelOptionSpec& spec) {
  const ModelOptions defaults;
  if (spec.kind == Kind::number) return number_text(spec.get(defaults));
  return model_option_text(spec, defaults);
}

std::optional<std::string> set_model_option(ModelOptions& options, std::string_view name,
                                            std::string_view value) {
  const ModelOptionSpec* spec = find_model_option(name);
  if (!spec) return "unknown model option " + shown(name);
  const std::optional<double> parsed = parse_value(*spec, value);
  if (!parsed) {
    return shown(name) + ": invalid value \"" + shown(value) + "\" (expected " +
           model_option_accepts(*spec) + ")";
  }
  spec->set(options, *parsed);
  return std::nullopt;
}

std::vector<std::pair<std::string, std::string>> model_option_values(const ModelOptions& options) {
  std::vector<std::pair<std::string, std::string>> values;
  for (const ModelOptionSpec& spec : table) {
    values.emplace_back(std::string(spec.name), model_option_text(spec, options));
  }
  return values;
}

std::optional<std::string> check_model_options(const ModelOptions& options) {
  if (options.control_points.inner_count == 0 && options.control_points.outer_count == 0) {
    return "inner and outer: not both 0";
  }
  return std::nullopt;
}

std::string model_options_help(std::size_t column) {
  std::string help;
  for (const ModelOptionSpec& spec : table) {
    std::string head = "  --" + std::string(spec.name) + " " + std::string(spec.value_name);
    head.resize(std::max(head.size() + 2, column), ' ');
    help += head + std::string(spec.help) + " (default " + model_option_default_text(spec) + ")\n";
  }
  return help;
}

}  // namespace deformd::protocol
