// Hostile input against the real server: numbers beyond a double, work sized by input, results
// beyond the float range, dot files, memory beyond the budget, a command that never ends. Each
// is answered, changes nothing, and leaves the server alive, responsive and bounded in memory.

#include <sys/stat.h>
#include <fstream>
#include <iterator>
#include <map>
#include <regex>
#include <sstream>

#include "server_harness.hpp"

namespace deformd::test {
namespace {

std::size_t rss_bytes_of(pid_t pid) {
  std::ifstream statm("/proc/" + std::to_string(pid) + "/statm");
  std::size_t pages = 0, resident = 0;
  statm >> pages >> resident;
  return resident * static_cast<std::size_t>(sysconf(_SC_PAGESIZE));
}

class Hardening : public ::testing::Test {
 protected:
  /// /metrics' per-mesh memory of a ready mesh: every part listed, the total their sum, and
  /// each array at least what its count makes (the log line's weights, the metadata's sizes).
  void expect_mesh_memory(const std::string& metrics, const std::string& mesh) {
    std::map<std::string, double> part;
    const std::string prefix = "deformd_mesh_memory_bytes{mesh=\"" + mesh + "\",part=\"";
    std::istringstream lines(metrics);
    for (std::string line; std::getline(lines, line);) {
      if (line.rfind(prefix, 0) != 0) continue;
      const std::size_t end = line.find('"', prefix.size());
      part[line.substr(prefix.size(), end - prefix.size())] = std::stod(line.substr(end + 3));
    }
    double sum = 0;
    for (const char* name :
         {"rest_mesh", "positions", "weights", "deformer", "markers", "twist", "history", "fixed",
          "triangles_frame", "positions_frame", "compact_base"}) {
      ASSERT_TRUE(part.count(name)) << name << "\n" << metrics;
      sum += part[name];
    }
    EXPECT_EQ(part["total"], sum);
    const json meta = http_get(server_->port(), "/api/meshes/" + mesh).parsed();
    const double vertices = meta["vertices"], faces = meta["faces"];
    EXPECT_NE(metrics.find("deformd_mesh_vertices{mesh=\"" + mesh + "\"} " +
                           std::to_string(static_cast<std::size_t>(vertices))),
              std::string::npos);
    std::smatch ready;
    const std::string log = server_->log();
    ASSERT_TRUE(
        std::regex_search(log, ready, std::regex("mesh " + mesh + " ready.* ([0-9]+) weights")));
    EXPECT_GE(part["weights"], 8 * std::stod(ready[1]));
    EXPECT_GE(part["rest_mesh"], 24 * vertices + 12 * faces);
    EXPECT_GE(part["positions"], 12 * vertices);
    EXPECT_GE(part["deformer"], 16 * vertices);  // its rest copy and touch markers
    EXPECT_GE(part["triangles_frame"], 12 * faces);
    EXPECT_EQ(part["positions_frame"], 12 * vertices);
  }

  void start(std::vector<std::string> extra = {}) {
    std::vector<std::string> args{"--mesh", write_small_pillar(dir_), "--inner", "16", "--outer",
                                  "32"};
    args.insert(args.end(), extra.begin(), extra.end());
    server_ = std::make_unique<ServerProcess>(args);
    ASSERT_TRUE(server_->wait_for_line("mesh pillar ready")) << server_->log();
  }

  /// Revision and positions of the pillar, to check that nothing changed.
  std::pair<std::uint64_t, std::string> state() {
    const HttpResult summary = http_get(server_->port(), "/api/meshes/pillar");
    const HttpResult mesh = http_get(server_->port(), "/api/meshes/pillar/mesh?format=ply");
    EXPECT_EQ(mesh.status, 200u) << mesh.body;
    return {summary.parsed()["revision"].get<std::uint64_t>(), mesh.body};
  }

  void expect_alive() {
    EXPECT_EQ(http_get(server_->port(), "/healthz").status, 200u) << server_->log();
  }

