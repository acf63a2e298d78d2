// deformd: the offline tool (and, later, the server). Subcommands are one table entry each.

#include <cstdio>
#include <exception>
#include <span>
#include <string>
#include <string_view>
#include <vector>

#include "app/subcommand.hpp"
#include "load/load_command.hpp"
#include "server/serve_command.hpp"

namespace deformd::app {
namespace {

constexpr Subcommand subcommands[] = {
    {"info", "load a mesh, place control points, compute weights; print counts and timings",
     info_usage, run_info},
    {"apply", "apply a file of JSON edit commands to a mesh and write the result", apply_usage,
     run_apply},
    {"serve", "serve meshes over HTTP and WebSocket to the browser editor and other clients",
     server::serve_usage, server::run_serve},
    {"load", "headless WebSocket clients editing a served mesh: latency, throughput, consistency",
     load::load_usage, load::run_load},
};

const Subcommand* find_subcommand(std::string_view name) {
  for (const Subcommand& subcommand : subcommands) {
    if (subcommand.name == name) return &subcommand;
  }
  return nullptr;
}

void print_help(std::FILE* out) {
  std::fprintf(out,
               "deformd %s: mesh deformation by control points (PB-FFD) and twists\n\n"
               "usage: deformd COMMAND [ARGS...]\n\ncommands:\n",
               DEFORMD_VERSION);
  for (const Subcommand& subcommand : subcommands) {
    std::fprintf(out, "  %-8s %.*s\n", std::string(subcommand.name).c_str(),
                 static_cast<int>(subcommand.summary.size()), subcommand.summary.data());
  }
  std::fprintf(out, "  %-8s %s\n\n", "help", "show a command's options: deformd help COMMAND");
  std::fprintf(out,
               "Options: --help, --version. Exit codes: 0 success, 1 failure, 2 usage "
               "error.\n");
}

int unknown_command(std::string_view name) {
  std::fprintf(stderr, "deformd: unknown command '%s' (see 'deformd --help')\n",
               std::string(name).c_str());
  return 2;
}

int run(std::span<const std::string_view> args) {
  if (args.empty()) {
    print_help(stderr);
    return 2;
  }
  const std::string_view first = args[0];
  if (first == "--help" || first == "-h" || (first == "help" && args.size() == 1)) {
    print_help(stdout);
    return 0;
  }
  if (first == "--version") {
    std::printf("deformd %s\n", DEFORMD_VERSION);
    return 0;
  }
  if (first == "help") {
    const Subcommand* subcommand = find_subcommand(args[1]);
    if (subcommand == nullptr) return unknown_command(args[1]);
    std::fputs(subcommand->usage().c_str(), stdout);
    return 0;
  }
  const Subcommand* subcommand = find_subcommand(first);
  if (subcommand == nullptr) return unknown_command(first);
  const auto rest = args.subspan(1);
  for (const std::string_view arg : rest) {
    if (arg == "--help" || arg == "-h") {
      std::fputs(subcommand->usage().c_str(), stdout);
      return 0;
    }
  }
  const std::string name(subcommand->name);
  try {
    return subcommand->run(rest);
  } catch (const UsageError& error) {
    std::fprintf(stderr, "deformd %s: %s\n(see 'deformd help %s')\n", name.c_str(), error.what(),
                 name.c_str());
    return 2;
  } catch (const std::exception& error) {
    std::fprintf(stderr, "deformd %s: %s\n", name.c_str(), error.what());
    return 1;
  }
}

}  // namespace
}  // namespace deformd::app

int main(int argc, char** argv) {
  const std::vector<std::string_view> args(argv + 1, argv + argc);
  return deformd::app::run(args);
}
