#include "server/serve_command.hpp"

#include <cstdio>
#include <exception>
#include <vector>

#include "server/options.hpp"
#include "server/server.hpp"

namespace deformd::server {

int run_serve(std::span<const std::string_view> args) {
  ServerOptions options;
  try {
    options = parse_serve_options(std::vector<std::string>(args.begin(), args.end()));
  } catch (const std::exception& e) {
    std::fprintf(stderr, "deformd serve: %s\n(see 'deformd help serve')\n", e.what());
    return 2;
  }
  try {
    Server server(std::move(options));
    server.start();
    return server.run();
  } catch (const std::exception& e) {
    std::fprintf(stderr, "deformd serve: %s\n", e.what());
    return 1;
  }
}

}  // namespace deformd::server
