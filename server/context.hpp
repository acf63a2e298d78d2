#pragma once
// What every part of a running server shares: options, the I/O context, the compute pool, the
// meshes, the metrics, and the live connections (to close them on shutdown).

#include <atomic>
#include <filesystem>
#include <functional>
#include <memory>
#include <mutex>
#include <string>
#include <utility>
#include <vector>

#include <boost/asio/io_context.hpp>
#include <boost/asio/thread_pool.hpp>

#include "server/mesh_registry.hpp"
#include "server/metrics.hpp"
#include "server/options.hpp"

namespace deformd::server {

/// Writes "deformd: LINE" and a newline to stderr as one write (thread-safe).
void log_line(const std::string& line);

/// Something to close when the server stops (a WebSocket or HTTP connection).
class Closable {
 public:
  virtual ~Closable() = default;
  /// Thread-safe: asks the connection to close soon (finishing what it is writing).
  /// hard: close the socket now instead of closing the protocol politely.
  virtual void close_for_shutdown(bool hard) = 0;
};

/// One open TCP connection, counted in `counter` while held. The HTTP session hands it to the
/// WebSocket session on upgrade, so that the count never sees one connection twice.
class ConnectionSlot {
 public:
  explicit ConnectionSlot(std::atomic<std::size_t>& counter) : counter_(&counter) {
    counter_->fetch_add(1);
  }
  ConnectionSlot(ConnectionSlot&& other) noexcept
      : counter_(std::exchange(other.counter_, nullptr)) {}
  ConnectionSlot(const ConnectionSlot&) = delete;
  ConnectionSlot& operator=(const ConnectionSlot&) = delete;
  ConnectionSlot& operator=(ConnectionSlot&&) = delete;
  ~ConnectionSlot() {
    if (counter_) counter_->fetch_sub(1);
  }

 private:
  std::atomic<std::size_t>* counter_;
};

struct ServerContext {
  explicit ServerContext(ServerOptions opts)
      : options(std::move(opts)), compute(options.compute_threads), registry(options.max_meshes) {}

  ServerOptions options;
  boost::asio::thread_pool compute;
  Metrics metrics;
  MeshRegistry registry;
  std::filesystem::path web_root;  ///< empty: the built-in page
  std::atomic<bool> stopping{false};
  std::atomic<std::size_t> tcp_connections{0};  ///< open HTTP and WebSocket connections
  std::atomic<std::uint64_t> next_session{1};

  /// Registers a live connection (kept weakly) so shutdown can close it.
  void track(const std::shared_ptr<Closable>& connection);
  /// Asks every live connection to close.
  void close_all(bool hard);

 private:
  std::mutex connections_mutex_;
  std::vector<std::weak_ptr<Closable>> connections_;

 public:
  /// Declared last so that it is destroyed first: handlers it still holds may own sessions,
  /// which use the members above when they go.
  boost::asio::io_context io;
};

}  // namespace deformd::server
