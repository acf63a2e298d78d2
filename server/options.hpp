#pragma once
// Settings of `deformd serve` and their command-line flags.

#include <cstddef>
#include <cstdint>
#include <span>
#include <string>
#include <string_view>
#include <vector>

#include <nlohmann/json.hpp>

#include "core/model.hpp"
#include "server/memory_budget.hpp"

namespace deformd::server {

/// Everything `deformd serve` can be told. Defaults are the documented ones (PROTOCOL.md 4).
struct ServerOptions {
  std::string host = "127.0.0.1";
  std::uint16_t port = 8080;            ///< 0: the OS picks a free port (logged)
  std::vector<std::string> mesh_files;  ///< empty: the built-in demo meshes
  ModelOptions model;                   ///< control points and weights of served meshes
  std::string web_root;                 ///< empty: the built web client if present
  unsigned io_threads = 2;              ///< threads running sockets
  unsigned compute_threads = 2;         ///< threads applying commands to ready meshes
  /// Precomputes (and restores of stored meshes) running at once, each on a thread of its own;
  /// more wait in order.
  unsigned max_precomputes = 1;
  /// Nice value of the precompute and upload threads (0: as the server; 19: they get a core
  /// only when the command threads and other programs leave it idle).
  int precompute_nice = 0;
  /// Threads one precompute may use (a TBB arena; beyond the precompute's own thread they are
  /// TBB's workers, at normal priority).
  unsigned precompute_threads = 1;
  /// Commands one WebSocket connection may have sent and not yet been answered; more are
  /// answered busy at once.
  std::size_t max_inflight_commands = 32;
  /// A connection whose queued position frames are older than this many milliseconds gets
  /// them replaced by one STATE + POSITIONS of the newest revision (PROTOCOL.md 1.2).
  double max_lag_ms = 250;
  /// Bytes a WebSocket connection's socket may hold not yet sent (TCP_NOTSENT_LOWAT); beyond,
  /// frames wait in the connection's own queue, where the lag and queue bounds see them and
  /// can coalesce them (0: the system's default, which can hide megabytes).
  std::size_t max_socket_unsent_bytes = 131072;
  /// A gesture whose step moves at least this many vertices is streamed, to the connections
  /// whose hello asked for it, as COMPACT frames (quantised offsets) until it settles
  /// (PROTOCOL.md 1.2); 0: never.
  std::size_t compact_from_vertices = 4096;
  std::size_t max_message_bytes = std::size_t{1} << 20;  ///< one WebSocket text message
  std::size_t max_upload_bytes = std::size_t{64} << 20;  ///< one HTTP request body
  std::size_t max_vertices = 2'000'000;                  ///< vertices of an uploaded mesh
  std::size_t max_meshes = 32;                           ///< meshes held at once
  std::size_t max_connections = 256;                     ///< open TCP connections
  std::size_t max_connections_per_address = 64;          ///< from one IP address (0: no limit)
  std::size_t max_pending_commands = 1024;  ///< queued commands per mesh (a batch fits when empty)
  std::size_t max_send_queue_bytes = std::size_t{16} << 20;  ///< per connection, then coalesce
  double idle_timeout_seconds = 300;                         ///< nothing received for this long
  double first_request_timeout_seconds = 10;                 ///< accept to first request's header
  /// Memory meshes (with weights and editor state), history and send queues may use: work that
  /// would not fit is refused (too_large). Default: half the machine's physical memory.
  std::size_t max_memory_bytes = default_memory_budget();
  /// A command (or other work on a mesh) running longer is reported stuck by /healthz (503).
  double command_time_budget_seconds = 10;

  // Access (PROTOCOL.md 5). Tokens also come from DEFORMD_TOKEN and DEFORMD_READ_TOKEN.
  std::string token_file;                    ///< --token-file: "edit TOKEN" / "read TOKEN" lines
  std::vector<std::string> allowed_origins;  ///< --allow-origin, normalised (normalize_origin)
  std::vector<std::string> allowed_hosts;    ///< --allow-host, lower case ("*": any)
  /// --insecure-no-auth: listen beyond loopback without a token (refused otherwise).
  bool insecure_no_auth = false;
  std::string tls_cert;  ///< --tls-cert: PEM certificate chain; with tls_key, HTTPS and WSS only
  std::string tls_key;   ///< --tls-key: PEM private key

  // Durability (PROTOCOL.md 6).
  std::string data_dir = "deformd-data";  ///< --data-dir: meshes, logs, snapshots, caches
  bool ephemeral = false;                 ///< --ephemeral: memory only, nothing stored
  bool data_dir_given = false;            ///< --data-dir was on the command line
  /// --store-url: the shared store (PostgreSQL, pg_store.hpp) instead of the data directory;
  /// the instance is then one of a cluster (docs/SCALING.md).
  std::string store_url;
  std::string instance_name;               ///< --instance-name (default: HOST-PID)
  double lease_seconds = 10;               ///< --lease-seconds: a mesh's lease in the shared store
  std::size_t max_history_entries = 1000;  ///< undo entries per mesh
  std::size_t max_history_bytes = std::size_t{64} << 20;       ///< undo + redo bytes per mesh
  std::size_t max_history_total_bytes = std::size_t{1} << 30;  ///< of all meshes together
  std::size_t snapshot_commands = 1000;                        ///< log records between snapshots
  std::size_t snapshot_bytes = std::size_t{8} << 20;           ///< log bytes between snapshots
  double snapshot_seconds = 2;  ///< time spent applying the records since the last snapshot
};

/// How a numeric flag's value is read (protocol/number_text.hpp).
enum class ServerOptionKind {
  count,   ///< an unsigned integer in [minimum, maximum]
  number,  ///< a finite number in [minimum, maximum]
};

/// One numeric flag of `deformd serve`: the table the parser, the help, hello's "limits" and the
/// tests of PROTOCOL.md all read. (Flags with text values or none, such as --host, --mesh,
/// --token-file or --ephemeral, are parsed by name: each has a rule of its own.) get/set read
/// and write the field of ServerOptions as a double; set is only called with checked values.
struct ServerOptionSpec {
  std::string_view flag;        ///< "--max-meshes"
  std::string_view value_name;  ///< for the help: "N"
  /// The help; '\n' continues it on a line of its own. The default follows as " (D)", or as
  /// " D)" when the help ends with ':' (it opened the parenthesis itself).
  std::string_view help;
  ServerOptionKind kind = ServerOptionKind::count;
  double minimum = 0;
  double maximum = 0;
  bool durability = false;       ///< listed under "durability" in the help
  std::string_view hello_limit;  ///< its name in hello's "limits" (PROTOCOL.md 1.1), or ""
  double (*get)(const ServerOptions&) = nullptr;
  void (*set)(ServerOptions&, double) = nullptr;
};

/// Every numeric flag, in the order the help lists them.
std::span<const ServerOptionSpec> server_option_table();

/// The table's entry for `flag` ("--max-meshes"), or nullptr.
const ServerOptionSpec* find_server_option(std::string_view flag);

/// hello's "limits": each option with a hello_limit name and its value in `options` (counts as
/// integers).
nlohmann::json hello_limits(const ServerOptions& options);

/// Usage text of `deformd serve`.
std::string serve_usage();

/// Parses the arguments after "serve". Throws std::invalid_argument naming the bad flag.
ServerOptions parse_serve_options(const std::vector<std::string>& args);

}  // namespace deformd::server
