#pragma once
// What every part of a running server shares: options, the I/O context, the compute pool, the
// meshes, the metrics, and the live connections (to close them on shutdown).

#include <atomic>
#include <filesystem>
#include <functional>
#include <memory>
#include <mutex>
#include <string>
#include <unordered_map>
#include <utility>
#include <vector>

#include <boost/asio/io_context.hpp>
#include <boost/asio/ssl/context.hpp>
#include <boost/asio/thread_pool.hpp>

#include "server/access.hpp"
#include "server/memory_budget.hpp"
#include "server/mesh_registry.hpp"
#include "server/metrics.hpp"
#include "server/options.hpp"
#include "server/pg_store.hpp"
#include "server/precompute_lane.hpp"
#include "server/storage.hpp"
#include "server/watchdog.hpp"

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
  /// Thread-safe: the tokens were reloaded; a connection whose token lost its role closes.
  virtual void recheck_access() {}
};

/// Open connections per remote IP address (--max-connections-per-address). Thread-safe.
class AddressCounts {
 public:
  /// Counts one more connection from `address` and returns true, or returns false and counts
  /// nothing when `address` already has `limit` connections counted.
  bool try_acquire(const std::string& address, std::size_t limit);
  /// Uncounts one connection that try_acquire counted for `address`.
  void release(const std::string& address);

 private:
  std::mutex mutex_;
  std::unordered_map<std::string, std::size_t> counts_;  ///< no zero counts
};

/// One open TCP connection, counted in `counter` while held and, optionally, in its remote
/// address's count. The HTTP session hands it to the WebSocket session on upgrade, so that the
/// counts never see one connection twice and are released exactly once, when its last holder
/// goes.
class ConnectionSlot {
 public:
  explicit ConnectionSlot(std::atomic<std::size_t>& counter) : counter_(&counter) {
    counter_->fetch_add(1);
  }
  /// Also holds the count of `address` in `per_address` that the caller acquired with
  /// AddressCounts::try_acquire, and releases it when it goes.
  ConnectionSlot(std::atomic<std::size_t>& counter, AddressCounts& per_address, std::string address)
      : ConnectionSlot(counter) {
    per_address_ = &per_address;
    address_ = std::move(address);
  }
  ConnectionSlot(ConnectionSlot&& other) noexcept
      : counter_(std::exchange(other.counter_, nullptr)),
        per_address_(std::exchange(other.per_address_, nullptr)),
        address_(std::move(other.address_)) {}
  ConnectionSlot(const ConnectionSlot&) = delete;
  ConnectionSlot& operator=(const ConnectionSlot&) = delete;
  ConnectionSlot& operator=(ConnectionSlot&&) = delete;
  ~ConnectionSlot() {
    if (counter_) counter_->fetch_sub(1);
    if (per_address_) per_address_->release(address_);
  }

 private:
  std::atomic<std::size_t>* counter_;
  AddressCounts* per_address_ = nullptr;
  std::string address_;
};

/// The token sources of `options` and the environment (DEFORMD_TOKEN, DEFORMD_READ_TOKEN).
TokenSources token_sources(const ServerOptions& options);

/// --instance-name, else "HOST-PID".
std::string default_instance_name(const ServerOptions& options);

struct ServerContext {
  explicit ServerContext(ServerOptions opts)
      : options(std::move(opts)),
        compute(options.compute_threads),
        instance_name(default_instance_name(options)),
        registry(options.max_meshes),
        memory(options.max_memory_bytes),
        tokens(token_sources(options)),
        site{options.host, options.allowed_hosts, options.allowed_origins,
             !options.tls_cert.empty()} {}

  ServerOptions options;
  /// Commands, exports and other work on ready meshes (each mesh a strand on it).
  boost::asio::thread_pool compute;
  /// Precomputes and restores, --max-precomputes at once, at --precompute-nice.
  PrecomputeLane lane{options.max_precomputes, options.precompute_nice};
  /// Reading uploads (one at a time, at --precompute-nice): not behind the precomputes.
  PrecomputeLane uploads{1, options.precompute_nice};
  /// Group commit of the meshes' command logs (declared before the meshes: outlives them).
  Journal journal;
  /// Snapshot and cache writes, off the compute threads.
  boost::asio::thread_pool background{1};
  /// Claims of meshes from the shared store, deletes of meshes not held and the mesh list read
  /// from it (cluster.cpp): their round trips to the store never wait on an I/O thread.
  boost::asio::thread_pool claims{1};
  /// --data-dir opened (Server::start); null with --ephemeral or --store-url.
  std::unique_ptr<DataDir> data_dir;
  /// Where meshes are stored (Server::start): a DataDirStorage of data_dir, or the shared store
  /// (--store-url); null with --ephemeral. Declared after data_dir: goes first.
  std::unique_ptr<MeshStorage> storage;
  /// storage when it is the shared store (this instance is one of a cluster: its leases);
  /// null otherwise.
  PgStore* shared_store = nullptr;
  /// --instance-name, or the host name and the process id.
  std::string instance_name;
  /// Held while a mesh is claimed from the shared store or given up (cluster.cpp).
  std::mutex claim_mutex;
  Metrics metrics;
  MeshRegistry registry;
  std::filesystem::path web_root;  ///< empty: the built-in page
  std::atomic<bool> stopping{false};
  std::atomic<std::size_t> tcp_connections{0};  ///< open HTTP and WebSocket connections
  AddressCounts connections_per_address;        ///< admitted ones, by remote IP address
  std::atomic<std::uint64_t> next_session{1};
  MemoryBudget memory;  ///< --max-memory: meshes, history, send queues
  Watchdog watchdog;    ///< commands running on the compute pool
  Tokens tokens;        ///< --token-file, DEFORMD_TOKEN, DEFORMD_READ_TOKEN
  SitePolicy site;      ///< the Host and Origin rules
  /// --tls-cert and --tls-key loaded (Server::start): every connection is TLS. Null: none is.
  std::unique_ptr<boost::asio::ssl::context> tls;
  /// Test hook (DEFORMD_TEST_COMMAND_DELAY_MS): every command first sleeps this long on its
  /// compute thread, to make a command "stuck" on purpose. 0 in normal use.
  unsigned test_command_delay_ms = 0;

  /// A store for the mesh `meta` describes in the data directory; null with --ephemeral.
  std::shared_ptr<MeshStore> make_store(StoredMesh meta) const;
  /// --snapshot-commands, --snapshot-bytes and --snapshot-seconds.
  SnapshotPolicy snapshot_policy() const;

  /// Registers a live connection (kept weakly) so shutdown can close it.
  void track(const std::shared_ptr<Closable>& connection);
  /// Asks every live connection to close.
  void close_all(bool hard);
  /// Tells every live connection that the tokens changed (Closable::recheck_access).
  void recheck_access_all();

 private:
  std::vector<std::shared_ptr<Closable>> live_connections();

  std::mutex connections_mutex_;
  std::vector<std::weak_ptr<Closable>> connections_;

 public:
  /// Declared last so that it is destroyed first: handlers it still holds may own sessions,
  /// which use the members above when they go.
  boost::asio::io_context io;
};

}  // namespace deformd::server
