#include "server/server.hpp"

#include <algorithm>
#include <csignal>
#include <cstdlib>
#include <filesystem>
#include <functional>
#include <future>
#include <optional>
#include <stdexcept>
#include <thread>

#include <boost/asio/signal_set.hpp>
#include <boost/asio/ssl.hpp>
#include <boost/asio/steady_timer.hpp>

#include "core/mesh_io.hpp"
#include "protocol/crc32c.hpp"
#include "protocol/frames.hpp"
#include "protocol/messages.hpp"
#include "protocol/number_text.hpp"
#include "server/cluster.hpp"
#include "server/context.hpp"
#include "server/demo_meshes.hpp"
#include "server/http_session.hpp"

namespace deformd::server {
namespace {

namespace net = boost::asio;
namespace fs = std::filesystem;
using Clock = std::chrono::steady_clock;

/// How long a stop waits for work running on the compute threads.
constexpr std::chrono::seconds compute_stop_deadline{5};

/// A valid, unused mesh id from a file name: its stem with other characters replaced by '_'.
std::string mesh_id_for(const std::string& path, const MeshRegistry& registry) {
  std::string id = fs::path(path).stem().string().substr(0, 56);
  for (char& c : id) {
    if (!protocol::is_valid_mesh_id(std::string(1, c))) c = '_';
  }
  if (id.empty() || id.front() == '.') id.insert(id.begin(), 'm');
  std::string unique = id;
  for (int n = 2; registry.find(unique); ++n) unique = id + "-" + std::to_string(n);
  return unique;
}

/// Refuses to listen beyond loopback without a token (as Redis's protected mode does), unless
/// --insecure-no-auth, which is logged loudly.
void check_exposure(ServerContext& c) {
  const ServerOptions& o = c.options;
  const auto refusal = exposure_refusal(o.host, c.tokens.required(), false);
  if (!refusal) return;
  if (!o.insecure_no_auth) throw std::runtime_error(*refusal);
  log_line("WARNING: --insecure-no-auth: listening on " + o.host +
           " without a token; anyone who can reach this port can read, change and delete "
           "every mesh");
}

/// The TLS context of --tls-cert and --tls-key: TLS 1.2 and later. Throws std::runtime_error
/// naming the file that cannot be used.
std::unique_ptr<net::ssl::context> load_tls(const ServerOptions& o) {
  auto tls = std::make_unique<net::ssl::context>(net::ssl::context::tls_server);
  tls->set_options(net::ssl::context::default_workarounds | net::ssl::context::no_sslv2 |
                   net::ssl::context::no_sslv3 | net::ssl::context::no_tlsv1 |
                   net::ssl::context::no_tlsv1_1 | net::ssl::context::single_dh_use);
  boost::system::error_code ec;
  tls->use_certificate_chain_file(o.tls_cert, ec);
  if (ec) throw std::runtime_error("--tls-cert " + o.tls_cert + ": " + ec.message());
  tls->use_private_key_file(o.tls_key, net::ssl::context::pem, ec);
  // OpenSSL also refuses a key that does not match the certificate here.
  if (ec) throw std::runtime_error("--tls-key " + o.tls_key + ": " + ec.message());
  return tls;
}

/// The editor's address: with the edit token (else the read token) in its fragment when tokens
/// are configured. The fragment never reaches a server, and the page moves it out of the
/// address bar.
std::string editor_url(const ServerContext& c, const std::string& base) {
  if (!c.tokens.required()) return base;
  const auto tokens = c.tokens.current();
  const auto& token =
      tokens->first(Role::edit) ? tokens->first(Role::edit) : tokens->first(Role::read);
  if (!token) return base + " (no token configured yet: every API request is refused)";
  return base + "#token=" + *token;
}

/// A mesh named on the command line (or a demo mesh): read, not yet served.
struct Loaded {
  std::string id, source;
  std::optional<Mesh> mesh;  ///< parsed (not needed when a stored copy of it is restored)
  StoredMesh meta;           ///< what the data directory would store about it
  double load_ms = 0;
  std::string bytes;  ///< a --mesh file's bytes, for the shared store (--store-url) only
};

std::vector<Loaded> command_line_meshes(const ServerContext& c) {
  const ServerOptions& o = c.options;
  std::vector<Loaded> loaded;
  StoredMesh base;
  base.options = protocol::model_option_values(o.model);
  if (o.mesh_files.empty()) {
    for (auto& demo : demo_meshes()) {
      Loaded l{demo.id, "demo", std::move(demo.mesh), base, 0, {}};
      const Mesh& m = *l.mesh;
      const std::string_view p(reinterpret_cast<const char*>(m.positions.data()),
                               m.positions.size() * sizeof(float));
      const std::string_view t(reinterpret_cast<const char*>(m.triangles.data()),
                               m.triangles.size() * sizeof(m.triangles[0]));
      l.meta.mesh_crc32c = protocol::crc32c(t, protocol::crc32c(p));
      l.meta.mesh_bytes = p.size() + t.size();
      l.meta.format = "off";
      loaded.push_back(std::move(l));
    }
  } else {
    for (const std::string& path : o.mesh_files) {
      const auto start = Clock::now();
      MeshLimits limits;
      limits.max_vertices = o.max_vertices;
      limits.max_coordinate = max_model_coordinate;
      const auto format = mesh_format_from_path(path);
      if (!format) throw std::runtime_error(path + ": unknown mesh format (obj, off, ply, stl)");
      std::string bytes;
      try {
        bytes = read_whole_file(path, limits.max_bytes);
      } catch (const StorageError& e) {
        throw std::runtime_error(std::string("--mesh ") + e.what());
      }
      Loaded l{"", "file", std::nullopt, base, 0, {}};
      l.meta.format = mesh_format_name(*format);
      l.meta.mesh_path = fs::absolute(path).lexically_normal().string();
      l.meta.mesh_crc32c = protocol::crc32c(bytes);
      l.meta.mesh_bytes = bytes.size();
      std::string id = mesh_id_for(path, c.registry);
      for (const auto& other : loaded) {
        if (other.id == id) id += "-" + std::to_string(loaded.size() + 1);
      }
      l.id = id;
      // Parsed now unless a stored copy with the same content and options is restored.
      l.meta.id = id;
      l.meta.source = "file";
      bool stored_same = false;
      if (c.data_dir) {
        try {
          const StoredMesh stored = c.data_dir->read_meta(id);
          stored_same = stored.source == "file" && stored.mesh_path == l.meta.mesh_path &&
                        stored.model_key() == l.meta.model_key();
        } catch (const StorageError&) {
          // Not stored (or unreadable: load_meshes decides).
        }
      }
      if (!stored_same) l.mesh = read_mesh(bytes, *format, path, limits);
      if (!o.store_url.empty()) l.bytes = std::move(bytes);
      l.load_ms = std::chrono::duration<double, std::milli>(Clock::now() - start).count();
      loaded.push_back(std::move(l));
    }
  }
  for (Loaded& l : loaded) {
    l.meta.id = l.id;
    l.meta.source = l.source;
    if (l.mesh) {
      l.meta.vertices = l.mesh->vertex_count();
      l.meta.faces = l.mesh->face_count();
    }
  }
  return loaded;
}

/// Starts serving the command line's meshes (or the demo meshes) and every stored mesh: a
/// stored mesh is restored; a command-line mesh whose stored copy has other content or options
/// puts that copy aside and starts anew. A stored mesh that cannot be read is logged and left
/// alone: it never stops the server from starting.
/// With a shared store: the command line's meshes are stored unless a mesh of that id is (the
/// stored one stays: the cluster's instances may have been started with other flags); none is
/// loaded here: a mesh is loaded by the instance that gets the first request for it.
void store_meshes(ServerContext& c, std::vector<Loaded> loaded) {
  for (Loaded& l : loaded) {
    if (l.mesh) {
      l.meta.vertices = l.mesh->vertex_count();
      l.meta.faces = l.mesh->face_count();
    }
    StoredMesh existing;
    if (c.storage->create_mesh(l.meta, l.bytes, &existing)) {
      log_line("mesh " + l.id + ": stored in the shared store (" + l.source + ")");
    } else if (existing.model_key() != l.meta.model_key() || existing.source != l.source) {
      log_line("warning: the shared store's mesh " + l.id + " has other content or options than " +
               (l.source == "file" ? "--mesh " + l.meta.mesh_path
                                   : std::string("the demo mesh")) +
               "; the stored one is served");
    }
  }
}

void load_meshes(ServerContext& c) {
  const ServerOptions& o = c.options;
  std::vector<Loaded> loaded = command_line_meshes(c);
  if (c.shared_store) return store_meshes(c, std::move(loaded));
  std::vector<std::string> restore;
  if (c.data_dir) restore = c.data_dir->stored_ids();
  for (Loaded& l : loaded) {
    const bool stored = std::find(restore.begin(), restore.end(), l.id) != restore.end();
    if (stored) {
      std::string why;
      try {
        const StoredMesh old = c.data_dir->read_meta(l.id);
        if (old.source == l.source && old.model_key() == l.meta.model_key() &&
            old.mesh_path == l.meta.mesh_path) {
          continue;  // restored below, with its edits
        }
        why = "the stored mesh " + l.id + " has other content or options than " +
              (l.source == "file" ? "--mesh " + l.meta.mesh_path : std::string("the demo mesh"));
      } catch (const StorageError& e) {
        why = e.what();
      }
      const auto aside = c.data_dir->set_aside_mesh(l.id, why);
      log_line("warning: " + why + "; it was moved to " + aside.string());
      std::erase(restore, l.id);
    }
    if (!l.mesh) throw std::runtime_error("mesh " + l.id + ": not read");
    auto store = c.make_store(l.meta);
    if (store && !c.storage->create_mesh(l.meta, "", nullptr)) {
      throw StorageError("mesh " + l.id + ": stored already");
    }
    auto entry = std::make_shared<MeshEntry>(c, l.id, l.source, 0, l.mesh->vertex_count(),
                                             l.mesh->face_count(), store);
    if (auto error = entry->reserve_memory(o.model)) throw std::runtime_error(error->message);
    if (auto error = c.registry.insert(entry)) throw std::runtime_error(error->message);
    log_line("mesh " + l.id + ": " + std::to_string(l.mesh->vertex_count()) + " vertices, " +
             std::to_string(l.mesh->face_count()) + " faces (" + l.source + "); precomputing");
    entry->start_precompute(std::move(*l.mesh), o.model, l.load_ms);
  }
  for (const std::string& id : restore) {
    try {
      StoredMesh meta = c.data_dir->read_meta(id);
      const ModelOptions options = stored_options(meta);
      const std::string source = meta.source;
      const std::uint64_t fingerprint = meta.fingerprint, vertices = meta.vertices,
                          faces = meta.faces;
      auto entry = std::make_shared<MeshEntry>(c, id, source, fingerprint, vertices, faces,
                                               c.make_store(std::move(meta)));
      if (auto error = entry->reserve_memory(options)) throw StorageError(error->message);
      if (auto error = c.registry.insert(entry)) throw StorageError(error->message);
      log_line("mesh " + id + ": " + std::to_string(vertices) + " vertices (" + source +
               ", stored); restoring");
      entry->start_recovery(options);
    } catch (const std::exception& e) {
      log_line("error: stored mesh " + id + " not served: " + e.what());
    }
  }
}

}  // namespace

Server::Server(ServerOptions options)
    : context_(std::make_unique<ServerContext>(std::move(options))) {}

Server::~Server() = default;

void Server::start() {
  ServerContext& c = *context_;
  const ServerOptions& o = c.options;
  if (const char* delay = std::getenv("DEFORMD_TEST_COMMAND_DELAY_MS"); delay && *delay) {
    c.test_command_delay_ms = static_cast<unsigned>(std::strtoul(delay, nullptr, 10));
    log_line("warning: test hook DEFORMD_TEST_COMMAND_DELAY_MS: every command sleeps " +
             std::to_string(c.test_command_delay_ms) + " ms first");
  }
  check_exposure(c);
  if (!o.tls_cert.empty()) c.tls = load_tls(o);
  // Until run() handles it, a SIGHUP (reload the tokens) must not end the process.
  std::signal(SIGHUP, SIG_IGN);
  if (!o.web_root.empty()) {
    if (!fs::is_directory(o.web_root)) {
      throw std::runtime_error("--web-root " + o.web_root + ": not a directory");
    }
    c.web_root = o.web_root;
  } else if (fs::is_regular_file(fs::path(DEFORMD_DEFAULT_WEB_ROOT) / "index.html")) {
    c.web_root = DEFORMD_DEFAULT_WEB_ROOT;
  }

  if (!o.store_url.empty()) {
    SharedStoreOptions store;
    store.url = o.store_url;
    store.instance = c.instance_name;
    store.lease_seconds = o.lease_seconds;
    try {
      auto shared = std::make_unique<PgStore>(store);
      c.shared_store = shared.get();
      c.storage = std::move(shared);
    } catch (const StorageError& e) {
      throw std::runtime_error(std::string("--store-url: ") + e.what());
    }
    log_line("shared store: PostgreSQL; this instance is " + c.instance_name + ", leases of " +
             protocol::number_text(o.lease_seconds) + " s");
  } else if (!o.ephemeral) {
    StorageFaults faults;
    if (const char* fault = std::getenv("DEFORMD_TEST_STORAGE_FAULT"); fault && *fault) {
      faults.path = fault;
      log_line(std::string("warning: test hook DEFORMD_TEST_STORAGE_FAULT: storage fails while ") +
               fault + " exists");
    }
    c.data_dir = std::make_unique<DataDir>(o.data_dir, faults);
    c.storage = std::make_unique<DataDirStorage>(*c.data_dir);
    log_line("data directory: " + c.data_dir->root().string());
  } else {
    log_line("--ephemeral: nothing is stored; a restart forgets every mesh and edit");
  }
  load_meshes(c);
  if (c.shared_store) start_cluster(c);

  net::ip::tcp::endpoint endpoint;
  try {
    endpoint = {net::ip::make_address(o.host), o.port};
    listener_ = std::make_shared<Listener>(c, endpoint);
  } catch (const boost::system::system_error& e) {
    throw std::runtime_error("cannot listen on " + o.host + ":" + std::to_string(o.port) + ": " +
                             e.code().message());
  }
  listener_->start();
  const auto bound = listener_->local_endpoint();
  const std::string host = bound.address().is_v6() ? "[" + bound.address().to_string() + "]"
                                                   : bound.address().to_string();
  const std::string base =
      std::string(c.tls ? "https://" : "http://") + host + ":" + std::to_string(bound.port()) + "/";
  log_line("listening on " + base);
  // A wildcard address is not one to browse to: the editor's URL names the loopback one.
  std::string browse = host;
  if (bound.address().is_unspecified()) browse = bound.address().is_v6() ? "[::1]" : "127.0.0.1";
  log_line("editor: " + editor_url(c, std::string(c.tls ? "https://" : "http://") + browse + ":" +
                                          std::to_string(bound.port()) + "/"));
  log_line(c.web_root.empty() ? std::string("web client not built: a plain page at /")
                              : "web client: " + c.web_root.string());
}

std::uint16_t Server::port() const {
  return listener_->local_endpoint().port();
}

namespace {

/// The server's own signals and timers on the I/O context, for the length of Server::run: stop
/// on SIGINT/SIGTERM (connections closed gently, then hard after 3 s, the I/O stopped after 8 s),
/// tokens re-read on SIGHUP, stuck work logged, precompute progress broadcast.
class ServerLoops {
 public:
  ServerLoops(ServerContext& c, Listener& listener) : c_(c), listener_(listener) {}

