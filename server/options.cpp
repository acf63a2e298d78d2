#include "server/options.hpp"

#include <charconv>
#include <cmath>
#include <cstdio>
#include <cstdlib>
#include <limits>
#include <stdexcept>
#include <type_traits>

#include "protocol/messages.hpp"
#include "protocol/number_text.hpp"
#include "server/access.hpp"
#include "server/http_text.hpp"

namespace deformd::server {
namespace {

using nlohmann::json;
using Kind = ServerOptionKind;

/// get and set of one field of ServerOptions, for the table.
template <auto Field>
double get_field(const ServerOptions& o) {
  return static_cast<double>(o.*Field);
}
template <auto Field>
void set_field(ServerOptions& o, double value) {
  using T = std::remove_reference_t<decltype(o.*Field)>;
  o.*Field = static_cast<T>(value);
}
#define DEFORMD_FIELD(name) &get_field<&ServerOptions::name>, &set_field<&ServerOptions::name>

constexpr double big = double(std::uint64_t{1} << 40);
constexpr double unbounded = std::numeric_limits<double>::infinity();

const ServerOptionSpec table[] = {
    {"--io-threads", "N", "threads running sockets", Kind::count, 1, 64, false, "",
     DEFORMD_FIELD(io_threads)},
    {"--compute-threads", "N", "threads applying commands to ready meshes", Kind::count, 1, 64,
     false, "", DEFORMD_FIELD(compute_threads)},
    {"--max-precomputes", "N", "precomputes at once, on threads of their own; more wait",
     Kind::count, 1, 64, false, "", DEFORMD_FIELD(max_precomputes)},
    {"--precompute-nice", "N", "nice value (0-19) of the precompute and upload threads",
     Kind::count, 0, 19, false, "", DEFORMD_FIELD(precompute_nice)},
    {"--precompute-threads", "N", "threads one precompute may use", Kind::count, 1, 256, false, "",
     DEFORMD_FIELD(precompute_threads)},
    {"--max-inflight-commands", "N", "per WebSocket connection, then busy", Kind::count, 1, 100'000,
     false, "max_inflight_commands", DEFORMD_FIELD(max_inflight_commands)},
    {"--max-lag-ms", "MS", "older queued frames of a connection are replaced by its\nnewest state",
     Kind::number, 1, unbounded, false, "max_lag_ms", DEFORMD_FIELD(max_lag_ms)},
    {"--max-socket-unsent-bytes", "N",
     "unsent bytes a WebSocket socket may hold; more wait in its\nqueue (0: the system's default)",
     Kind::count, 0, double(std::uint64_t{1} << 30), false, "",
     DEFORMD_FIELD(max_socket_unsent_bytes)},
    {"--compact-from-vertices", "N",
     "a gesture's steps go to connections that asked as\nCOMPACT frames once one moves N vertices "
     "(0: never)",
     Kind::count, 0, 1e9, false, "", DEFORMD_FIELD(compact_from_vertices)},
    {"--max-message-bytes", "N", "WebSocket text message", Kind::count, 256, big, false,
     "max_message_bytes", DEFORMD_FIELD(max_message_bytes)},
    {"--max-upload-bytes", "N", "HTTP body", Kind::count, 256, big, false, "max_upload_bytes",
     DEFORMD_FIELD(max_upload_bytes)},
    {"--max-vertices", "N", "uploaded mesh", Kind::count, 3, 1e9, false, "max_vertices",
     DEFORMD_FIELD(max_vertices)},
    {"--max-meshes", "N", "meshes held at once", Kind::count, 1, 1e6, false, "max_meshes",
     DEFORMD_FIELD(max_meshes)},
    {"--max-connections", "N", "open TCP connections", Kind::count, 1, 1e6, false,
     "max_connections", DEFORMD_FIELD(max_connections)},
    {"--max-connections-per-address", "N", "from one IP address (0: no limit)", Kind::count, 0, 1e6,
     false, "max_connections_per_address", DEFORMD_FIELD(max_connections_per_address)},
    {"--max-pending-commands", "N", "queued commands per mesh", Kind::count, 1, 1e6, false,
     "max_pending_commands", DEFORMD_FIELD(max_pending_commands)},
    {"--max-send-queue-bytes", "N", "per connection before coalescing", Kind::count, 1024, big,
     false, "max_send_queue_bytes", DEFORMD_FIELD(max_send_queue_bytes)},
    {"--idle-timeout", "SECONDS", "nothing received for this long closes a connection",
     Kind::number, 0.1, unbounded, false, "idle_timeout", DEFORMD_FIELD(idle_timeout_seconds)},
    {"--first-request-timeout", "SECONDS",
     "accept to the first request's header; also any\nrequest's header from its first byte",
     Kind::number, 0.1, unbounded, false, "first_request_timeout",
     DEFORMD_FIELD(first_request_timeout_seconds)},
    {"--max-memory", "BYTES",
     "meshes, weights, history and send queues together; work\nthat would not fit is refused "
     "(default: half the\nphysical memory, here:",
     Kind::count, double(std::uint64_t{1} << 20), double(std::uint64_t{1} << 50), false,
     "max_memory", DEFORMD_FIELD(max_memory_bytes)},
    {"--command-time-budget", "SECONDS",
     "work on a mesh running longer makes /healthz\nreport the server stuck", Kind::number, 0.001,
     unbounded, false, "command_time_budget", DEFORMD_FIELD(command_time_budget_seconds)},
    {"--max-history-entries", "N", "undo entries per mesh, oldest dropped first", Kind::count, 1,
     1e8, true, "", DEFORMD_FIELD(max_history_entries)},
    {"--max-history-bytes", "N", "undo and redo bytes per mesh", Kind::count, 0, big, true, "",
     DEFORMD_FIELD(max_history_bytes)},
    {"--max-history-total-bytes", "N", "history of all meshes together", Kind::count, 0, big, true,
     "", DEFORMD_FIELD(max_history_total_bytes)},
    {"--snapshot-commands", "N", "fold a mesh's log into a snapshot after N records,", Kind::count,
     1, 1e8, true, "", DEFORMD_FIELD(snapshot_commands)},
    {"--snapshot-bytes", "N", "or N bytes of records,", Kind::count, 1, big, true, "",
     DEFORMD_FIELD(snapshot_bytes)},
    {"--snapshot-seconds", "S", "or S seconds spent applying them", Kind::number, 0.001, unbounded,
     true, "", DEFORMD_FIELD(snapshot_seconds)},
    {"--lease-seconds", "S",
     "with --store-url: a mesh's lease not renewed for S\nseconds may be taken by another "
     "instance",
     Kind::number, 0.2, 3600, true, "", DEFORMD_FIELD(lease_seconds)},
};
#undef DEFORMD_FIELD

/// What `spec` accepts, in words, for its error message.
std::string accepts(const ServerOptionSpec& spec) {
  if (spec.kind == Kind::count) {
    return "an integer in [" + protocol::number_text(spec.minimum) + ", " +
           protocol::number_text(spec.maximum) + "]";
  }
  return "a number >= " + protocol::number_text(spec.minimum) +
         (std::isinf(spec.maximum) ? std::string()
                                   : " and <= " + protocol::number_text(spec.maximum));
}

/// Sets `spec`'s field from `text`; throws std::invalid_argument naming the flag and what it
/// accepts.
void set_from_text(const ServerOptionSpec& spec, ServerOptions& o, const std::string& text) {
  std::optional<double> value;
  if (spec.kind == Kind::count) {
    if (const auto count = protocol::read_count(text, static_cast<std::uint64_t>(spec.minimum),
                                                static_cast<std::uint64_t>(spec.maximum))) {
      value = double(*count);
    }
  } else {
    value = protocol::read_number(text, spec.minimum, spec.maximum);
  }
  if (!value) {
    throw std::invalid_argument(std::string(spec.flag) + ": expected " + accepts(spec) +
                                ", got \"" + protocol::shown(text) + "\"");
  }
  spec.set(o, *value);
}

/// One help line (or more, for a help with '\n'): the flag at column 2, the help at `column`
/// (after two spaces when the flag is longer), then "(DEFAULT)".
std::string help_line(const ServerOptionSpec& spec, const ServerOptions& defaults,
                      std::size_t column) {
  std::string line = "  " + std::string(spec.flag) + " " + std::string(spec.value_name);
  line += line.size() + 1 < column ? std::string(column - line.size(), ' ') : "  ";
  for (const char c : spec.help) {
    line += c;
    if (c == '\n') line += std::string(column, ' ');
  }
  const std::string value = protocol::number_text(spec.get(defaults));
  line += spec.help.ends_with(':') ? " " + value + ")\n" : " (" + value + ")\n";
  return line;
}

/// The help lines of the table's options in one section.
std::string table_help(bool durability, const ServerOptions& defaults) {
  std::string out;
  for (const ServerOptionSpec& spec : table) {
    if (spec.durability == durability) out += help_line(spec, defaults, 28);
  }
  return out;
}

bool is_model_option(const std::string& flag) {
  return flag.starts_with("--") && protocol::find_model_option(std::string_view(flag).substr(2));
}

}  // namespace

std::span<const ServerOptionSpec> server_option_table() {
  return table;
}

const ServerOptionSpec* find_server_option(std::string_view flag) {
  for (const ServerOptionSpec& spec : table) {
    if (spec.flag == flag) return &spec;
  }
  return nullptr;
}

json hello_limits(const ServerOptions& options) {
  json limits = json::object();
  for (const ServerOptionSpec& spec : table) {
    if (spec.hello_limit.empty()) continue;
    const double value = spec.get(options);
    if (spec.kind == Kind::count) {
      limits[std::string(spec.hello_limit)] = static_cast<std::uint64_t>(value);
    } else {
      limits[std::string(spec.hello_limit)] = value;
    }
  }
  return limits;
}

std::string serve_usage() {
  // Every default shown is read from ServerOptions and ModelOptions, so help cannot drift.
  const ServerOptions d;
  auto n = [](auto value) { return std::to_string(value); };
  return "usage: deformd serve [options]\n"
         "  --host ADDR               address to bind (default " +
         d.host +
         "; 0.0.0.0 for all)\n"
         "  --port N                  port (default " +
         n(d.port) +
         "; 0 picks a free one)\n"
         "  --mesh FILE               serve this mesh (repeatable; default: the demo bunny and "
         "pillar)\n"
         "  --web-root DIR            static files at / (default: the built web client)\n" +
         protocol::model_options_help(28) + table_help(false, d) +
         "access (PROTOCOL.md 5):\n"
         "  --token-file FILE         tokens, one a line: \"edit TOKEN\" or \"read TOKEN\" (# "
         "starts a\n"
         "                            comment); re-read on SIGHUP. Also DEFORMD_TOKEN (edit) and\n"
         "                            DEFORMD_READ_TOKEN (read). Tokens: " +
         n(min_token_length) + "-" + n(max_token_length) +
         " of A-Z a-z 0-9 - . _ ~ +\n"
         "  --allow-origin ORIGIN     also accept pages from http[s]://HOST[:PORT] (repeatable)\n"
         "  --allow-host NAME         also answer requests for Host NAME (repeatable; * any)\n"
         "  --insecure-no-auth        listen beyond loopback without a token (refused otherwise)\n"
         "  --tls-cert FILE --tls-key FILE  serve HTTPS and WSS only (PEM files)\n"
         "durability (PROTOCOL.md 6):\n"
         "  --data-dir DIR            meshes, command logs, snapshots and weights caches; a reply\n"
         "                            is sent once its command is on stable storage (default " +
         d.data_dir +
         ", created if missing)\n"
         "  --ephemeral               keep nothing on disk (a restart forgets every mesh and "
         "edit)\n"
         "  --store-url URL           the shared store instead of --data-dir: PostgreSQL "
         "(libpq URL,\n"
         "                            e.g. postgresql://USER@HOST:PORT/DB); this instance is "
         "then one\n"
         "                            of a cluster behind a proxy (docs/SCALING.md)\n"
         "  --instance-name NAME      this instance in leases, logs and X-Deformd-Instance\n"
         "                            (default: HOST-PID)\n" +
         table_help(true, d);
}

ServerOptions parse_serve_options(const std::vector<std::string>& args) {
  ServerOptions o;
  for (std::size_t i = 0; i < args.size(); ++i) {
    // "--flag=value" is "--flag value".
    const std::size_t equals = args[i].find('=');
    const bool joined = args[i].rfind("--", 0) == 0 && equals != std::string::npos;
    const std::string flag = joined ? args[i].substr(0, equals) : args[i];
    std::string joined_value = joined ? args[i].substr(equals + 1) : std::string();
    auto value = [&]() -> const std::string& {
      if (joined) return joined_value;
      if (i + 1 >= args.size()) throw std::invalid_argument(flag + ": missing value");
      return args[++i];
    };
    if (flag == "--host") {
      o.host = value();
    } else if (flag == "--port") {
      const std::string& text = value();
      const auto port = protocol::read_count(text, 0, 65535);
      if (!port) {
        throw std::invalid_argument("--port: expected an integer in [0, 65535], got \"" +
                                    protocol::shown(text) + "\"");
      }
      o.port = static_cast<std::uint16_t>(*port);
    } else if (flag == "--mesh") {
      o.mesh_files.push_back(value());
    } else if (flag == "--web-root") {
      o.web_root = value();
    } else if (const ServerOptionSpec* spec = find_server_option(flag)) {
      set_from_text(*spec, o, value());
    } else if (is_model_option(flag)) {
      const std::string& v = value();
      if (auto problem = protocol::set_model_option(o.model, std::string_view(flag).substr(2), v)) {
        throw std::invalid_argument("--" + *problem);
      }
    } else if (flag == "--token-file") {
      o.token_file = value();
      if (o.token_file.empty()) throw std::invalid_argument("--token-file: empty file name");
    } else if (flag == "--allow-origin") {
      o.allowed_origins.push_back(normalize_origin(value()));
    } else if (flag == "--allow-host") {
      std::string name = lower_ascii(value());
      if (name.empty() || name.find_first_of(":/ []") != std::string::npos) {
        throw std::invalid_argument("--allow-host: expected a host name without port, got \"" +
                                    name + "\"");
      }
      o.allowed_hosts.push_back(std::move(name));
    } else if (flag == "--insecure-no-auth") {
      if (joined) throw std::invalid_argument("--insecure-no-auth takes no value");
      o.insecure_no_auth = true;
    } else if (flag == "--tls-cert") {
      o.tls_cert = value();
    } else if (flag == "--tls-key") {
      o.tls_key = value();
    } else if (flag == "--data-dir") {
      o.data_dir = value();
      o.data_dir_given = true;
      if (o.data_dir.empty()) throw std::invalid_argument("--data-dir: empty directory name");
    } else if (flag == "--store-url") {
      o.store_url = value();
      if (o.store_url.empty()) throw std::invalid_argument("--store-url: empty URL");
    } else if (flag == "--instance-name") {
      o.instance_name = value();
      if (o.instance_name.empty() || o.instance_name.size() > 64 ||
          o.instance_name.find_first_of(" \t\r\n\"\\") != std::string::npos) {
        throw std::invalid_argument("--instance-name: 1-64 characters, no spaces or quotes");
      }
    } else if (flag == "--ephemeral") {
      if (joined) throw std::invalid_argument("--ephemeral takes no value");
      o.ephemeral = true;
    } else {
      throw std::invalid_argument("unknown option \"" + flag + "\"");
    }
  }
  if (auto problem = protocol::check_model_options(o.model)) {
    throw std::invalid_argument("bad options: " + *problem);
  }
  if (o.tls_cert.empty() != o.tls_key.empty()) {
    throw std::invalid_argument("--tls-cert and --tls-key go together");
  }
  if (!o.store_url.empty() && (o.ephemeral || o.data_dir_given)) {
    throw std::invalid_argument("--store-url replaces --data-dir and --ephemeral");
  }
  return o;
}

}  // namespace deformd::server
