#include "load/load_options.hpp"

#include <algorithm>
#include <charconv>
#include <cmath>
#include <optional>
#include <set>

#include <boost/asio/ip/address.hpp>

#include "app/arguments.hpp"
#include "app/subcommand.hpp"
#include "protocol/frames.hpp"

namespace deformd::load {
namespace {

using app::UsageError;

std::string lower_ascii(std::string_view text) {
  std::string out(text);
  for (char& c : out) c = static_cast<char>(std::tolower(static_cast<unsigned char>(c)));
  return out;
}

/// A number as the usage prints it: 60, 0.5, 1000.
std::string number_text(double value) {
  char buffer[32];
  const auto [end, ec] = std::to_chars(buffer, buffer + sizeof buffer, value);
  return ec == std::errc() ? std::string(buffer, end) : std::to_string(value);
}

/// A decimal count in [min, max], the whole value.
std::size_t parse_count(std::string_view option, std::string_view text, std::size_t min,
                        std::size_t max) {
  std::size_t value = 0;
  const auto [end, ec] = std::from_chars(text.data(), text.data() + text.size(), value);
  if (text.empty() || ec != std::errc() || end != text.data() + text.size()) {
    throw UsageError(std::string(option) + ": expected a whole number, got '" + std::string(text) +
                     "'");
  }
  if (value < min || value > max) {
    throw UsageError(std::string(option) + ": expected " + std::to_string(min) + ".." +
                     std::to_string(max) + ", got " + std::string(text));
  }
  return value;
}

/// A finite number in (0, max], the whole value.
double parse_positive(std::string_view option, std::string_view text, double max) {
  double value = 0;
  const auto [end, ec] = std::from_chars(text.data(), text.data() + text.size(), value);
  if (text.empty() || ec != std::errc() || end != text.data() + text.size() ||
      !std::isfinite(value)) {
    throw UsageError(std::string(option) + ": expected a number, got '" + std::string(text) + "'");
  }
  if (!(value > 0) || value > max) {
    throw UsageError(std::string(option) + ": expected more than 0 and at most " +
                     number_text(max) + ", got " + std::string(text));
  }
  return value;
}

LoadMode parse_mode(std::string_view text) {
  for (const LoadMode mode : {LoadMode::drag, LoadMode::twist, LoadMode::mixed}) {
    if (text == mode_name(mode)) return mode;
  }
  throw UsageError("--mode: expected drag, twist or mixed, got '" + std::string(text) + "'");
}

/// RFC 6750's b64token: 1*( ALPHA / DIGIT / "-" / "." / "_" / "~" / "+" / "/" ) *"=", at most
/// 4096 characters (nothing that could break a header).
bool is_bearer_token(std::string_view token) {
  if (token.empty() || token.size() > 4096) return false;
  std::size_t end = token.size();
  while (end > 0 && token[end - 1] == '=') --end;
  if (end == 0) return false;
  return std::all_of(token.begin(), token.begin() + static_cast<std::ptrdiff_t>(end), [](char c) {
    return std::isalnum(static_cast<unsigned char>(c)) || c == '-' || c == '.' || c == '_' ||
           c == '~' || c == '+' || c == '/';
  });
}

std::vector<std::string> split_ids(std::string_view list) {
  std::vector<std::string> ids;
  std::size_t start = 0;
  for (;;) {
    const std::size_t comma = list.find(',', start);
    ids.emplace_back(list.substr(start, comma - start));
    if (comma == std::string_view::npos) break;
    start = comma + 1;
  }
  return ids;
}

void check_mesh_id(const std::string& id) {
  if (!protocol::is_valid_mesh_id(id)) {
    throw UsageError("--mesh: '" + id +
                     "' is not a mesh id (1 to 64 of A-Z a-z 0-9 . _ -, not starting with .)");
  }
}

/// obj, off, ply or stl from FILE's extension.
std::string upload_format_of(std::string_view file) {
  const std::size_t dot = file.rfind('.');
  const std::size_t slash = file.rfind('/');
  if (dot != std::string_view::npos && (slash == std::string_view::npos || dot > slash)) {
    const std::string ext = lower_ascii(file.substr(dot + 1));
    if (ext == "obj" || ext == "off" || ext == "ply" || ext == "stl") return ext;
  }
  throw UsageError("--upload: the file's extension must be .obj, .off, .ply or .stl: " +
                   std::string(file));
}

}  // namespace

std::string ServerUrl::host_header() const {
  const bool v6 = host.find(':') != std::string::npos;
  return (v6 ? "[" + host + "]" : host) + ":" + std::to_string(port);
}

std::string_view mode_name(LoadMode mode) {
  switch (mode) {
    case LoadMode::drag:
      return "drag";
    case LoadMode::twist:
      return "twist";
    case LoadMode::mixed:
      return "mixed";
  }
  return "drag";
}

bool is_loopback_host(std::string_view host) {
  if (lower_ascii(host) == "localhost") return true;
  boost::system::error_code ec;
  const auto address = boost::asio::ip::make_address(std::string(host), ec);
  if (ec) return false;
  if (address.is_v4()) return address.to_v4().is_loopback();
  const auto v6 = address.to_v6();
  if (v6.is_loopback()) return true;
  return v6.is_v4_mapped() &&
         boost::asio::ip::make_address_v4(boost::asio::ip::v4_mapped, v6).is_loopback();
}

ServerUrl parse_server_url(std::string_view url) {
  const auto fail = [&](const std::string& why) {
    return UsageError("--url: " + why + ": '" + std::string(url) + "'");
  };
  const std::string scheme_end = "://";
  const std::size_t colon_slashes = url.find(scheme_end);
  const std::string scheme =
      colon_slashes == std::string_view::npos ? "" : lower_ascii(url.substr(0, colon_slashes));
  if (scheme == "wss") throw fail("wss:// is not supported (use ws://, e.g. to the server itself)");
  if (scheme != "ws") throw fail("expected ws://HOST:PORT");
  std::string_view rest = url.substr(colon_slashes + scheme_end.size());
  const std::size_t path_start = rest.find_first_of("/?#");
  const std::string_view authority = rest.substr(0, path_start);
  const std::string_view path =
      path_start == std::string_view::npos ? std::string_view() : rest.substr(path_start);
  if (authority.find('@') != std::string_view::npos) throw fail("no user info in the URL");
  if (path.find_first_of("?#") != std::string_view::npos) {
    throw fail("no query or fragment (the tool adds ?mesh=ID itself)");
  }
  ServerUrl out;
  std::string_view port_text;
  if (!authority.empty() && authority.front() == '[') {
    const std::size_t close = authority.find(']');
    if (close == std::string_view::npos) throw fail("an IPv6 address needs its closing ]");
    out.host = std::string(authority.substr(1, close - 1));
    const std::string_view after = authority.substr(close + 1);
    if (!after.empty()) {
      if (after.front() != ':') throw fail("expected :PORT after the IPv6 address");
      port_text = after.substr(1);
    }
    boost::system::error_code ec;
    boost::asio::ip::make_address_v6(out.host, ec);
    if (ec) throw fail("not an IPv6 address in brackets");
  } else {
    const std::size_t colon = authority.find(':');
    out.host = std::string(authority.substr(0, colon));
    if (colon != std::string_view::npos) port_text = authority.substr(colon + 1);
    if (colon != std::string_view::npos && port_text.empty()) throw fail("empty port");
  }
  if (out.host.empty()) throw fail("no host");
  for (const char c : out.host) {
    if (!(std::isalnum(static_cast<unsigned char>(c)) || c == '.' || c == '-' || c == ':' ||
          c == '_')) {
      throw fail("the host has a character a host name cannot");
    }
  }
  if (!port_text.empty()) {
    std::size_t port = 0;
    const auto [end, ec] =
        std::from_chars(port_text.data(), port_text.data() + port_text.size(), port);
    if (ec != std::errc() || end != port_text.data() + port_text.size() || port == 0 ||
        port > 65535) {
      throw fail("the port must be 1..65535");
    }
    out.port = static_cast<std::uint16_t>(port);
  }
  if (path.empty() || path == "/") {
    out.ws_target = "/ws";
  } else if (path.size() >= 3 && path.substr(path.size() - 3) == "/ws") {
    out.ws_target = std::string(path);
    out.api_prefix = std::string(path.substr(0, path.size() - 3));
  } else {
    throw fail("the path must be empty, / or end in /ws");
  }
  return out;
}

std::string load_usage() {
  const std::string rate = number_text(default_rate_hz);
  return "usage: deformd load --url ws://HOST:PORT --mesh ID --clients N --duration S [options]\n"
         "\n"
         "Headless WebSocket clients that open meshes of a running `deformd serve`, send edit\n"
         "commands open-loop at a fixed rate, keep the mesh positions from the frames they\n"
         "receive (POSITIONS, then every DELTA in order), measure each command's latency (sent\n"
         "to the first frame at its reply's revision) and check at the end that every client\n"
         "holds the server's positions and revision bit for bit.\n"
         "\n"
         "  --url ws://HOST[:PORT][/PREFIX/ws]\n"
         "                      the server; loopback only (127.0.0.0/8, ::1, localhost) unless\n"
         "                      --allow-remote\n"
         "  --mesh ID[,ID...]   the mesh(es) to open (with --upload: one id to upload as)\n"
         "  --upload FILE       first PUT FILE (.obj .off .ply .stl) as the mesh and wait until "
         "it\n"
         "                      is ready (at most " +
         number_text(ready_timeout_seconds) +
         " s); with --meshes K > 1 as ID-0 .. ID-(K-1)\n"
         "  --clients N         clients sending commands (at least 1)\n"
         "  --duration S        seconds of sending (more than 0, at most " +
         number_text(max_duration_seconds) +
         ")\n"
         "  --rate HZ           commands a second per client (more than 0, at most " +
         number_text(max_rate_hz) + "; default " + rate +
         ")\n"
         "  --mode M            drag: move one control point (client i: id i mod (count-1)) on a\n"
         "                      circle around its rest position; twist: scrub a twist's angle\n"
         "                      about the bounding box's longest axis; mixed: half each\n"
         "                      (default " +
         std::string(mode_name(default_mode)) +
         ")\n"
         "  --watchers N        more clients that only receive (default " +
         std::to_string(default_watchers) +
         ")\n"
         "                      clients + watchers: at most " +
         std::to_string(max_connections) +
         " (the server's per-address limit is\n"
         "                      64 by default: raise --max-connections-per-address for more)\n"
         "  --meshes K          meshes to spread clients and watchers over, round-robin\n"
         "                      (1.." +
         std::to_string(max_meshes) + "; default " + std::to_string(default_meshes) +
         "); without --upload, --mesh lists the K ids\n"
         "  --json              print the summary as one JSON object: clients, duration_s,\n"
         "                      commands, errors, busy, latency_ms {p50, p90, p99, max},\n"
         "                      updates_per_s, mb_per_s, consistent\n"
         "  --token T           bearer token for HTTP and the WebSocket upgrade (default:\n"
         "                      $DEFORMD_TOKEN)\n"
         "  --allow-remote      allow a server beyond loopback\n"
         "  --ack               clients acknowledge the frames they apply (`ack`, at most every\n"
         "                      " +
         number_text(default_ack_interval_ms) +
         " ms): the server's lag bound then counts what waits in\n"
         "                      their buffers too (default: no acks; the bound sees the\n"
         "                      server's queue)\n"
         "  --compact           clients ask for COMPACT frames during gestures (hello's\n"
         "                      \"compact\"): quantised offsets, settled by exact frames\n"
         "\n"
         "After the duration the clients stop sending and the tool waits at most " +
         number_text(drain_timeout_seconds) +
         " s for every\n"
         "reply and its frame, then downloads each mesh (GET /api/meshes/ID/mesh?format=ply) and\n"
         "compares. Errors: replies with an error other than busy (busy is counted apart), gaps,\n"
         "malformed frames, dropped connections, commands unanswered at the end.\n"
         "Exit status: 0 with no errors and every client consistent, 1 otherwise, 2 for a bad\n"
         "command line.\n";
}

LoadOptions parse_load_options(std::span<const std::string_view> args, std::string_view env_token) {
  const app::ArgumentSpec spec{{"--json", "--allow-remote", "--ack", "--compact"},
                               {"--url", "--mesh", "--upload", "--clients", "--duration", "--rate",
                                "--mode", "--watchers", "--meshes", "--token"}};
  const app::Arguments parsed = app::parse_arguments(args, spec);
  if (!parsed.positional.empty()) {
    throw UsageError("unexpected argument '" + std::string(parsed.positional.front()) + "'");
  }
  const auto required = [&](std::string_view option) {
    const auto value = parsed.value(option);
    if (!value) throw UsageError("missing " + std::string(option));
    return *value;
  };
  LoadOptions o;
  o.url = parse_server_url(required("--url"));
  o.allow_remote = parsed.has("--allow-remote");
  o.ack = parsed.has("--ack");
  o.compact = parsed.has("--compact");
  if (!o.allow_remote && !is_loopback_host(o.url.host)) {
    throw UsageError("--url: " + o.url.host +
                     " is not a loopback address (127.0.0.0/8, ::1, localhost); give "
                     "--allow-remote to load a server elsewhere");
  }
  o.clients = parse_count("--clients", required("--clients"), 1, max_connections);
  o.duration_seconds = parse_positive("--duration", required("--duration"), max_duration_seconds);
  if (const auto rate = parsed.value("--rate"))
    o.rate_hz = parse_positive("--rate", *rate, max_rate_hz);
  if (const auto mode = parsed.value("--mode")) o.mode = parse_mode(*mode);
  if (const auto watchers = parsed.value("--watchers")) {
    o.watchers = parse_count("--watchers", *watchers, 0, max_connections);
  }
  if (o.clients + o.watchers > max_connections) {
    throw UsageError("--clients + --watchers: at most " + std::to_string(max_connections) +
                     ", got " + std::to_string(o.clients + o.watchers));
  }
  std::optional<std::size_t> mesh_count;
  if (const auto meshes = parsed.value("--meshes")) {
    mesh_count = parse_count("--meshes", *meshes, 1, max_meshes);
  }
  const std::vector<std::string> ids = split_ids(required("--mesh"));
  for (const std::string& id : ids) check_mesh_id(id);
  if (std::set<std::string>(ids.begin(), ids.end()).size() != ids.size()) {
    throw UsageError("--mesh: an id is listed twice");
  }
  if (const auto upload = parsed.value("--upload")) {
    if (upload->empty()) throw UsageError("--upload: empty file name");
    o.upload_file = std::string(*upload);
    o.upload_format = upload_format_of(*upload);
    if (ids.size() != 1)
      throw UsageError("--mesh: with --upload, one id (the copies get -0, -1..)");
    const std::size_t k = mesh_count.value_or(default_meshes);
    if (k == 1) {
      o.meshes = ids;
    } else {
      for (std::size_t i = 0; i < k; ++i) {
        o.meshes.push_back(ids.front() + "-" + std::to_string(i));
        check_mesh_id(o.meshes.back());
      }
    }
  } else {
    if (mesh_count && *mesh_count != ids.size()) {
      throw UsageError("--meshes " + std::to_string(*mesh_count) + " needs as many ids in --mesh " +
                       "(or --upload), got " + std::to_string(ids.size()));
    }
    if (ids.size() > max_meshes) {
      throw UsageError("--mesh: at most " + std::to_string(max_meshes) + " ids");
    }
    o.meshes = ids;
  }
  o.json = parsed.has("--json");
  const auto token = parsed.value("--token");
  o.token = std::string(token ? *token : env_token);
  if (!o.token.empty() && !is_bearer_token(o.token)) {
    throw UsageError(std::string(token ? "--token" : "DEFORMD_TOKEN") +
                     ": not a bearer token (letters, digits and - . _ ~ + /, then = padding)");
  }
  if (token && token->empty()) throw UsageError("--token: empty");
  return o;
}

}  // namespace deformd::load
