#pragma once
// Helpers for the server's integration tests: a temporary directory, `deformd serve` as a child
// process, a WebSocket client and HTTP requests with a bounded wait on every operation, and a
// client-side copy of a mesh kept by the binary frames. Declared here without Beast (compiled
// once, in server_harness.cpp: the Beast clients are what made every test slow to build); tests
// that drive sockets themselves include beast_harness.hpp.

#include <gtest/gtest.h>
#include <sys/types.h>

#include <boost/beast/http/verb.hpp>
#include <boost/system/error_code.hpp>
#include <chrono>
#include <condition_variable>
#include <cstdint>
#include <filesystem>
#include <map>
#include <memory>
#include <mutex>
#include <nlohmann/json.hpp>
#include <optional>
#include <string>
#include <thread>
#include <utility>
#include <vector>

#include "core/generate.hpp"
#include "core/mesh_io.hpp"
#include "protocol/frames.hpp"

namespace deformd::test {

namespace http = boost::beast::http;
using nlohmann::json;
using namespace std::chrono_literals;

/// A temporary directory removed at the end.
class TempDir {
 public:
  TempDir();
  ~TempDir();
  TempDir(const TempDir&) = delete;
  TempDir& operator=(const TempDir&) = delete;
  std::string file(const std::string& name) const { return (path_ / name).string(); }

 private:
  std::filesystem::path path_;
};

/// A small pillar (4 x 4 x 12 cells) written as OFF: quick to precompute.
std::string write_small_pillar(const TempDir& dir, const std::string& name = "pillar.off");

/// `deformd serve --host 127.0.0.1 --port 0 ARGS...` as a child process (with --ephemeral unless
/// ARGS name --data-dir or --ephemeral). Its standard error is collected in log().
class ServerProcess {
 public:
  /// env: "NAME=VALUE" entries added to the server's environment. Throws std::runtime_error when
  /// the server does not say where it listens within 20 s.
  explicit ServerProcess(const std::vector<std::string>& args,
                         const std::vector<std::string>& env = {});
  ~ServerProcess();
  ServerProcess(const ServerProcess&) = delete;
  ServerProcess& operator=(const ServerProcess&) = delete;

  std::uint16_t port() const { return port_; }
  pid_t pid() const { return pid_; }
  std::string log() const;

  /// Waits until `done(log)` holds; false after `timeout`.
  template <class Predicate>
  bool wait_for_log(Predicate done, std::chrono::milliseconds timeout) {
    std::unique_lock lock(mutex_);
    return changed_.wait_for(lock, timeout, [&] { return done(log_) || eof_; }) && done(log_);
  }

  bool wait_for_line(const std::string& text, std::chrono::milliseconds timeout = 10s);

  /// Sends `signal` and waits (bounded) for the exit; returns the exit status, or -1.
  int terminate(int signal, std::chrono::milliseconds timeout = 10s);

 private:
  void stop_child(int signal);

  pid_t pid_ = -1;
  std::uint16_t port_ = 0;
  std::thread reader_;
  mutable std::mutex mutex_;
  std::condition_variable changed_;
  std::string log_;
  bool eof_ = false;
};

struct Message {
  bool binary = false;
  std::string data;
  json parsed() const { return json::parse(data); }
};

using Headers = std::vector<std::pair<std::string, std::string>>;

/// A WebSocket client with a bounded wait on every operation.
class WsClient {
 public:
  /// receive_buffer: SO_RCVBUF for a client meant to be slow (0: the default).
  /// headers: added to the upgrade request (e.g. Authorization, Origin, Sec-WebSocket-Protocol).
  /// Throws std::runtime_error when the connection or the upgrade fails.
  explicit WsClient(std::uint16_t port, const std::string& target = "/ws", int receive_buffer = 0,
                    const Headers& headers = {});
  ~WsClient();
  WsClient(const WsClient&) = delete;
  WsClient& operator=(const WsClient&) = delete;

  /// A header of the upgrade's answer ("" when absent).
  std::string upgrade_header(const std::string& name) const;

