#pragma once
// `deformd serve`: the HTTP + WebSocket server (protocol/PROTOCOL.md), as an entry of the
// deformd binary's subcommand table (app/main.cpp).

#include <span>
#include <string_view>

#include "server/options.hpp"  // serve_usage(): the help of `deformd help serve`

namespace deformd::server {

/// Runs `deformd serve` with the arguments after "serve" (see serve_usage()) until SIGINT or
/// SIGTERM. Returns the exit status: 0 after a clean stop, 1 when the server cannot start
/// (bad mesh file, address in use), 2 for a bad command line. Throws nothing.
int run_serve(std::span<const std::string_view> args);

}  // namespace deformd::server