  TempDir dir_;
  std::unique_ptr<ServerProcess> server_;
};

/// Texts that once killed the server or slipped through: numbers beyond a double, beyond a
/// float, a paper twist whose influence points would never end, results beyond the float range.
struct HostileCase {
  std::string name;
  std::string text;
  std::string code;
  std::string message_has;  ///< a part of the message (the field named), or empty
};

std::vector<HostileCase> hostile_commands() {
  const std::string digits400(400, '9');
  return {
      {"bare 1e400", "1e400", "bad_argument", "number out of range"},
      {"bare -1e400", "-1e400", "bad_argument", "number out of range"},
      {"array [1e400]", "[1e400]", "bad_argument", "[0]"},
      {"1e309 in a vector", R"({"op":"move","points":[{"id":0,"by":[0,1e309,0]}]})", "bad_argument",
       "points[0].by[1]"},
      {"400-digit integer", R"({"op":"move","points":[{"id":)" + digits400 + R"(,"by":[0,0,1]}]})",
       "bad_argument", "points[0].id"},
      {"object {\"x\":1e400}", R"({"x":1e400})", "bad_argument", "x"},
      {"version 1e400", R"({"op":"hello","version":1e400})", "bad_argument", "version"},
      {"angle 1e308", R"({"op":"rotate","id":0,"axis":[0,0,1],"angle":1e308})", "bad_argument",
       "angle"},
      {"twist angles +-1e308",
       R"({"op":"twist","from":[0,0,0],"to":[0,0,1],"start_angle":1e308,"end_angle":-1e308})",
       "bad_argument", "start_angle"},
      {"coordinate 1e39 (beyond float)", R"({"op":"move","points":[{"id":0,"to":[1e39,0,0]}]})",
       "bad_argument", "points[0].to"},
      {"paper twist distance 1e-17",
       R"({"op":"twist","from":[0,0,0],"to":[0,0,3],"angle":1,"region":{"mode":"paper","distance":1e-17}})",
       "too_large", "influence points"},
      {"paper twist distance 5e-324",
       R"({"op":"twist","from":[0,0,0],"to":[0,0,3],"angle":1,"region":{"mode":"paper","distance":5e-324}})",
       "too_large", "influence points"},
      {"paper twist axis 1e15 long",
       R"({"op":"twist","from":[0,0,0],"to":[0,0,1e15],"angle":1,"region":{"mode":"paper","distance":0.1}})",
       "too_large", "influence points"},
      {"scale the master point by 3e38", R"({"op":"scale","id":MASTER,"factor":3e38})",
       "bad_argument", "non-finite"},
  };
}

std::string with_master(std::string text, std::uint32_t master) {
  const std::size_t at = text.find("MASTER");
  if (at != std::string::npos) text.replace(at, 6, std::to_string(master));
  return text;
}

TEST_F(Hardening, HostileCommandsOverWebSocketAnsweredNothingChanged) {
  start();
  WsClient client(server_->port());
  MeshView view;
  const json metadata = open_mesh(client, view, "pillar");
  const auto master = static_cast<std::uint32_t>(metadata["control_points"].size() - 1);
  const auto before = state();
  int id = 0;
  for (const HostileCase& c : hostile_commands()) {
    SCOPED_TRACE(c.name);
    const auto started = std::chrono::steady_clock::now();
    client.send(with_master(c.text, master));
    const auto m = client.read(10s);
    ASSERT_TRUE(m.has_value()) << "no answer; log:\n" << server_->log();
    const json reply = m->parsed();
    ASSERT_TRUE(reply.contains("error")) << reply.dump();
    EXPECT_EQ(reply["error"]["code"], c.code) << reply.dump();
    EXPECT_NE(reply["error"]["message"].get<std::string>().find(c.message_has), std::string::npos)
        << reply.dump();
    EXPECT_LT(std::chrono::steady_clock::now() - started, 5s);
    EXPECT_EQ(client.request({{"op", "hello"}, {"id", ++id}})["id"], id);
  }
  EXPECT_EQ(state(), before) << "a refused command changed the mesh";
  EXPECT_EQ(command(client, view,
                    json::parse(R"({"op":"move","points":[{"id":0,"by":[0,0,0.1]}]})"))["revision"],
            before.first + 1);
  expect_alive();
}

TEST_F(Hardening, HostileCommandsOverHttpAnsweredNothingChanged) {
  start();
  const json metadata = http_get(server_->port(), "/api/meshes/pillar").parsed();
  const auto master = static_cast<std::uint32_t>(metadata["control_points"].size() - 1);
  const auto before = state();
  for (const HostileCase& c : hostile_commands()) {
    SCOPED_TRACE(c.name);
    const std::string text = with_master(c.text, master);
    // Alone, and as the second command of a batch (refused while parsing: nothing applies;
    // refused when applied: that element's error, 200 for the batch).
    for (const std::string& body : {text, "[{\"op\":\"reset\"}," + text + "]"}) {
      const HttpResult r = http_request(server_->port(), http::verb::post,
                                        "/api/meshes/pillar/commands", body, "application/json");
      const json reply = json::parse(r.body, nullptr, false);
      ASSERT_TRUE(reply.is_object() || reply.is_array()) << r.body;
      const json& error = reply.is_array() ? reply[1] : reply;
      ASSERT_TRUE(error.contains("error")) << r.body;
      EXPECT_EQ(error["error"]["code"], c.code) << r.body;
      if (reply.is_array()) {
        EXPECT_EQ(r.status, 200u);
        EXPECT_EQ(reply[0]["ok"], true) << r.body;
      } else {
        EXPECT_GE(r.status, 400u);
      }
    }
  }
  // Query options beyond their ranges, and a huge request id.
  const HttpResult huge_factor =
      http_request(server_->port(), http::verb::put, "/api/meshes/x?format=off&radius-factor=1000",
                   "OFF\n3 1 0\n0 0 0\n1 0 0\n0 1 0\n3 0 1 2\n");
  EXPECT_EQ(huge_factor.status, 400u) << huge_factor.body;
  EXPECT_NE(huge_factor.body.find("radius-factor"), std::string::npos) << huge_factor.body;
  // Uploads the readers refuse, naming the place.
  const std::pair<std::string, std::string> meshes[] = {
      {"OFF\n3 1 0\n0 0 0\n1e30 0 0\n0 1 0\n3 0 1 2\n", "vertex 1"},
      {"OFF\n-3 1 0\n0 0 0\n1 0 0\n0 1 0\n3 0 1 2\n", "vertex count"},
  };
  for (const auto& [off, named] : meshes) {
    const HttpResult r =
        http_request(server_->port(), http::verb::put, "/api/meshes/x?format=off", off);
    EXPECT_EQ(r.status, 422u) << r.body;
    EXPECT_NE(r.body.find(named), std::string::npos) << r.body;
  }
  const HttpResult obj = http_request(server_->port(), http::verb::put, "/api/meshes/x?format=obj",
                                      "v 0 0 0\nv 1 0 0\nv 0 1 0\nf 1 2 2147483649\n");
  EXPECT_EQ(obj.status, 422u) << obj.body;
  EXPECT_NE(obj.body.find("line 4"), std::string::npos) << obj.body;
  EXPECT_EQ(http_get(server_->port(), "/api/meshes/x").status, 404u);
  EXPECT_EQ(state().second, before.second) << "a refused command changed the mesh";
  expect_alive();
}

TEST_F(Hardening, DotFilesAndPathsOutsideTheWebRootAreNotServed) {
  const std::string root = dir_.file("web");
  std::filesystem::create_directories(root + "/.git");
  std::filesystem::create_directories(root + "/assets");
  std::ofstream(root + "/index.html") << "<!doctype html><title>x</title>";
  std::ofstream(root + "/.env") << "SECRET=1";
  std::ofstream(root + "/.git/config") << "[core]";
  std::ofstream(root + "/assets/.hidden.js") << "x";
  std::ofstream(root + "/assets/app.js") << "x";
  std::ofstream(dir_.file("outside.txt")) << "outside";
  std::filesystem::create_symlink(dir_.file("outside.txt"), root + "/link.txt");
  start({"--web-root", root});
  EXPECT_EQ(http_get(server_->port(), "/").status, 200u);
  EXPECT_EQ(http_get(server_->port(), "/assets/app.js").status, 200u);
  for (const std::string target :
       {"/.env", "/.git/config", "/assets/.hidden.js", "/%2eenv", "/assets/%2e%2e/.env",
        "/../outside.txt", "/link.txt", "/assets/../../outside.txt"}) {
    SCOPED_TRACE(target);
    const HttpResult r = http_get(server_->port(), target);
    EXPECT_EQ(r.status, 404u) << r.body;
    EXPECT_EQ(r.body.find("SECRET"), std::string::npos);
    EXPECT_EQ(r.body.find("outside"), std::string::npos);
  }
}

TEST_F(Hardening, UploadsOverTheMemoryBudgetAreRefusedBeforeTheyAllocate) {
  start({"--max-memory", "67108864"});  // 64 MiB
  const json health = http_get(server_->port(), "/healthz").parsed();
  EXPECT_EQ(health["memory"]["budget_bytes"], 67108864u);
  const std::size_t used_before = health["memory"]["used_bytes"].get<std::size_t>();
  EXPECT_GT(used_before, 0u) << "the pillar draws from the budget";

  // A 40k-vertex pillar at the largest radius factor: its weights alone would need far more.
  TempDir dir;
  PillarOptions options;
  options.across = 20;
  options.along = 100;
  const std::string path = dir.file("big.off");
  write_mesh(make_square_pillar(options), path);
  std::ifstream in(path, std::ios::binary);
  const std::string body((std::istreambuf_iterator<char>(in)), std::istreambuf_iterator<char>());
  const std::size_t rss_before = rss_bytes_of(server_->pid());
  const HttpResult refused = http_request(
      server_->port(), http::verb::put,
      "/api/meshes/big?format=off&inner=10000000&outer=10000000&radius-factor=10", body);
  EXPECT_EQ(refused.status, 413u) << refused.body;
  EXPECT_EQ(refused.parsed()["error"]["code"], "too_large");
  EXPECT_NE(refused.body.find("max-memory"), std::string::npos) << refused.body;
  EXPECT_EQ(http_get(server_->port(), "/api/meshes/big").status, 404u);
  EXPECT_LT(rss_bytes_of(server_->pid()), rss_before + (std::size_t{64} << 20))
      << "the refused upload allocated";
  EXPECT_EQ(http_get(server_->port(), "/healthz").parsed()["memory"]["used_bytes"], used_before)
      << "a refused upload kept part of the budget";

  // The same mesh with the default options fits, and is budgeted; DELETE gives it back.
  const HttpResult fits =
      http_request(server_->port(), http::verb::put, "/api/meshes/small?format=off", body);
  EXPECT_EQ(fits.status, 201u) << fits.body;
  ASSERT_TRUE(server_->wait_for_line("mesh small ready")) << server_->log();
  const std::string metrics = http_get(server_->port(), "/metrics").body;
  EXPECT_NE(metrics.find("deformd_memory_budget_bytes 67108864"), std::string::npos) << metrics;
  EXPECT_NE(metrics.find("deformd_memory_budget_used_bytes{use=\"meshes\"}"), std::string::npos);
  EXPECT_GT(http_get(server_->port(), "/healthz").parsed()["memory"]["used_bytes"], used_before);
  expect_mesh_memory(metrics, "small");
  EXPECT_EQ(http_request(server_->port(), http::verb::delete_, "/api/meshes/small").status, 204u);
  for (int i = 0;
       i < 50 &&
       http_get(server_->port(), "/healthz").parsed()["memory"]["used_bytes"] != used_before;
       ++i) {
    std::this_thread::sleep_for(20ms);
  }
  EXPECT_EQ(http_get(server_->port(), "/healthz").parsed()["memory"]["used_bytes"], used_before);
  expect_alive();
}

// The budget holds what each mesh holds: the reservation is what the model holds, and what
// commands make the editor hold (the history; a twist's state: a gesture's source positions and
// region, the region kept for the next twist) is charged as it grows and given back as it goes.
TEST_F(Hardening, TheBudgetFollowsWhatAMeshHoldsThroughTwistsAndEdits) {
  start();
  const auto charged = [&](const std::string& after) {
    const std::string metrics = http_get(server_->port(), "/metrics").body;
    const auto part = [&](const std::string& name) {
      return metric_value(metrics,
                          "deformd_mesh_memory_bytes{mesh=\"pillar\",part=\"" + name + "\"}");
    };
    EXPECT_EQ(metric_value(metrics, "deformd_memory_budget_used_bytes{use=\"meshes\"}"),
              part("total") - part("history"))
        << after << "\n"
        << metrics;
    EXPECT_EQ(metric_value(metrics, "deformd_memory_budget_used_bytes{use=\"history\"}"),
              part("history"))
        << after;
    return part("twist");
  };
  const auto post = [&](const json& command) {
    const HttpResult r = http_request(server_->port(), http::verb::post,
                                      "/api/meshes/pillar/commands", command.dump());
    ASSERT_EQ(r.status, 200u) << command.dump() << ": " << r.body;
  };
  EXPECT_EQ(charged("ready"), 0);
  const json twist = {{"op", "twist"}, {"from", {0, 0, 0.5}}, {"to", {0, 0, 3.5}}, {"angle", 0.6}};
  const HttpResult preview = http_request(server_->port(), http::verb::post,
                                          "/api/meshes/pillar/twist-region", twist.dump());
  ASSERT_EQ(preview.status, 200u) << preview.body;
  EXPECT_GT(charged("a twist region preview (kept for the next twist)"), 0);
  post(twist);
  const double kept = charged("a twist (its region kept for the next)");
  EXPECT_GT(kept, 0);
  json scrub = twist;
  scrub["gesture"] = "g1";
  post(scrub);
  scrub["angle"] = 0.8;
  post(scrub);
  EXPECT_GT(charged("a scrub (its source positions and region)"), kept);
  post({{"op", "move"}, {"points", {{{"id", 1}, {"by", {0.1, 0, 0}}}}}});
  charged("a move (the kept region dropped)");
  post({{"op", "undo"}});
  post({{"op", "undo"}});
  charged("two undos");
  post({{"op", "reset"}});
  charged("a reset");
  expect_alive();
}

TEST_F(Hardening, RefusedWorkLeavesMemoryBounded) {
  start();
  const std::size_t rss_before = rss_bytes_of(server_->pid());
  WsClient client(server_->port());
  MeshView view;
  open_mesh(client, view, "pillar");
  const std::string slow_twist =
      R"({"op":"twist","from":[0,0,0],"to":[0,0,3],"angle":1,"region":{"mode":"paper","distance":1e-17}})";
  for (int i = 0; i < 200; ++i) {
    client.send(i % 2 ? slow_twist : std::string("[1e400]"));
    const auto m = client.read(10s);
    ASSERT_TRUE(m.has_value()) << server_->log();
  }
  EXPECT_LT(rss_bytes_of(server_->pid()), rss_before + (std::size_t{32} << 20));
  expect_alive();
}

TEST_F(Hardening, StuckCommandMakesHealthzUnhealthyAndStopStillFinishes) {
  // Every command sleeps 30 s first (the test hook); the time budget is 0.5 s.
  setenv("DEFORMD_TEST_COMMAND_DELAY_MS", "30000", 1);
  start({"--command-time-budget", "0.5"});
  unsetenv("DEFORMD_TEST_COMMAND_DELAY_MS");
  EXPECT_EQ(http_get(server_->port(), "/healthz").status, 200u);
  WsClient client(server_->port());
  client.send(json::parse(R"({"op":"move","mesh":"pillar","points":[{"id":0,"by":[0,0,1]}]})"));
  bool unhealthy = false;
  HttpResult health;
  for (int i = 0; i < 100 && !unhealthy; ++i) {
    std::this_thread::sleep_for(50ms);
    health = http_get(server_->port(), "/healthz");
    unhealthy = health.status == 503;
  }
  ASSERT_TRUE(unhealthy) << health.body << server_->log();
  const json body = health.parsed();
  EXPECT_EQ(body["status"], "stuck");
  EXPECT_NE(body["stuck"][0]["work"].get<std::string>().find("pillar: move"), std::string::npos);
  EXPECT_NE(http_get(server_->port(), "/metrics").body.find("deformd_stuck_work 1"),
            std::string::npos);
  EXPECT_TRUE(server_->wait_for_line("stuck: mesh pillar: move", 5s)) << server_->log();

  // SIGTERM: the server stops within its deadline although the command still sleeps.
  const auto started = std::chrono::steady_clock::now();
  const int code = server_->terminate(SIGTERM, 20s);
  const auto took = std::chrono::steady_clock::now() - started;
  EXPECT_LT(took, 15s);
  EXPECT_EQ(code, 1) << "exit code (-1: still running)";
  EXPECT_NE(server_->log().find("exiting without it"), std::string::npos) << server_->log();
}

}  // namespace
}  // namespace deformd::test