  /// Throws std::runtime_error when the write fails or takes more than 10 s.
  void send(const std::string& data, bool binary = false);
  void send(const json& message) { send(message.dump()); }

  /// The next message, or nullopt after `timeout` or when the connection ends (last_error()).
  std::optional<Message> read(std::chrono::milliseconds timeout = 5s);

  /// The next message, which must be JSON text.
  json read_json(std::chrono::milliseconds timeout = 5s);

  /// Sends `request` and returns the next text message (its reply).
  json request(const json& request) {
    send(request);
    return read_json();
  }

  bool is_open() const;
  boost::system::error_code last_error() const { return last_error_; }

 private:
  struct Impl;
  std::unique_ptr<Impl> impl_;
  boost::system::error_code last_error_;
  int version_ = 1;  ///< the protocol version its requests speak (its last hello's)
};

/// A client's copy of a mesh's positions, kept by the binary frames it receives.
struct MeshView {
  std::vector<float> positions;  ///< what the client shows (approximate after a COMPACT frame)
  std::vector<std::uint32_t> triangles;
  std::uint64_t revision = 0;
  bool have_positions = false;
  /// The exact positions of exact_revision: those of the last POSITIONS or DELTA (PROTOCOL.md
  /// 1.2; equal to `positions` unless a COMPACT frame came after them).
  std::vector<float> exact;
  std::uint64_t exact_revision = 0;
  std::size_t compact_frames = 0;  ///< COMPACT frames applied

  /// Applies one binary frame; fails the test for a frame that does not fit.
  void apply(const std::string& bytes);
};

/// Opens `mesh` on `client`: the reply, METADATA, TRIANGLES, POSITIONS. Returns the metadata.
json open_mesh(WsClient& client, MeshView& view, const std::string& mesh);

/// Sends one command and reads its reply and binary frame (for a client with the mesh open).
json command(WsClient& client, MeshView& view, const json& cmd);

struct HttpResult {
  unsigned status = 0;
  std::string body;
  std::string content_type;
  std::string allow;
  std::string location;
  std::map<std::string, std::string> headers;  ///< every header, by lower-case name
  json parsed() const { return json::parse(body); }
  std::string header(const std::string& lower_name) const {
    const auto it = headers.find(lower_name);
    return it == headers.end() ? std::string() : it->second;
  }
};

/// The Content-Type a request of the API needs: application/json for commands and twist regions,
/// application/octet-stream for an upload that names its ?format=, none otherwise.
std::string natural_content_type(http::verb method, const std::string& target);

/// One HTTP/1.1 request on a fresh connection. `target` is sent as is. content_type "": the
/// natural one (natural_content_type); "-": no Content-Type. `headers` are added (a Host in them
/// replaces the default 127.0.0.1). Throws std::runtime_error when a step fails or takes more
/// than its bound (5 s to connect, 10 s to write, 10 s to read).
HttpResult http_request(std::uint16_t port, http::verb method, const std::string& target,
                        const std::string& body = "", const std::string& content_type = "",
                        const Headers& headers = {});

inline HttpResult http_get(std::uint16_t port, const std::string& target) {
  return http_request(port, http::verb::get, target);
}

inline std::vector<float> read_positions(const std::string& path) {
  return read_mesh(path).positions;
}

/// The current positions of mesh `id` as its download gives them (binary PLY: exact floats);
/// fails the test (and returns none) when the download fails.
inline std::vector<float> downloaded_positions(std::uint16_t port, const std::string& id) {
  const HttpResult r = http_get(port, "/api/meshes/" + id + "/mesh?format=ply");
  EXPECT_EQ(r.status, 200u) << r.body;
  if (r.status != 200u) return {};
  return read_mesh(r.body, MeshFormat::ply, "download of " + id).positions;
}

/// The value of a Prometheus sample line "NAME VALUE" in `text` (-1 when missing).
double metric_value(const std::string& text, const std::string& name);

}  // namespace deformd::test
