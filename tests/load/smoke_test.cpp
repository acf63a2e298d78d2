// `deformd load` against a real `deformd serve --port 0 --ephemeral`: the demo bunny with mixed
// clients and watchers, uploads (one mesh, and K copies), a token, and the usage errors. The
// server's port comes from its "listening on" log line and the mesh ids from its "mesh ID
// ready" lines (tests/server/server_harness.hpp starts it).

#include <fcntl.h>
#include <poll.h>
#include <signal.h>
#include <sys/prctl.h>
#include <sys/wait.h>
#include <unistd.h>

#include <gtest/gtest.h>

#include <regex>
#include <set>
#include <stdexcept>

#include "server/server_harness.hpp"

namespace deformd::test {
namespace {

struct LoadRun {
  int status = -1;  ///< exit status, or -1 when it had to be killed
  std::string out;
  std::string err;
};

/// Runs `deformd ARGS...` to its end (killed after `timeout`), with stdout and stderr captured.
LoadRun run_deformd(const std::vector<std::string>& args, std::chrono::seconds timeout = 60s) {
  int out_pipe[2], err_pipe[2];
  if (pipe(out_pipe) != 0 || pipe(err_pipe) != 0) throw std::runtime_error("pipe failed");
  std::vector<std::string> argv_strings{DEFORMD_BINARY};
  argv_strings.insert(argv_strings.end(), args.begin(), args.end());
  const pid_t pid = fork();
  if (pid < 0) throw std::runtime_error("fork failed");
  if (pid == 0) {
    prctl(PR_SET_PDEATHSIG, SIGKILL);
    dup2(out_pipe[1], STDOUT_FILENO);
    dup2(err_pipe[1], STDERR_FILENO);
    for (int fd : {out_pipe[0], out_pipe[1], err_pipe[0], err_pipe[1]}) close(fd);
    unsetenv("DEFORMD_TOKEN");
    std::vector<char*> argv;
    for (auto& s : argv_strings) argv.push_back(s.data());
    argv.push_back(nullptr);
    execv(argv[0], argv.data());
    _exit(127);
  }
  close(out_pipe[1]);
  close(err_pipe[1]);
  LoadRun run;
  const auto deadline = std::chrono::steady_clock::now() + timeout;
  pollfd fds[2] = {{out_pipe[0], POLLIN, 0}, {err_pipe[0], POLLIN, 0}};
  std::string* sinks[2] = {&run.out, &run.err};
  int open_pipes = 2;
  bool killed = false;
  while (open_pipes > 0) {
    if (std::chrono::steady_clock::now() > deadline && !killed) {
      kill(pid, SIGKILL);
      killed = true;
    }
    if (poll(fds, 2, 100) < 0 && errno != EINTR) break;
    for (int k = 0; k < 2; ++k) {
      if (fds[k].fd < 0 || (fds[k].revents & (POLLIN | POLLHUP | POLLERR)) == 0) continue;
      char buffer[4096];
      const ssize_t n = read(fds[k].fd, buffer, sizeof buffer);
      if (n > 0) {
        sinks[k]->append(buffer, static_cast<std::size_t>(n));
      } else {
        close(fds[k].fd);
        fds[k].fd = -1;
        --open_pipes;
      }
    }
  }
  int status = 0;
  waitpid(pid, &status, 0);
  run.status = !killed && WIFEXITED(status) ? WEXITSTATUS(status) : -1;
  return run;
}

/// The ids of the meshes the server's log says are ready ("mesh ID ready").
std::set<std::string> ready_meshes(const std::string& log) {
  std::set<std::string> ids;
  const std::regex ready(R"(mesh (\S+) ready)");
  for (std::sregex_iterator it(log.begin(), log.end(), ready), end; it != end; ++it) {
    ids.insert((*it)[1].str());
  }
  return ids;
}

/// The meshes the server announced on start ("mesh ID: ... precomputing").
std::set<std::string> announced_meshes(const std::string& log) {
  std::set<std::string> ids;
  const std::regex announced(R"(mesh (\S+): [^\n]*precomputing)");
  for (std::sregex_iterator it(log.begin(), log.end(), announced), end; it != end; ++it) {
    ids.insert((*it)[1].str());
  }
  return ids;
}

/// Checks a --json summary: exactly the documented keys, no errors, consistent, commands sent
/// and timed. Returns it.
json check_summary(const LoadRun& run, std::size_t clients) {
  EXPECT_EQ(run.status, 0) << run.out << run.err;
  const json summary = json::parse(run.out, nullptr, false);
  EXPECT_TRUE(summary.is_object()) << run.out << run.err;
  if (!summary.is_object()) return summary;
  std::set<std::string> keys;
  for (const auto& [key, value] : summary.items()) keys.insert(key);
  EXPECT_EQ(keys, (std::set<std::string>{"clients", "duration_s", "commands", "errors", "busy",
                                         "latency_ms", "updates_per_s", "mb_per_s", "consistent"}))
      << run.out;
  std::set<std::string> latency_keys;
  for (const auto& [key, value] : summary["latency_ms"].items()) latency_keys.insert(key);
  EXPECT_EQ(latency_keys, (std::set<std::string>{"p50", "p90", "p99", "max"})) << run.out;
  EXPECT_EQ(summary["clients"], clients) << run.out;
  EXPECT_EQ(summary["errors"], 0) << run.out << run.err;
  EXPECT_EQ(summary["consistent"], true) << run.out << run.err;
  EXPECT_GT(summary["commands"].get<double>(), 0) << run.out;
  EXPECT_GT(summary["latency_ms"]["p50"].get<double>(), 0) << run.out;
  EXPECT_LE(summary["latency_ms"]["p50"].get<double>(), summary["latency_ms"]["p99"].get<double>());
  EXPECT_LE(summary["latency_ms"]["p99"].get<double>(), summary["latency_ms"]["max"].get<double>());
  EXPECT_GT(summary["updates_per_s"].get<double>(), 0) << run.out;
  EXPECT_GT(summary["mb_per_s"].get<double>(), 0) << run.out;
  return summary;
}

class LoadSmoke : public ::testing::Test {
 protected:
  void SetUp() override {
    server_ = std::make_unique<ServerProcess>(std::vector<std::string>{});
    // Wait until every mesh the server announced is ready; the demo meshes are among them.
    ASSERT_TRUE(server_->wait_for_log(
        [](const std::string& log) {
          const auto announced = announced_meshes(log);
          if (announced.empty()) return false;
          const auto ready = ready_meshes(log);
          for (const std::string& id : announced) {
            if (!ready.count(id)) return false;
          }
          return true;
        },
        60s))
        << server_->log();
    meshes_ = ready_meshes(server_->log());
    ASSERT_TRUE(meshes_.count("bunny")) << server_->log();
    url_ = "ws://127.0.0.1:" + std::to_string(server_->port());
  }