  /// Arms every signal and timer (on the I/O threads once they run).
  void start() {
    wait_hangup();
    wait_stop();
    check_stuck();
    tick_progress();
  }

 private:
  /// SIGINT or SIGTERM: stop listening, close connections, then watch_shutdown.
  void wait_stop() {
    signals_.async_wait([this](boost::system::error_code ec, int signal) {
      if (ec) return;
      hangup_.cancel();
      log_line(std::string("stopping (") + (signal == SIGINT ? "SIGINT" : "SIGTERM") + ")");
      c_.stopping = true;
      listener_.stop();
      c_.close_all(false);
      began_ = Clock::now();
      watch_shutdown();
    });
  }

  /// Every 50 ms while connections remain: after 3 s they are closed hard; after 8 s the I/O
  /// context stops without them.
  void watch_shutdown() {
    watch_timer_.expires_after(std::chrono::milliseconds(50));
    watch_timer_.async_wait([this](boost::system::error_code ec) {
      if (ec || c_.tcp_connections.load() == 0) return;
      const auto waited = Clock::now() - began_;
      if (waited > std::chrono::seconds(3) && !hard_) {
        hard_ = true;
        c_.close_all(true);
      }
      if (waited > std::chrono::seconds(8)) {
        log_line("error: connections did not close; stopping anyway");
        c_.io.stop();
        return;
      }
      watch_shutdown();
    });
  }

