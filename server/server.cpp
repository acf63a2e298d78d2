#include "server/server.hpp"

#include <csignal>
#include <cstdlib>
#include <functional>
#include <future>
#include <filesystem>
#include <stdexcept>
#include <thread>

#include <boost/asio/signal_set.hpp>
#include <boost/asio/ssl.hpp>
#include <boost/asio/steady_timer.hpp>

#include "core/mesh_io.hpp"
#include "protocol/frames.hpp"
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
  const auto& token = tokens->first(Role::edit) ? tokens->first(Role::edit) : tokens->first(Role::read);
  if (!token) return base + " (no token configured yet: every API request is refused)";
  return base + "#token=" + *token;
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

  struct Loaded {
    std::string id, source;
    Mesh mesh;
    double load_ms = 0;
  };
  std::vector<Loaded> loaded;
  if (o.mesh_files.empty()) {
    for (auto& demo : demo_meshes()) loaded.push_back({demo.id, "demo", std::move(demo.mesh), 0});
  } else {
    for (const std::string& path : o.mesh_files) {
      const auto start = Clock::now();
      MeshLimits limits;
      limits.max_vertices = o.max_vertices;
      limits.max_coordinate = max_model_coordinate;
      Mesh mesh = read_mesh(path, limits);
      const double ms = std::chrono::duration<double, std::milli>(Clock::now() - start).count();
      std::string id = mesh_id_for(path, c.registry);
      for (const auto& l : loaded) {
        if (l.id == id) id += "-" + std::to_string(loaded.size() + 1);
      }
      loaded.push_back({id, "file", std::move(mesh), ms});
    }
  }
  for (auto& l : loaded) {
    auto entry = std::make_shared<MeshEntry>(c, l.id, l.source, 0, l.mesh.vertex_count(),
                                             l.mesh.face_count());
    if (auto error = entry->reserve_memory(o.model)) throw std::runtime_error(error->message);
    if (auto error = c.registry.insert(entry)) throw std::runtime_error(error->message);
    log_line("mesh " + l.id + ": " + std::to_string(l.mesh.vertex_count()) + " vertices, " +
             std::to_string(l.mesh.face_count()) + " faces (" + l.source + "); precomputing");
    entry->start_precompute(std::move(l.mesh), o.model, l.load_ms);
  }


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
  const std::string base = std::string(c.tls ? "https://" : "http://") + host + ":" + std::to_string(bound.port()) + "/";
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

int Server::run() {
  ServerContext& c = *context_;
  net::signal_set signals(c.io, SIGINT, SIGTERM);
  net::steady_timer watch_timer(c.io);
  Clock::time_point began;
  bool hard = false;
  std::function<void()> watch = [&] {
    watch_timer.expires_after(std::chrono::milliseconds(50));
    watch_timer.async_wait([&](boost::system::error_code ec) {
      if (ec || c.tcp_connections.load() == 0) return;
      const auto waited = Clock::now() - began;
      if (waited > std::chrono::seconds(3) && !hard) {
        hard = true;
        c.close_all(true);
      }
      if (waited > std::chrono::seconds(8)) {
        log_line("error: connections did not close; stopping anyway");
        c.io.stop();
        return;
      }
      watch();
    });
  };
  // SIGHUP re-reads the tokens; connections whose token lost its role close.
  net::signal_set hangup(c.io, SIGHUP);
  std::function<void()> wait_hangup = [&] {
    hangup.async_wait([&](boost::system::error_code ec, int) {
      if (ec || c.stopping) return;
      if (auto error = c.tokens.reload()) {
        log_line("error: SIGHUP: tokens not reloaded, the old ones stay: " + *error);
      } else {
        log_line("SIGHUP: tokens reloaded (" + std::to_string(c.tokens.current()->size()) + ")");
        c.recheck_access_all();
      }
      wait_hangup();
    });
  };
  wait_hangup();
  signals.async_wait([&](boost::system::error_code ec, int signal) {
    if (ec) return;
    hangup.cancel();
    log_line(std::string("stopping (") + (signal == SIGINT ? "SIGINT" : "SIGTERM") + ")");
    c.stopping = true;
    listener_->stop();
    c.close_all(false);
    began = Clock::now();
    watch();
  });
  // The watchdog: work on the compute pool running past --command-time-budget is logged once
  // (and /healthz reports it while it runs).
  net::steady_timer stuck_timer(c.io);
  std::size_t stuck_reported = 0;
  std::function<void()> check_stuck = [&] {
    stuck_timer.expires_after(std::chrono::milliseconds(250));
    stuck_timer.async_wait([&](boost::system::error_code ec) {
      if (ec || c.stopping) return;
      const auto stuck = c.watchdog.running_longer_than(c.options.command_time_budget_seconds);
      if (stuck.size() > stuck_reported) {
        log_line("error: stuck: " + stuck.front().what + " has run for " +
                 std::to_string(static_cast<long>(stuck.front().seconds)) +
                 " s (--command-time-budget " +
                 std::to_string(c.options.command_time_budget_seconds) + " s)");
      }
      stuck_reported = stuck.size();
      check_stuck();
    });
  };
  check_stuck();

  // A handler that throws must not end the server: it is logged and the thread runs on.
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
  // Queued jobs refuse to start (stopping); a running one finishes, within a deadline: a
  // command stuck in a compute thread must not keep the process from stopping.
  std::promise<void> drained;
  std::future<void> compute_done = drained.get_future();
  std::thread joiner([&c, &drained] {
    c.compute.join();
    drained.set_value();
  });
  if (compute_done.wait_for(compute_stop_deadline) == std::future_status::timeout) {
    const auto running = c.watchdog.running_longer_than(0);
    log_line("error: " +
             (running.empty() ? std::string("work") : running.front().what) +
             " still running " + std::to_string(compute_stop_deadline.count()) +
             " s after the stop; exiting without it");
    std::_Exit(1);
  }
  joiner.join();
  // What the jobs posted to the closed sessions is run (and ignored) here.
  c.io.restart();
  c.io.run_for(std::chrono::seconds(2));
  log_line("stopped");
  return 0;
}

}  // namespace deformd::server
