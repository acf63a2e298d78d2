#pragma once
// Options of `deformd load`, the headless load tool: the command line, its bounds and defaults,
// and the usage text (generated from the same constants the parser uses).

#include <cstddef>
#include <cstdint>
#include <span>
#include <string>
#include <string_view>
#include <vector>

namespace deformd::load {

/// What the sending clients do (every command carries the client's own gesture id).
enum class LoadMode {
  drag,   ///< `move` one control point on a small circle around its rest position
  twist,  ///< scrub a twist's angle about the bounding box's longest axis
  mixed,  ///< half the clients of each mesh drag, half twist
};

// Defaults and bounds. load_usage() prints these; parse_load_options() enforces them.
inline constexpr double default_rate_hz = 60;
/// A client acknowledges the frames it applied at most this often (PROTOCOL.md 1.2).
inline constexpr double default_ack_interval_ms = 20;
inline constexpr double max_rate_hz = 1000;
inline constexpr double max_duration_seconds = 3600;
inline constexpr std::size_t default_watchers = 0;
inline constexpr std::size_t default_meshes = 1;
inline constexpr LoadMode default_mode = LoadMode::drag;
/// Clients and watchers together: every one is a WebSocket connection and a copy of the mesh.
inline constexpr std::size_t max_connections = 1024;
inline constexpr std::size_t max_meshes = 64;
/// After the sending ends: the longest wait for the outstanding replies and their frames.
inline constexpr double drain_timeout_seconds = 10;
/// The longest wait for an uploaded (or still precomputing) mesh to become ready.
inline constexpr double ready_timeout_seconds = 600;
/// The longest wait for every client to connect and receive its mesh.
inline constexpr double open_timeout_seconds = 60;

/// The server of `--url ws://HOST[:PORT][/PREFIX/ws]`.
struct ServerUrl {
  std::string host;               ///< without brackets: "127.0.0.1", "::1", "localhost"
  std::uint16_t port = 80;        ///< 80 when the URL names none
  std::string ws_target = "/ws";  ///< the WebSocket path: the URL's, or /ws
  std::string api_prefix;         ///< what precedes /api/...: the URL's path before /ws

  /// The Host header: "HOST:PORT", an IPv6 address in brackets.
  std::string host_header() const;
};

/// Everything `deformd load` is told. Defaults are the documented ones (load_usage()).
struct LoadOptions {
  ServerUrl url;                     ///< --url (required)
  std::vector<std::string> meshes;   ///< the K mesh ids the clients open, in order (K >= 1)
  std::string upload_file;           ///< --upload FILE: empty for none
  std::string upload_format;         ///< with upload_file: obj, off, ply or stl (its extension)
  std::size_t clients = 0;           ///< --clients (required): sending clients, >= 1
  double duration_seconds = 0;       ///< --duration (required): seconds of sending
  double rate_hz = default_rate_hz;  ///< --rate: commands a second per sending client
  LoadMode mode = default_mode;      ///< --mode
  std::size_t watchers = default_watchers;  ///< --watchers: clients that only receive
  bool json = false;                        ///< --json: the summary as one JSON object
  std::string token;                        ///< --token or DEFORMD_TOKEN: empty for none
  bool allow_remote = false;                ///< --allow-remote: a host beyond loopback
  bool ack = false;                         ///< --ack: clients acknowledge the frames they apply
  bool compact = false;                     ///< --compact: clients ask for COMPACT frames
};

/// Usage text of `deformd load` (`deformd help load`).
std::string load_usage();

/// Parses the arguments after "load". `env_token` is DEFORMD_TOKEN's value ("" when unset); a
/// --token wins over it. Throws app::UsageError naming the bad option for anything unknown,
/// missing, malformed or out of bounds, and for a host beyond loopback without --allow-remote.
/// Reads no file: a --upload file that cannot be read fails when the run starts.
LoadOptions parse_load_options(std::span<const std::string_view> args, std::string_view env_token);

/// Parses `ws://HOST[:PORT][PATH]`: PATH empty, "/", or ending in "/ws" (the part before is the
/// HTTP API's prefix, for a server behind a proxy); no user info, query or fragment. Throws
/// app::UsageError.
ServerUrl parse_server_url(std::string_view url);

/// True for "localhost" (any case), an IPv4 address in 127.0.0.0/8, ::1 and an IPv4-mapped
/// IPv6 loopback address. No name is resolved.
bool is_loopback_host(std::string_view host);

/// "drag", "twist" or "mixed".
std::string_view mode_name(LoadMode mode);

}  // namespace deformd::load