  /// SIGHUP re-reads the tokens; connections whose token lost its role close.
  void wait_hangup() {
    hangup_.async_wait([this](boost::system::error_code ec, int) {
      if (ec || c_.stopping) return;
      if (auto error = c_.tokens.reload()) {
        log_line("error: SIGHUP: tokens not reloaded, the old ones stay: " + *error);
      } else {
        log_line("SIGHUP: tokens reloaded (" + std::to_string(c_.tokens.current()->size()) + ")");
        c_.recheck_access_all();
      }
      wait_hangup();
    });
  }

  /// The watchdog: work on the compute pool running past --command-time-budget is logged once
  /// (and /healthz reports it while it runs).
  void check_stuck() {
    stuck_timer_.expires_after(std::chrono::milliseconds(250));
    stuck_timer_.async_wait([this](boost::system::error_code ec) {
      if (ec || c_.stopping) return;
      const auto stuck = c_.watchdog.running_longer_than(c_.options.command_time_budget_seconds);
      if (stuck.size() > stuck_reported_) {
        log_line("error: stuck: " + stuck.front().what + " has run for " +
                 std::to_string(static_cast<long>(stuck.front().seconds)) +
                 " s (--command-time-budget " +
                 std::to_string(c_.options.command_time_budget_seconds) + " s)");
      }
      stuck_reported_ = stuck.size();
      check_stuck();
    });
  }

