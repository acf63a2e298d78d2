#include "app/cli_model.hpp"

#include <chrono>
#include <utility>

#include "app/subcommand.hpp"
#include "protocol/model_options.hpp"

namespace deformd::app {

std::vector<std::string_view> model_option_flags() {
  static const std::vector<std::string> dashed = [] {
    std::vector<std::string> names;
    for (const protocol::ModelOptionSpec& option : protocol::model_option_table()) {
      names.push_back("--" + std::string(option.name));
    }
    return names;
  }();
  return {dashed.begin(), dashed.end()};
}

ModelOptions model_options_from(const Arguments& args) {
  ModelOptions options;
  for (const auto& [flag, value] : args.values) {
    const std::string_view name = std::string_view(flag).substr(2);
    if (!protocol::find_model_option(name)) continue;  // not a model option
    if (auto error = protocol::set_model_option(options, name, value)) {
      throw UsageError("--" + *error);
    }
  }
  if (auto error = protocol::check_model_options(options)) {
    throw UsageError("bad options: " + *error);
  }
  return options;
}

LoadedModel load_model(const std::string& path, const ModelOptions& options) {
  LoadedModel loaded;
  const auto start = std::chrono::steady_clock::now();
  Mesh mesh = read_mesh(path, MeshLimits{}, &loaded.read_report);
  loaded.load_ms =
      std::chrono::duration<double, std::milli>(std::chrono::steady_clock::now() - start).count();
  loaded.model = precompute_model(std::move(mesh), options);
  return loaded;
}

}  // namespace deformd::app
