// `deformd serve`'s flags: the help shows the defaults the code uses, and every flag it lists
// parses (so help and parser cannot drift apart).

#include <gtest/gtest.h>

#include <algorithm>
#include <cmath>
#include <fstream>
#include <regex>
#include <set>
#include <sstream>
#include <string>
#include <vector>

#include <nlohmann/json.hpp>

#include "protocol/model_options.hpp"
#include "server/options.hpp"

namespace deformd::server {
namespace {

TEST(ServeOptions, HelpListsEveryFlagWithTheDefaultsTheCodeUses) {
  const std::string usage = serve_usage();
  const ServerOptions d;
  // The model options' lines come from their table, with the defaults of ModelOptions{}.
  for (const protocol::ModelOptionSpec& option : protocol::model_option_table()) {
    const std::string line = "--" + std::string(option.name) + " " + std::string(option.value_name);
    const std::size_t at = usage.find(line);
    ASSERT_NE(at, std::string::npos) << line << "\n" << usage;
    const std::string rest = usage.substr(at, usage.find('\n', at) - at);
    EXPECT_NE(rest.find("(default " + protocol::model_option_default_text(option) + ")"),
              std::string::npos)
        << rest;
  }
  EXPECT_NE(usage.find("--inner N                 inner (Voronoi) control points wanted"),
            std::string::npos)
      << usage;
  EXPECT_NE(usage.find("(default 64)"), std::string::npos);
  EXPECT_NE(usage.find("(default 1.5)"), std::string::npos);
  // The numeric flags' lines come from their table, with the defaults of ServerOptions{}.
  for (const ServerOptionSpec& option : server_option_table()) {
    SCOPED_TRACE(option.flag);
    const std::string line = "  " + std::string(option.flag) + " " + std::string(option.value_name);
    const std::size_t at = usage.find(line + " ");
    ASSERT_NE(at, std::string::npos) << usage;
    const std::size_t end = usage.find(")\n", at);
    ASSERT_NE(end, std::string::npos);
    // Every default of the table is a whole number.
    const double value = option.get(d);
    ASSERT_EQ(value, std::floor(value));
    const std::string text = std::to_string(static_cast<std::uint64_t>(value));
    const std::string shown = usage.substr(at, end + 1 - at);
    EXPECT_TRUE(shown.ends_with(" (" + text + ")") || shown.ends_with(": " + text + ")")) << shown;
  }
  for (const std::string shown : {"(1048576)", "(67108864)", "(2000000)", "(32)", "(1024)", "(64)",
                                  "(300)", "(16777216)", "first byte (10)", "stuck (10)"}) {
    EXPECT_NE(usage.find(shown), std::string::npos) << shown << "\n" << usage;
  }
  EXPECT_EQ(d.model.control_points.inner_count, 64u);
  EXPECT_EQ(d.model.control_points.outer_count, 64u);
  EXPECT_NE(usage.find("here: " + std::to_string(d.max_memory_bytes) + ")"), std::string::npos);

  // Every flag in the help is accepted by the parser with a value of its kind.
  const std::regex flag(R"(--[a-z-]+)");
  std::set<std::string> flags;
  for (auto it = std::sregex_iterator(usage.begin(), usage.end(), flag);
       it != std::sregex_iterator(); ++it) {
    flags.insert(it->str());
  }
  EXPECT_GE(flags.size(), 24u);
  for (const std::string& name : flags) {
    SCOPED_TRACE(name);
    std::string value = "4";
    if (name == "--host") value = "127.0.0.1";
    if (name == "--mesh" || name == "--web-root") value = "x";
    if (name == "--inside") value = "paper";
    if (name == "--falloff") value = "paper";
    if (name == "--max-message-bytes" || name == "--max-upload-bytes" ||
        name == "--max-send-queue-bytes" || name == "--max-memory") {
      value = "67108864";
    }
    if (name == "--allow-origin") value = "https://editor.example:8443";
    if (name == "--token-file" || name == "--allow-host") value = "x";
    std::vector<std::string> args{name, value};
    if (name == "--insecure-no-auth" || name == "--ephemeral") args = {name};
    if (name == "--tls-cert" || name == "--tls-key") {
      args = {"--tls-cert", "cert.pem", "--tls-key", "key.pem"};
    }
    EXPECT_NO_THROW(parse_serve_options(args));
  }
  EXPECT_THROW(parse_serve_options({"--tls-cert", "cert.pem"}), std::invalid_argument);
  EXPECT_THROW(parse_serve_options({"--allow-origin", "null"}), std::invalid_argument);
  EXPECT_THROW(parse_serve_options({"--allow-origin", "https://a.example/path"}),
               std::invalid_argument);
  EXPECT_THROW(parse_serve_options({"--allow-host", "a.example:80"}), std::invalid_argument);
  EXPECT_EQ(parse_serve_options({"--allow-origin", "HTTPS://A.example/"}).allowed_origins,
            std::vector<std::string>{"https://a.example"});
  EXPECT_THROW(parse_serve_options({"--radius-factor", "11"}), std::invalid_argument);
  EXPECT_THROW(parse_serve_options({"--max-memory", "12"}), std::invalid_argument);
  EXPECT_THROW(parse_serve_options({"--command-time-budget", "0"}), std::invalid_argument);
  EXPECT_EQ(parse_serve_options({"--max-memory", "1073741824"}).max_memory_bytes,
            std::size_t{1} << 30);
}

TEST(ServeOptions, TableFlagsParseTheirBoundsAndRefuseBeyond) {
  for (const ServerOptionSpec& option : server_option_table()) {
    SCOPED_TRACE(option.flag);
    ASSERT_EQ(find_server_option(option.flag), &option);
    std::ostringstream low, high;
    low.precision(17);
    low << option.minimum;
    ServerOptions at_min = parse_serve_options({std::string(option.flag) + "=" + low.str()});
    EXPECT_EQ(option.get(at_min), option.minimum);
    EXPECT_THROW(parse_serve_options({std::string(option.flag), "x"}), std::invalid_argument);
    EXPECT_THROW(parse_serve_options({std::string(option.flag), ""}), std::invalid_argument);
    EXPECT_THROW(parse_serve_options({std::string(option.flag)}), std::invalid_argument);
    if (option.minimum > 0) {
      const std::string below = option.kind == ServerOptionKind::count
                                    ? std::to_string(static_cast<std::uint64_t>(option.minimum) - 1)
                                    : std::to_string(option.minimum / 2);
      EXPECT_THROW(parse_serve_options({std::string(option.flag), below}), std::invalid_argument);
    }
    if (std::isfinite(option.maximum)) {
      high.precision(17);
      high << option.maximum;
      EXPECT_EQ(option.get(parse_serve_options({std::string(option.flag), high.str()})),
                option.maximum);
      const std::string above = option.kind == ServerOptionKind::count
                                    ? std::to_string(static_cast<std::uint64_t>(option.maximum) + 1)
                                    : std::to_string(option.maximum * 2);
      EXPECT_THROW(parse_serve_options({std::string(option.flag), above}), std::invalid_argument);
    }
    if (option.kind == ServerOptionKind::count) {
      EXPECT_THROW(parse_serve_options({std::string(option.flag), "1.5"}), std::invalid_argument);
      EXPECT_THROW(parse_serve_options({std::string(option.flag), "-1"}), std::invalid_argument);
    } else {
      EXPECT_THROW(parse_serve_options({std::string(option.flag), "nan"}), std::invalid_argument);
      EXPECT_THROW(parse_serve_options({std::string(option.flag), "inf"}), std::invalid_argument);
    }
  }
}

TEST(ServeOptions, HelloLimitsAreTheTableFlagsTheSchemaAndProtocolName) {
  ServerOptions o;
  o.max_meshes = 7;
  o.max_lag_ms = 12.5;
  const nlohmann::json limits = hello_limits(o);
  EXPECT_EQ(limits["max_meshes"], 7);
  EXPECT_EQ(limits["max_lag_ms"], 12.5);
  std::ifstream schema_file(std::string(DEFORMD_SOURCE_DIR) +
                            "/protocol/schema/common.schema.json");
  const nlohmann::json schema = nlohmann::json::parse(schema_file);
  const nlohmann::json& properties = schema["$defs"]["limits"]["properties"];
  std::ifstream doc_file(std::string(DEFORMD_SOURCE_DIR) + "/protocol/PROTOCOL.md");
  std::stringstream doc;
  doc << doc_file.rdbuf();
  std::size_t announced = 0;
  for (const ServerOptionSpec& option : server_option_table()) {
    if (option.hello_limit.empty()) continue;
    SCOPED_TRACE(option.flag);
    ++announced;
    // The name is the flag's without "--" and with '_' for '-'.
    std::string name(option.flag.substr(2));
    std::replace(name.begin(), name.end(), '-', '_');
    EXPECT_EQ(option.hello_limit, name);
    ASSERT_TRUE(limits.contains(name));
    EXPECT_EQ(limits[name].get<double>(), option.get(o));
    EXPECT_EQ(limits[name].is_number_unsigned(), option.kind == ServerOptionKind::count);
    ASSERT_TRUE(properties.contains(name));
    EXPECT_EQ(properties[name]["type"],
              option.kind == ServerOptionKind::count ? "integer" : "number");
    EXPECT_NE(doc.str().find("\"" + name + "\":"), std::string::npos) << "PROTOCOL.md 1.1";
  }
  EXPECT_EQ(limits.size(), announced);
  EXPECT_EQ(properties.size(), announced);
}

/// The numbers PROTOCOL.md gives as defaults: its limits table (section 4: "| `--flag` | N")
/// and "`--flag` ... (N)" in its prose, by flag.
std::vector<std::pair<std::string, std::string>> documented_defaults() {
  std::ifstream in(std::string(DEFORMD_SOURCE_DIR) + "/protocol/PROTOCOL.md");
  std::stringstream text;
  text << in.rdbuf();
  const std::string doc = text.str();
  std::vector<std::pair<std::string, std::string>> out;
  const std::regex row(R"(\| `(--[a-z-]+)` \| (\d+))");
  const std::regex prose(R"(`(--[a-z-]+)`[^(|`]{0,40}\((\d+)\))");
  for (const std::regex* pattern : {&row, &prose}) {
    for (auto it = std::sregex_iterator(doc.begin(), doc.end(), *pattern);
         it != std::sregex_iterator(); ++it) {
      out.emplace_back((*it)[1].str(), (*it)[2].str());
    }
  }
  return out;
}

TEST(ServeOptions, ProtocolDocumentShowsTheDefaultsTheHelpShows) {
  const std::string usage = serve_usage();
  const auto defaults = documented_defaults();
  EXPECT_GE(defaults.size(), 12u);
  for (const auto& [flag, value] : defaults) {
    SCOPED_TRACE(flag + " = " + value);
    // The help line (or the one after it) that names the flag shows "(VALUE".
    const std::size_t at = usage.find("  " + flag + " ");
    ASSERT_NE(at, std::string::npos) << "not in the help";
    const std::size_t next = usage.find('\n', usage.find('\n', at) + 1);
    const std::string lines = usage.substr(at, next - at);
    EXPECT_TRUE(lines.find("(" + value) != std::string::npos ||
                lines.find(" " + value + ",") != std::string::npos)
        << lines;
  }
}

}  // namespace
}  // namespace deformd::server