  std::unique_ptr<ServerProcess> server_;
  std::set<std::string> meshes_;
  std::string url_;
};

TEST_F(LoadSmoke, DemoBunnyMixedWithWatchers) {
  // 5 Hz a client: four clients twisting one mesh, each its own gesture, cost a twist's set-up
  // every time (about 4 ms in Release, far more under the sanitizers with other tests beside
  // it, where 60 Hz left commands unanswered after the 10 s wait). A smoke run, not a load.
  const LoadRun run =
      run_deformd({"load", "--url", url_, "--mesh", "bunny", "--clients", "4", "--watchers", "2",
                   "--duration", "3", "--rate", "5", "--mode", "mixed", "--json"});
  const json summary = check_summary(run, 4);
  EXPECT_NEAR(summary.value("duration_s", 0.0), 3.0, 0.1) << run.out;
  // The server counted the commands it was sent.
  const json mesh = http_get(server_->port(), "/api/meshes/bunny").parsed();
  EXPECT_GT(mesh["revision"].get<std::uint64_t>(), 0u);
}

TEST_F(LoadSmoke, EveryDemoMeshTwistedAtOnce) {
  std::string ids;
  for (const std::string& id : meshes_) ids += (ids.empty() ? "" : ",") + id;
  const LoadRun run =
      run_deformd({"load", "--url", url_, "--mesh", ids, "--meshes", std::to_string(meshes_.size()),
                   "--clients", "2", "--watchers", "2", "--duration", "1", "--mode", "twist",
                   "--rate", "30", "--json"});
  check_summary(run, 2);
}

TEST_F(LoadSmoke, ClientsThatAcknowledgeTheirFrames) {
  // Every ack the server refuses would come back as an error reply: none may.
  const LoadRun run = run_deformd({"load", "--url", url_, "--mesh", "bunny", "--clients", "2",
                                   "--watchers", "2", "--duration", "2", "--ack", "--json"});
  check_summary(run, 2);
}

TEST_F(LoadSmoke, ConnectionsClosingTogetherLeaveTheMeshAnswering) {
  // 40 connections closing at once while frames are in flight: a connection's last reference
  // could be dropped inside the mesh's lock while a neighbour unsubscribed, and its destructor
  // then waited for that lock on the same thread: the mesh, and every call about it, froze
  // (about one storm in ten on a 29k mesh before the fix).
  for (int round = 0; round < 24; ++round) {
    const LoadRun run =
        run_deformd({"load", "--url", url_, "--mesh", "bunny", "--clients", "16", "--watchers",
                     "24", "--duration", "1", "--rate", "120", "--json"},
                    30s);
    ASSERT_EQ(run.status, 0) << "round " << round << "\n" << run.out << run.err << server_->log();
    const HttpResult summary = http_get(server_->port(), "/api/meshes/bunny");
    ASSERT_EQ(summary.status, 200u) << "round " << round << "\n" << server_->log();
  }
}

TEST_F(LoadSmoke, UploadsAMeshFirst) {
  const std::string bunny = std::string(DEFORMD_TESTDATA_DIR) + "/bunny.off";
  // One mesh under a new id, the human-readable summary.
  LoadRun run = run_deformd({"load", "--url", url_, "--mesh", "uploaded", "--upload", bunny,
                             "--clients", "2", "--watchers", "1", "--duration", "1"});
  EXPECT_EQ(run.status, 0) << run.out << run.err;
  for (const char* line : {"clients:          2 sending (drag, 60 Hz each) + 1 watcher on 1 mesh",
                           "commands sent:", "latency ms:", "updates received:", "received:",
                           "errors:           0", "busy answers:", "consistent:       yes"}) {
    EXPECT_NE(run.out.find(line), std::string::npos) << line << "\n" << run.out << run.err;
  }
  EXPECT_NE(run.err.find("PUT /api/meshes/uploaded"), std::string::npos) << run.err;
  const json uploaded = http_get(server_->port(), "/api/meshes/uploaded").parsed();
  EXPECT_EQ(uploaded["source"], "upload");
  EXPECT_GT(uploaded["revision"].get<std::uint64_t>(), 0u);

  // K copies ID-0 .. ID-(K-1), clients and watchers spread over them.
  run = run_deformd({"load", "--url", url_, "--mesh", "copy", "--upload", bunny, "--meshes", "2",
                     "--clients", "4", "--watchers", "2", "--duration", "2", "--mode", "mixed",
                     "--json"});
  check_summary(run, 4);
  for (const char* id : {"copy-0", "copy-1"}) {
    const HttpResult mesh = http_get(server_->port(), std::string("/api/meshes/") + id);
    ASSERT_EQ(mesh.status, 200u) << id;
    EXPECT_GT(mesh.parsed()["revision"].get<std::uint64_t>(), 0u) << id;
  }
}

TEST_F(LoadSmoke, FailuresAndUsageErrors) {
  // A mesh that is not there: the run cannot happen, exit 1.
  LoadRun run = run_deformd(
      {"load", "--url", url_, "--mesh", "no-such-mesh", "--clients", "1", "--duration", "1"});
  EXPECT_EQ(run.status, 1) << run.out << run.err;
  EXPECT_NE(run.err.find("no mesh no-such-mesh"), std::string::npos) << run.err;
  // Usage errors: exit 2, nothing sent.
  for (const auto& args : std::vector<std::vector<std::string>>{
           {"load", "--url", "ws://192.0.2.1:8080", "--mesh", "bunny", "--clients", "1",
            "--duration", "1"},
           {"load", "--url", url_, "--mesh", "bunny", "--clients", "0", "--duration", "1"},
           {"load", "--url", url_, "--mesh", "bunny", "--clients", "1"},
       }) {
    run = run_deformd(args);
    EXPECT_EQ(run.status, 2) << args[2] << run.err;
    EXPECT_NE(run.err.find("deformd help load"), std::string::npos) << run.err;
  }
  run = run_deformd({"help", "load"});
  EXPECT_EQ(run.status, 0);
  EXPECT_NE(run.out.find("usage: deformd load --url ws://HOST:PORT"), std::string::npos);
}

TEST(LoadSmokeToken, TheTokenGoesOnHttpAndTheUpgrade) {
  const std::string token = "load-smoke-token-0123456789";
  ServerProcess server({}, {"DEFORMD_TOKEN=" + token});
  ASSERT_TRUE(server.wait_for_line("mesh bunny ready", 60s)) << server.log();
  const std::string url = "ws://127.0.0.1:" + std::to_string(server.port());
  LoadRun run = run_deformd({"load", "--url", url, "--mesh", "bunny", "--clients", "1",
                             "--duration", "0.5", "--token", token, "--json"});
  check_summary(run, 1);
  run = run_deformd(
      {"load", "--url", url, "--mesh", "bunny", "--clients", "1", "--duration", "0.5", "--json"});
  EXPECT_EQ(run.status, 1) << run.out << run.err;
  EXPECT_NE(run.err.find("401"), std::string::npos) << run.err;
}

}  // namespace
}  // namespace deformd::test
