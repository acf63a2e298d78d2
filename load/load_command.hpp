#pragma once
// `deformd load`: the headless load tool, as an entry of the deformd binary's subcommand table
// (app/main.cpp).

#include <cstdio>
#include <span>
#include <string>
#include <string_view>

#include "load/load_options.hpp"  // load_usage(): the help of `deformd help load`
#include "load/report.hpp"

namespace deformd::load {

/// Runs the load test `options` describe against a running server: uploads (--upload) and
/// waits until each mesh is ready, connects every client and watcher and waits until each has
/// its mesh, sends for the duration, waits at most drain_timeout_seconds for the outstanding
/// replies and frames (and for every client to reach the server's revision), then compares each
/// client's positions and revision with the server's export. Progress goes to `progress`.
/// Throws std::runtime_error when the run cannot happen (the server unreachable, an upload
/// refused, a mesh that does not exist or failed, a mesh that does not become ready in time);
/// what goes wrong during it is counted in the report's errors.
LoadReport run_load_test(const LoadOptions& options, std::FILE* progress);

/// `deformd load ARGS...`: prints the report (text, or JSON with --json) to stdout. Returns 0
/// when there were no errors and every client was consistent, else 1. Throws app::UsageError
/// for a bad command line (exit code 2) and std::runtime_error as run_load_test (exit code 1).
int run_load(std::span<const std::string_view> args);

}  // namespace deformd::load
