#include "server/options.hpp"

#include <charconv>
#include <cmath>
#include <cstdio>
#include <stdexcept>

#include "protocol/messages.hpp"
#include "server/access.hpp"
#include "server/http_text.hpp"

namespace deformd::server {
namespace {

std::size_t to_size(const std::string& flag, const std::string& text, std::size_t min,
                    std::size_t max) {
  std::size_t value = 0;
  const char* end = text.data() + text.size();
  const auto [ptr, ec] = std::from_chars(text.data(), end, value);
  if (text.empty() || ec != std::errc() || ptr != end || value < min || value > max) {
    throw std::invalid_argument(flag + ": expected an integer in [" + std::to_string(min) + ", " +
                                std::to_string(max) + "], got \"" + text + "\"");
  }
  return value;
}

double to_double(const std::string& flag, const std::string& text, double min) {
  double value = 0;
  const char* end = text.data() + text.size();
  const auto [ptr, ec] = std::from_chars(text.data(), end, value);
  if (text.empty() || ec != std::errc() || ptr != end || !std::isfinite(value) || value < min) {
    throw std::invalid_argument(flag + ": expected a number >= " + std::to_string(min) +
                                ", got \"" + text + "\"");
  }
  return value;
}

bool is_model_option(const std::string& flag) {
  return flag.starts_with("--") && protocol::find_model_option(std::string_view(flag).substr(2));
}

}  // namespace

std::string serve_usage() {
  // Every default shown is read from ServerOptions and ModelOptions, so help cannot drift.
  const ServerOptions d;
  auto n = [](auto value) { return std::to_string(value); };
  auto f = [](double value) {
    char text[32];
    std::snprintf(text, sizeof text, "%g", value);
    return std::string(text);
  };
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
         protocol::model_options_help(28) + "  --io-threads N --compute-threads N              (" +
         n(d.io_threads) + ", " + n(d.compute_threads) +
         ")\n"
         "  --max-precomputes N       precomputes at once, on threads of their own; more wait (" +
         n(d.max_precomputes) +
         ")\n"
         "  --precompute-nice N       nice value (0-19) of the precompute and upload threads (" +
         n(static_cast<std::size_t>(d.precompute_nice)) +
         ")\n"
         "  --precompute-threads N    threads one precompute may use (" +
         n(d.precompute_threads) +
         ")\n"
         "  --max-inflight-commands N  per WebSocket connection, then busy (" +
         n(d.max_inflight_commands) +
         ")\n"
         "  --max-lag-ms MS           older queued frames of a connection are replaced by its "
         "newest state (" +
         f(d.max_lag_ms) +
         ")\n"
         "  --max-socket-unsent-bytes N  unsent bytes a WebSocket socket may hold; more wait "
         "in its queue (0: the system's default) (" +
         n(d.max_socket_unsent_bytes) +
         ")\n"
         "  --max-message-bytes N     WebSocket text message (" +
         n(d.max_message_bytes) +
         ")\n"
         "  --max-upload-bytes N      HTTP body (" +
         n(d.max_upload_bytes) +
         ")\n"
         "  --max-vertices N          uploaded mesh (" +
         n(d.max_vertices) +
         ")\n"
         "  --max-meshes N            (" +
         n(d.max_meshes) +
         ")\n"
         "  --max-connections N       (" +
         n(d.max_connections) +
         ")\n"
         "  --max-connections-per-address N  from one IP address (" +
         n(d.max_connections_per_address) +
         "; 0: no limit)\n"
         "  --max-pending-commands N  per mesh (" +
         n(d.max_pending_commands) +
         ")\n"
         "  --max-send-queue-bytes N  per connection before coalescing (" +
         n(d.max_send_queue_bytes) +
         ")\n"
         "  --idle-timeout SECONDS    (" +
         f(d.idle_timeout_seconds) +
         ")\n"
         "  --first-request-timeout SECONDS  accept to the first request's header; also any\n"
         "                            request's header from its first byte (" +
         f(d.first_request_timeout_seconds) +
         ")\n"
         "  --max-memory BYTES        meshes, weights, history and send queues together; work\n"
         "                            that would not fit is refused (default: half the\n"
         "                            physical memory, here " +
         n(d.max_memory_bytes) +
         ")\n"
         "  --command-time-budget SECONDS  work on a mesh running longer makes /healthz\n"
         "                            report the server stuck (" +
         f(d.command_time_budget_seconds) +
         ")\n"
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
         "  --max-history-entries N   undo entries per mesh, oldest dropped first (" +
         n(d.max_history_entries) +
         ")\n"
         "  --max-history-bytes N     undo and redo bytes per mesh (" +
         n(d.max_history_bytes) +
         ")\n"
         "  --max-history-total-bytes N  history of all meshes together (" +
         n(d.max_history_total_bytes) +
         ")\n"
         "  --snapshot-commands N     fold a mesh's log into a snapshot after N records (" +
         n(d.snapshot_commands) +
         "),\n"
         "  --snapshot-bytes N        or N bytes of records (" +
         n(d.snapshot_bytes) +
         "),\n"
         "  --snapshot-seconds S      or S seconds spent applying them (" +
         f(d.snapshot_seconds) + ")\n";
}

ServerOptions parse_serve_options(const std::vector<std::string>& args) {
  ServerOptions o;
  constexpr std::size_t big = std::size_t{1} << 40;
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
      o.port = static_cast<std::uint16_t>(to_size(flag, value(), 0, 65535));
    } else if (flag == "--mesh") {
      o.mesh_files.push_back(value());
    } else if (flag == "--web-root") {
      o.web_root = value();
    } else if (is_model_option(flag)) {
      const std::string& v = value();
      if (auto problem = protocol::set_model_option(o.model, std::string_view(flag).substr(2), v)) {
        throw std::invalid_argument("--" + *problem);
      }
    } else if (flag == "--io-threads") {
      o.io_threads = static_cast<unsigned>(to_size(flag, value(), 1, 64));
    } else if (flag == "--compute-threads") {
      o.compute_threads = static_cast<unsigned>(to_size(flag, value(), 1, 64));
    } else if (flag == "--max-precomputes") {
      o.max_precomputes = static_cast<unsigned>(to_size(flag, value(), 1, 64));
    } else if (flag == "--precompute-nice") {
      o.precompute_nice = static_cast<int>(to_size(flag, value(), 0, 19));
    } else if (flag == "--precompute-threads") {
      o.precompute_threads = static_cast<unsigned>(to_size(flag, value(), 1, 256));
    } else if (flag == "--max-inflight-commands") {
      o.max_inflight_commands = to_size(flag, value(), 1, 100'000);
    } else if (flag == "--max-lag-ms") {
      o.max_lag_ms = to_double(flag, value(), 1);
    } else if (flag == "--max-socket-unsent-bytes") {
      o.max_socket_unsent_bytes = to_size(flag, value(), 0, std::size_t{1} << 30);
    } else if (flag == "--max-message-bytes") {
      o.max_message_bytes = to_size(flag, value(), 256, big);
    } else if (flag == "--max-upload-bytes") {
      o.max_upload_bytes = to_size(flag, value(), 256, big);
    } else if (flag == "--max-vertices") {
      o.max_vertices = to_size(flag, value(), 3, 1'000'000'000);
    } else if (flag == "--max-meshes") {
      o.max_meshes = to_size(flag, value(), 1, 1'000'000);
    } else if (flag == "--max-connections") {
      o.max_connections = to_size(flag, value(), 1, 1'000'000);
    } else if (flag == "--max-connections-per-address") {
      o.max_connections_per_address = to_size(flag, value(), 0, 1'000'000);
    } else if (flag == "--max-pending-commands") {
      o.max_pending_commands = to_size(flag, value(), 1, 1'000'000);
    } else if (flag == "--max-send-queue-bytes") {
      o.max_send_queue_bytes = to_size(flag, value(), 1024, big);
    } else if (flag == "--idle-timeout") {
      o.idle_timeout_seconds = to_double(flag, value(), 0.1);
    } else if (flag == "--max-memory") {
      o.max_memory_bytes = to_size(flag, value(), std::size_t{1} << 20, std::size_t{1} << 50);
    } else if (flag == "--command-time-budget") {
      o.command_time_budget_seconds = to_double(flag, value(), 0.001);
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
      if (o.data_dir.empty()) throw std::invalid_argument("--data-dir: empty directory name");
    } else if (flag == "--ephemeral") {
      if (joined) throw std::invalid_argument("--ephemeral takes no value");
      o.ephemeral = true;
    } else if (flag == "--max-history-entries") {
      o.max_history_entries = to_size(flag, value(), 1, 100'000'000);
    } else if (flag == "--max-history-bytes") {
      o.max_history_bytes = to_size(flag, value(), 0, big);
    } else if (flag == "--max-history-total-bytes") {
      o.max_history_total_bytes = to_size(flag, value(), 0, big);
    } else if (flag == "--snapshot-commands") {
      o.snapshot_commands = to_size(flag, value(), 1, 100'000'000);
    } else if (flag == "--snapshot-bytes") {
      o.snapshot_bytes = to_size(flag, value(), 1, big);
    } else if (flag == "--snapshot-seconds") {
      o.snapshot_seconds = to_double(flag, value(), 0.001);
    } else if (flag == "--first-request-timeout") {
      o.first_request_timeout_seconds = to_double(flag, value(), 0.1);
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
  return o;
}

}  // namespace deformd::server