  /// Precomputing meshes tell the sessions that have them open where they are, 5 times a second.
  void tick_progress() {
    progress_timer_.expires_after(std::chrono::milliseconds(200));
    progress_timer_.async_wait([this](boost::system::error_code ec) {
      if (ec || c_.stopping) return;
      for (const auto& entry : c_.registry.list()) entry->broadcast_progress();
      tick_progress();
    });
  }

  ServerContext& c_;
  Listener& listener_;
  net::signal_set signals_{c_.io, SIGINT, SIGTERM};
  net::signal_set hangup_{c_.io, SIGHUP};
  net::steady_timer watch_timer_{c_.io};
  net::steady_timer stuck_timer_{c_.io};
  net::steady_timer progress_timer_{c_.io};
  Clock::time_point began_;
  bool hard_ = false;
  std::size_t stuck_reported_ = 0;
};

/// Runs the I/O context on --io-threads threads (this one included) until it stops. A handler
/// that throws must not end the server: it is logged and the thread runs on.
void run_io_threads(ServerContext& c) {
  auto run_io = [&c] {
    for (;;) {
      try {
        c.io.run();
        return;
      } catch (const std::exception& e) {
        log_line(std::string("error: uncaught in an I/O handler: ") + e.what());
      } catch (...) {
        log_line("error: uncaught in an I/O handler");
      }
    }
  };
  std::vector<std::thread> threads;
  for (unsigned i = 1; i < c.options.io_threads; ++i) threads.emplace_back(run_io);
  run_io();
  for (auto& t : threads) t.join();
}

/// After the I/O stopped: queued jobs refuse to start (stopping); a running one finishes within
/// compute_stop_deadline, else the process exits (1) without it: a command stuck in a compute
/// thread must not keep the process from stopping.
void join_work(ServerContext& c) {
  std::promise<void> drained;
  std::future<void> compute_done = drained.get_future();
  std::thread joiner([&c, &drained] {
    c.claims.join();  // before the lane: a claim starts a restore there
    c.uploads.join();
    c.lane.join();  // a running precompute stops at its next progress report
    c.compute.join();
    drained.set_value();
  });
  if (compute_done.wait_for(compute_stop_deadline) == std::future_status::timeout) {
    const auto running = c.watchdog.running_longer_than(0);
    log_line("error: " + (running.empty() ? std::string("work") : running.front().what) +
             " still running " + std::to_string(compute_stop_deadline.count()) +
             " s after the stop; exiting without it");
    std::_Exit(1);
  }
  joiner.join();
}

}  // namespace

int Server::run() {
  ServerContext& c = *context_;
  ServerLoops loops(c, *listener_);
  loops.start();
  run_io_threads(c);
  join_work(c);
  // Commands applied before the stop are made durable and answered; snapshots finish.
  c.journal.stop();
  c.background.join();
  // What the jobs posted to the closed sessions is run (and ignored) here.
  c.io.restart();
  c.io.run_for(std::chrono::seconds(2));
  log_line("stopped");
  return 0;
}

}  // namespace deformd::server
