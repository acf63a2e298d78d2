#include "app/cli_model.hpp"

#include <chrono>
#include <utility>

#include "app/model_options.hpp"
#include "app/subcommand.hpp"

namespace deformd::app {

std::vector<std::string_view> model_option_flags() {
  static const std::vector<std::string> dashed = [] {
    std::vector<std::string> names;
    for (const ModelOptionInfo& option : model_option_table()) {
      names.push_back("--" + std::string(option.name));
    }
    return names;
  }();
  return {dashed.begin(), dashed.end()};
}

ModelOptions model_options_from(const Arguments& args) {
  ModelOptions options;
  for (const auto& [flag, value] : args.values) {
    for (const ModelOptionInfo& option : model_option_table()) {
      if (flag.substr(2) != option.name) continue;
      if (auto error = set_model_option(options, option.name, value)) throw UsageError(*error);
    }
  }
  if (auto error = check_model_options(options)) throw UsageError(*error);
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
