#pragma once
// A running deformd server: loads its meshes, listens, runs the I/O threads and the compute
// pool, and stops cleanly on SIGINT/SIGTERM.

#include <cstdint>
#include <memory>

#include "server/options.hpp"

namespace deformd::server {

struct ServerContext;
class Listener;

class Server {
 public:
  explicit Server(ServerOptions options);
  ~Server();

  /// Reads the --mesh files (or makes the demo meshes) and starts their precomputation, binds
  /// and logs "listening on http://HOST:PORT/". Throws std::runtime_error (bad mesh file,
  /// address in use, bad --web-root).
  void start();
  /// The bound port (after start()).
  std::uint16_t port() const;
  /// Serves until SIGINT or SIGTERM, then stops accepting, closes every connection, finishes
  /// the command or precomputation running and drops queued ones. Returns the exit status.
  int run();

 private:
  std::unique_ptr<ServerContext> context_;
  std::shared_ptr<Listener> listener_;
};

}  // namespace deformd::server
