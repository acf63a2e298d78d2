// deformd apply MESH --commands FILE --out OUT: replay a file of edit commands headless.

#include <cerrno>
#include <cstdio>
#include <cstring>
#include <fstream>
#include <iostream>
#include <limits>
#include <string>
#include <vector>

#include "app/arguments.hpp"
#include "app/cli_model.hpp"
#include "protocol/model_options.hpp"
#include "app/subcommand.hpp"
#include "core/editor.hpp"
#include "core/mesh_io.hpp"
#include "protocol/command_json.hpp"
#include "protocol/log_record.hpp"

namespace deformd::app {
namespace {

/// Parse errors reported before giving up on a commands file.
constexpr std::size_t max_reported_errors = 20;

struct CommandLine {
  std::size_t line = 0;  ///< 1-based line number in the file
  Command command;
  /// A log record without "kept_region" makes its twist find its region anew (log_record.hpp).
  KeptRegions kept_regions = KeptRegions::taken;
};

bool blank(std::string_view text) {
  return text.find_first_not_of(" \t\r\n") == std::string_view::npos;
}

/// Reads and parses every line of `path` ("-": standard input). Returns false after reporting
/// the bad lines as "FILE:LINE: CODE: message".
bool read_commands(const std::string& path, std::vector<CommandLine>& commands) {
  std::ifstream file;
  if (path != "-") {
    file.open(path, std::ios::binary);
    if (!file) {
      throw std::runtime_error("cannot read the commands file " + path + ": " +
                               std::strerror(errno));
    }
  }
  std::istream& in = path == "-" ? std::cin : file;
  std::size_t errors = 0;
  std::string text;
  std::uint64_t revision = 0;  // of the last log record read
  auto report = [&](std::size_t line, const std::string& code, const std::string& message) {
    if (++errors <= max_reported_errors) {
      std::fprintf(stderr, "%s:%zu: %s: %s\n", path.c_str(), line, code.c_str(), message.c_str());
    }
  };
  for (std::size_t line = 1; std::getline(in, text); ++line) {
    if (blank(text)) continue;
    if (!text.empty() && text.back() == '\r') text.pop_back();
    // A line of a command log (GET /api/meshes/{id}/history): its checksum and revision are
    // checked, so that a damaged or incomplete log is never replayed silently.
    if (protocol::looks_like_log_record(text)) {
      auto record = protocol::decode_log_record(text);
      if (!record.ok()) {
        report(line, record.error().code, record.error().message);
      } else if (record.value().revision != revision + 1) {
        report(line, "bad_argument",
               "revision " + std::to_string(record.value().revision) + " follows revision " +
                   std::to_string(revision) + " (a record is missing or repeated)");
        revision = record.value().revision;
      } else {
        revision = record.value().revision;
        commands.push_back(
            CommandLine{line, std::move(record.value().command),
                        record.value().kept_region ? KeptRegions::taken : KeptRegions::ignored});
      }
      continue;
    }
    auto parsed = protocol::parse_command(text);
    if (parsed.ok()) {
      commands.push_back(CommandLine{line, std::move(parsed.value().command)});
      continue;
    }
    report(line, parsed.error().code, parsed.error().message);
  }
  if (in.bad()) throw std::runtime_error("reading the commands file " + path + " failed");
  if (errors > max_reported_errors) {
    std::fprintf(stderr, "%s: %zu more bad lines\n", path.c_str(), errors - max_reported_errors);
  }
  return errors == 0;
}

}  // namespace

std::string apply_usage() {
  return "usage: deformd apply MESH --commands FILE --out OUT [options]\n"
         "\n"
         "Applies the edit commands in FILE (one JSON command a line, as on the WebSocket; blank\n"
         "lines skipped; '-' reads standard input) to MESH and writes the deformed mesh to OUT\n"
         "(obj, off or ply by its extension; vertex order and count as in MESH). FILE may be a\n"
         "server's command log (GET /api/meshes/{id}/history): each record's CRC-32C and\n"
         "revision are checked. A bad line is reported as FILE:LINE: CODE: message and nothing\n"
         "is written. Undo reaches back through the whole file (no history bound).\n"
         "\n"
         "  --commands FILE             the commands\n"
         "  --out OUT                   the output mesh\n" +
         protocol::model_options_help();
}

int run_apply(std::span<const std::string_view> args) {
  std::vector<std::string_view> valued = model_option_flags();
  valued.insert(valued.end(), {"--commands", "--out"});
  const Arguments parsed = parse_arguments(args, ArgumentSpec{{}, valued});
  if (parsed.positional.size() != 1) throw UsageError("expected one MESH file");
  const auto commands_path = parsed.value("--commands");
  const auto out_path = parsed.value("--out");
  if (!commands_path) throw UsageError("--commands FILE is required");
  if (!out_path) throw UsageError("--out OUT is required");
  const auto out_format = mesh_format_from_path(*out_path);
  if (!out_format || *out_format == MeshFormat::stl) {
    throw UsageError("--out " + std::string(*out_path) +
                     ": the extension must be .obj, .off or .ply");
  }
  const ModelOptions options = model_options_from(parsed);
  const std::string commands_file(*commands_path);

  std::vector<CommandLine> commands;
  if (!read_commands(commands_file, commands)) return 1;

  // No history bound: an undo the server applied must apply here too, however far back.
  EditorOptions history;
  history.max_history_entries = std::numeric_limits<std::size_t>::max();
  history.max_history_bytes = std::numeric_limits<std::size_t>::max();
  MeshEditor editor(load_model(std::string(parsed.positional[0]), options).model, history);
  for (const CommandLine& line : commands) {
    try {
      editor.apply(line.command, std::nullopt, line.kept_regions);
    } catch (const CommandError& error) {
      std::fprintf(stderr, "%s:%zu: %s: %s\n", commands_file.c_str(), line.line,
                   error.code().c_str(), error.what());
      return 1;
    }
  }

  Mesh deformed;
  deformed.positions = editor.positions();
  deformed.triangles = editor.rest_mesh().triangles;
  compute_vertex_normals(deformed);
  write_mesh(deformed, std::string(*out_path));
  std::printf("%s: %zu vertices, %zu commands applied (revision %llu)\n",
              std::string(*out_path).c_str(), deformed.vertex_count(), commands.size(),
              static_cast<unsigned long long>(editor.revision()));
  return 0;
}

}  // namespace deformd::app
