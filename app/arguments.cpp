#include "app/arguments.hpp"

#include <algorithm>
#include <string>

#include "app/subcommand.hpp"

namespace deformd::app {

bool Arguments::has(std::string_view flag) const {
  return std::find(flags.begin(), flags.end(), flag) != flags.end();
}

std::optional<std::string_view> Arguments::value(std::string_view option) const {
  for (auto it = values.rbegin(); it != values.rend(); ++it) {
    if (it->first == option) return it->second;
  }
  return std::nullopt;
}

Arguments parse_arguments(std::span<const std::string_view> args, const ArgumentSpec& spec) {
  const auto known = [](const std::vector<std::string_view>& names, std::string_view name) {
    return std::find(names.begin(), names.end(), name) != names.end();
  };
  Arguments parsed;
  bool options_ended = false;
  for (std::size_t i = 0; i < args.size(); ++i) {
    const std::string_view arg = args[i];
    if (options_ended || arg.size() < 2 || arg[0] != '-') {
      parsed.positional.push_back(arg);
      continue;
    }
    if (arg == "--") {
      options_ended = true;
      continue;
    }
    const std::size_t equals = arg.find('=');
    const std::string_view name = arg.substr(0, equals);
    if (known(spec.flags, name)) {
      if (equals != std::string_view::npos) {
        throw UsageError("option " + std::string(name) + " takes no value");
      }
      parsed.flags.push_back(name);
    } else if (known(spec.valued, name)) {
      if (equals != std::string_view::npos) {
        parsed.values.emplace_back(name, arg.substr(equals + 1));
      } else if (i + 1 < args.size()) {
        parsed.values.emplace_back(name, args[++i]);
      } else {
        throw UsageError("option " + std::string(name) + " needs a value");
      }
    } else {
      throw UsageError("unknown option " + std::string(name));
    }
  }
  return parsed;
}

}  // namespace deformd::app
