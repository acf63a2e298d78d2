// The model option table against its readers and its documents: every option parses its
// default, its bounds and its words; values round-trip; the OpenAPI document's upload
// parameters and PROTOCOL.md's upload paragraph state the table's ranges and defaults.

#include "protocol/model_options.hpp"

#include <gtest/gtest.h>
#include <nlohmann/json.hpp>

#include <fstream>
#include <random>
#include <sstream>
#include <string>

namespace deformd::protocol {
namespace {

using nlohmann::json;

std::string source_file(const std::string& path) {
  std::ifstream in(std::string(DEFORMD_SOURCE_DIR) + "/" + path);
  EXPECT_TRUE(in) << path;
  std::stringstream text;
  text << in.rdbuf();
  return text.str();
}

std::string text_of(double value) {
  std::ostringstream out;
  out.precision(17);
  out << value;
  return out.str();
}

/// `options` with the bit patterns of every option compared through their text.
bool same_options(const ModelOptions& a, const ModelOptions& b) {
  return model_option_values(a) == model_option_values(b);
}

TEST(ModelOptions, EveryOptionTakesItsDefaultItsBoundsAndNothingBeyond) {
  ASSERT_EQ(model_option_table().size(), 7u);
  for (const ModelOptionSpec& spec : model_option_table()) {
    SCOPED_TRACE(std::string(spec.name));
    EXPECT_EQ(find_model_option(spec.name), &spec);
    ModelOptions options;
    // The default's text reads back to the default.
    EXPECT_EQ(set_model_option(options, spec.name, model_option_default_text(spec)), std::nullopt);
    EXPECT_TRUE(same_options(options, ModelOptions{}));
    auto refused = [&](const std::string& value) {
      ModelOptions changed;
      const auto problem = set_model_option(changed, spec.name, value);
      EXPECT_TRUE(problem.has_value()) << value;
      if (problem) {
        EXPECT_NE(problem->find(std::string(spec.name)), std::string::npos) << *problem;
        EXPECT_NE(problem->find(model_option_accepts(spec)), std::string::npos) << *problem;
      }
      EXPECT_TRUE(same_options(changed, ModelOptions{})) << value;  // unchanged
    };
    refused("");
    refused("x");
    refused(model_option_default_text(spec) + " ");
    if (spec.kind == ModelOptionKind::choice) {
      for (const std::string_view word : spec.choices) {
        ModelOptions set;
        EXPECT_EQ(set_model_option(set, spec.name, word), std::nullopt);
        EXPECT_EQ(model_option_text(spec, set), word);
      }
      refused(std::string(spec.choices[0]) + "x");
      continue;
    }
    ModelOptions at_max;
    EXPECT_EQ(set_model_option(at_max, spec.name, text_of(spec.maximum)), std::nullopt);
    EXPECT_EQ(spec.get(at_max), spec.maximum);
    refused(text_of(spec.maximum + (spec.kind == ModelOptionKind::count ? 1 : 1e-9)));
    if (spec.exclusive_minimum) {
      refused(text_of(spec.minimum));
      ModelOptions above;
      EXPECT_EQ(set_model_option(above, spec.name, "1e-300"), std::nullopt);
    } else {
      ModelOptions at_min;
      EXPECT_EQ(set_model_option(at_min, spec.name, text_of(spec.minimum)), std::nullopt);
      EXPECT_EQ(spec.get(at_min), spec.minimum);
    }
    refused("-1");
    refused("nan");
    refused("inf");
    if (spec.kind == ModelOptionKind::count) refused("1.5");
  }
  ModelOptions options;
  EXPECT_NE(set_model_option(options, "colour", "red"), std::nullopt);
  EXPECT_NE(set_model_option(options, "radius_factor", "2"), std::nullopt);
}

TEST(ModelOptions, ValuesReadBackToTheSameOptions) {
  std::mt19937 random(11);
  for (int run = 0; run < 200; ++run) {
    ModelOptions options;
    for (const ModelOptionSpec& spec : model_option_table()) {
      if (spec.kind == ModelOptionKind::choice) {
        spec.set(options, double(random() % 2));
      } else if (spec.kind == ModelOptionKind::count) {
        spec.set(options, double(random() % 100000));
      } else {
        std::uniform_real_distribution<double> value(spec.minimum, spec.maximum);
        double v = value(random);
        if (v == spec.minimum && spec.exclusive_minimum) v = spec.maximum;
        spec.set(options, v);
      }
    }
    ModelOptions read;
    for (const auto& [name, value] : model_option_values(options)) {
      ASSERT_EQ(set_model_option(read, name, value), std::nullopt) << name << "=" << value;
    }
    for (const ModelOptionSpec& spec : model_option_table()) {
      EXPECT_EQ(spec.get(read), spec.get(options)) << spec.name;
    }
  }
}

TEST(ModelOptions, InnerAndOuterNotBothZero) {
  ModelOptions options;
  EXPECT_EQ(check_model_options(options), std::nullopt);
  options.control_points.inner_count = 0;
  EXPECT_EQ(check_model_options(options), std::nullopt);
  options.control_points.outer_count = 0;
  EXPECT_NE(check_model_options(options), std::nullopt);
  options.control_points.inner_count = 1;
  EXPECT_EQ(check_model_options(options), std::nullopt);
}

TEST(ModelOptions, HelpHasALinePerOptionWithItsDefault) {
  const std::string help = model_options_help();
  std::size_t lines = 0;
  for (char c : help) lines += c == '\n';
  EXPECT_EQ(lines, model_option_table().size());
  for (const ModelOptionSpec& spec : model_option_table()) {
    const std::string head = "  --" + std::string(spec.name) + " " + std::string(spec.value_name);
    const std::size_t at = help.find(head);
    ASSERT_NE(at, std::string::npos) << help;
    const std::string line = help.substr(at, help.find('\n', at) - at);
    EXPECT_EQ(line.substr(29, spec.help.size() + 1), std::string(" ").append(spec.help)) << line;
    EXPECT_NE(line.find("(default " + model_option_default_text(spec) + ")"), std::string::npos)
        << line;
  }
  EXPECT_NE(help.find("(default 64)"), std::string::npos) << help;  // 64 inner, 64 outer
}

TEST(ModelOptions, TheOpenApiUploadParametersAreTheTable) {
  const json document = json::parse(source_file("protocol/schema/openapi.json"));
  const json& parameters = document.at("components").at("parameters");
  std::size_t found = 0;
  for (const auto& [key, parameter] : parameters.items()) {
    const ModelOptionSpec* spec = find_model_option(parameter.at("name").get<std::string>());
    if (!spec || parameter.at("in") != "query") continue;
    ++found;
    SCOPED_TRACE(std::string(spec->name));
    const json& schema = parameter.at("schema");
    switch (spec->kind) {
      case ModelOptionKind::count:
        EXPECT_EQ(schema.at("type"), "integer");
        EXPECT_EQ(schema.at("minimum").get<double>(), spec->minimum);
        EXPECT_EQ(schema.at("maximum").get<double>(), spec->maximum);
        EXPECT_EQ(schema.at("default").get<double>(), spec->get(ModelOptions{}));
        break;
      case ModelOptionKind::number:
        EXPECT_EQ(schema.at("type"), "number");
        EXPECT_EQ(schema.at(spec->exclusive_minimum ? "exclusiveMinimum" : "minimum").get<double>(),
                  spec->minimum);
        EXPECT_FALSE(schema.contains(spec->exclusive_minimum ? "minimum" : "exclusiveMinimum"));
        EXPECT_EQ(schema.at("maximum").get<double>(), spec->maximum);
        EXPECT_EQ(schema.at("default").get<double>(), spec->get(ModelOptions{}));
        break;
      case ModelOptionKind::choice:
        EXPECT_EQ(schema.at("enum"), json::array({spec->choices[0], spec->choices[1]}));
        EXPECT_EQ(schema.at("default"), model_option_default_text(*spec));
        break;
    }
  }
  EXPECT_EQ(found, model_option_table().size());
}

TEST(ModelOptions, ProtocolStatesEveryRange) {
  // PROTOCOL.md section 3, uploads: "`radius-factor` (0 < F <= 10)", "`inside`
  // (`robust|paper`)", and the counts' "0..10^7".
  std::string text = source_file("protocol/PROTOCOL.md");
  for (char& c : text) c = c == '\n' ? ' ' : c;
  for (const ModelOptionSpec& spec : model_option_table()) {
    SCOPED_TRACE(std::string(spec.name));
    const std::string name = std::string("`").append(spec.name).append("`");
    std::string stated;
    switch (spec.kind) {
      case ModelOptionKind::count:
        stated = "0..10^7";
        EXPECT_EQ(spec.minimum, 0);
        EXPECT_EQ(spec.maximum, 1e7);
        break;
      case ModelOptionKind::number:
        stated = name + " (" + text_of(spec.minimum) + (spec.exclusive_minimum ? " < " : " <= ") +
                 "F <= " + text_of(spec.maximum) + ")";
        break;
      case ModelOptionKind::choice:
        stated =
            name + " (`" + std::string(spec.choices[0]) + "|" + std::string(spec.choices[1]) + "`)";
        break;
    }
    EXPECT_NE(text.find(stated), std::string::npos) << stated;
    EXPECT_NE(text.find(name), std::string::npos);
  }
}

}  // namespace
}  // namespace deformd::protocol
