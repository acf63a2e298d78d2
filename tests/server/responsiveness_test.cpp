// `deformd serve` under load (PROTOCOL.md 1.2 and 4): a precomputing mesh answers at once and
// reports its progress, a ready mesh is served while another precomputes, DELETE stops a
// precompute, queued commands of one gesture coalesce (latest wins) with every command
// answered in order, the per-connection cap answers busy, a lagging watcher is caught up, a
// connection behind on its frames is pushed back with busy, and a client that acknowledges
// frames is bounded by what it has applied.

#include <algorithm>
#include <cstdlib>
#include <fstream>
#include <iterator>
#include <set>
#include <stdexcept>

#include "core/editor.hpp"
#include "core/model.hpp"
#include "protocol/command_json.hpp"
#include "server_harness.hpp"
#include "test_meshes.hpp"

namespace deformd::test {
namespace {

/// A mesh whose precompute takes seconds on one thread: the bunny subdivided to 200k vertices.
std::string write_big_mesh(const TempDir& dir) {
  const std::string path = dir.file("big.off");
  if (!std::filesystem::exists(path)) write_mesh(subdivide_to(bunny(), 200'000), path);
  return path;
}

std::string read_file(const std::string& path) {
  std::ifstream in(path, std::ios::binary);
  return std::string(std::istreambuf_iterator<char>(in), {});
}

/// The positions of a binary PLY export (GET .../mesh?format=ply).
TEST(Precompute, APrecomputingMeshAnswersAtOnceReportsProgressAndStopsWhenDeleted) {
  TempDir dir;
  ServerProcess server({"--inner", "64", "--outer", "64"});
  ASSERT_TRUE(server.wait_for_line("mesh bunny ready", 60s)) << server.log();
  const HttpResult put = http_request(server.port(), http::verb::put, "/api/meshes/big?format=off",
                                      read_file(write_big_mesh(dir)));
  ASSERT_EQ(put.status, 201u) << put.body;
  EXPECT_EQ(put.parsed()["state"], "precomputing");

  // Status, export and commands answer at once (the precompute takes seconds).
  const HttpResult status = http_get(server.port(), "/api/meshes/big");
  ASSERT_EQ(status.status, 200u);
  EXPECT_EQ(status.parsed()["state"], "precomputing") << status.body;
  EXPECT_TRUE(status.parsed().contains("stage")) << status.body;
  EXPECT_EQ(http_get(server.port(), "/api/meshes/big/mesh").status, 409u);
  const HttpResult weights = http_get(server.port(), "/api/meshes/big/weights?point=0");
  EXPECT_EQ(weights.status, 409u);
  EXPECT_EQ(weights.parsed()["error"]["code"], "not_ready") << weights.body;
  const HttpResult refused =
      http_request(server.port(), http::verb::post, "/api/meshes/big/commands", R"({"op":"undo"})");
  EXPECT_EQ(refused.status, 409u);
  EXPECT_EQ(refused.parsed()["error"]["code"], "not_ready");

  // open replies at once, then mesh_state with the stage, at least twice a second.
  WsClient client(server.port());
  const json opened = client.request({{"op", "open"}, {"mesh", "big"}, {"id", 1}});
  ASSERT_EQ(opened["ok"], true) << opened.dump();
  EXPECT_EQ(opened["state"], "precomputing");
  std::vector<double> progress;
  std::set<std::string> stages;
  auto last = std::chrono::steady_clock::now();
  double longest_gap_ms = 0;
  while (progress.size() < 8) {
    const json m = client.read_json(3s);
    ASSERT_EQ(m["op"], "mesh_state") << m.dump();
    ASSERT_EQ(m["state"], "precomputing") << "the precompute ended before the test looked";
    const auto now = std::chrono::steady_clock::now();
    if (!progress.empty()) {
      longest_gap_ms =
          std::max(longest_gap_ms, std::chrono::duration<double, std::milli>(now - last).count());
    }
    last = now;
    progress.push_back(m["progress"].get<double>());
    stages.insert(m["stage"].get<std::string>());
    EXPECT_GE(m["stage_progress"].get<double>(), 0.0);
    EXPECT_LE(m["stage_progress"].get<double>(), 1.0);
  }
  EXPECT_LT(longest_gap_ms, 1000.0) << "mesh_state must come at least twice a second";
  EXPECT_TRUE(std::is_sorted(progress.begin(), progress.end()));
  EXPECT_LT(progress.back(), 1.0);
  for (const auto& stage : stages) {
    EXPECT_TRUE(stage == "voronoi" || stage == "inside" || stage == "prune" || stage == "weights" ||
                stage == "queued")
        << stage;
  }

  // The ready mesh is served meanwhile: commands on it are answered while "big" precomputes.
  for (int k = 0; k < 10; ++k) {
    const HttpResult edit =
        http_request(server.port(), http::verb::post, "/api/meshes/bunny/commands",
                     json{{"op", "move"}, {"points", {{{"id", k}, {"by", {0, 0.01, 0}}}}}}.dump());
    ASSERT_EQ(edit.status, 200u) << edit.body;
  }
  EXPECT_EQ(http_get(server.port(), "/api/meshes/big").parsed()["state"], "precomputing");

  // DELETE stops the precompute: answered once the files are gone, the precompute never ends.
  const auto deleting = std::chrono::steady_clock::now();
  const HttpResult deleted = http_request(server.port(), http::verb::delete_, "/api/meshes/big");
  const double delete_ms =
      std::chrono::duration<double, std::milli>(std::chrono::steady_clock::now() - deleting)
          .count();
  EXPECT_EQ(deleted.status, 204u) << deleted.body;
  EXPECT_TRUE(server.wait_for_line("mesh big: precompute stopped (deleted)", 5s)) << server.log();
  const json gone = client.read_json(3s);
  EXPECT_EQ(gone["op"], "mesh_state");
  EXPECT_EQ(gone["state"], "deleted") << gone.dump();
  EXPECT_EQ(http_get(server.port(), "/api/meshes/big").status, 404u);
  std::this_thread::sleep_for(300ms);
  EXPECT_EQ(server.log().find("mesh big ready"), std::string::npos) << server.log();
  RecordProperty("delete_ms", std::to_string(delete_ms));
}

TEST(Precompute, QueuedPrecomputesSayWhereTheyWait) {
  TempDir dir;
  ServerProcess server({"--inner", "64", "--outer", "64", "--max-precomputes", "1"});
  ASSERT_TRUE(server.wait_for_line("mesh bunny ready", 60s)) << server.log();
  const std::string body = read_file(write_big_mesh(dir));
  ASSERT_EQ(
      http_request(server.port(), http::verb::put, "/api/meshes/first?format=off", body).status,
      201u);
  ASSERT_EQ(
      http_request(server.port(), http::verb::put, "/api/meshes/second?format=off", body).status,
      201u);
  const json second = http_get(server.port(), "/api/meshes/second").parsed();
  EXPECT_EQ(second["state"], "precomputing");
  EXPECT_EQ(second["stage"], "queued") << second.dump();
  EXPECT_EQ(second["queue_position"], 1) << second.dump();
  // Deleting the queued one never starts it; deleting the running one stops it.
  EXPECT_EQ(http_request(server.port(), http::verb::delete_, "/api/meshes/second").status, 204u);
  EXPECT_EQ(http_request(server.port(), http::verb::delete_, "/api/meshes/first").status, 204u);
  EXPECT_TRUE(server.wait_for_line("mesh first: precompute stopped (deleted)", 5s)) << server.log();
  EXPECT_EQ(server.log().find("mesh second: precompute"), std::string::npos) << server.log();
}

/// Sends `commands` at once on `client` (with the mesh open) and reads until every one is
/// answered; returns the replies by request id, in the order they came, and applies frames.
std::vector<json> burst(WsClient& client, MeshView& view, const std::vector<json>& commands,
                        std::size_t* updates = nullptr) {
  for (const json& c : commands) client.send(c);
  std::vector<json> replies;
  while (replies.size() < commands.size()) {
    auto m = client.read(10s);
    if (!m) {
      ADD_FAILURE() << "only " << replies.size() << " of " << commands.size() << " answered";
      break;
    }
    if (m->binary) {
      view.apply(m->data);
      continue;
    }
    const json j = m->parsed();
    if (j.value("op", "") == "update") {
      if (updates) ++*updates;
      continue;
    }
    replies.push_back(j);
  }
  return replies;
}

/// Reads frames until the view is at `revision`.
void catch_up(WsClient& client, MeshView& view, std::uint64_t revision) {
  while (view.revision < revision) {
    auto m = client.read(10s);
    ASSERT_TRUE(m) << "stuck at revision " << view.revision << " of " << revision;
    if (m->binary) view.apply(m->data);
  }
}

TEST(Coalescing, ADragBurstAppliesItsLastCommandsAndAnswersEveryOneInOrder) {
  TempDir dir;
  const std::string data = dir.file("data");
  // Every command sleeps 40 ms first: commands queue behind it and coalesce.
  ServerProcess server(
      {"--data-dir", data, "--inner", "32", "--outer", "32", "--mesh", write_small_pillar(dir)},
      {"DEFORMD_TEST_COMMAND_DELAY_MS=40"});
  ASSERT_TRUE(server.wait_for_line("mesh pillar ready", 60s)) << server.log();
  WsClient sender(server.port());
  WsClient watcher(server.port());
  MeshView view, watched;
  open_mesh(sender, view, "pillar");
  open_mesh(watcher, watched, "pillar");

  std::vector<json> commands;
  std::vector<protocol::ParsedCommand> parsed;
  for (int k = 0; k < 24; ++k) {
    const double z = 0.02 * (k + 1);
    commands.push_back({{"op", "move"},
                        {"id", k},
                        {"gesture", "drag-1"},
                        {"points", {{{"id", 2}, {"to", {0.1, 0.2, 1.0 + z}}}}}});
  }
  const std::vector<json> replies = burst(sender, view, commands);
  ASSERT_EQ(replies.size(), commands.size());
  std::uint64_t previous = 0;
  std::vector<std::size_t> applied;  // the last command of each revision
  for (std::size_t k = 0; k < replies.size(); ++k) {
    ASSERT_EQ(replies[k].value("ok", false), true) << replies[k].dump();
    EXPECT_EQ(replies[k]["id"], k) << "replies come in the order of the commands";
    const std::uint64_t revision = replies[k]["revision"];
    EXPECT_GE(revision, previous);
    if (revision > previous) {
      applied.push_back(k);
    } else {
      applied.back() = k;
    }
    previous = revision;
    // The reply says where the point is: where this command or a later one put it.
    const auto& position = replies[k]["points"][0]["position"];
    EXPECT_GE(position[2].get<double>(), commands[k]["points"][0]["to"][2].get<double>() - 1e-6);
  }
  EXPECT_LT(previous, commands.size()) << "nothing was coalesced";
  EXPECT_EQ(previous, applied.size());
  catch_up(sender, view, previous);

  // The watcher got one update per applied batch, and ends at the same positions.
  std::size_t watcher_updates = 0;
  while (watched.revision < previous) {
    auto m = watcher.read(10s);
    ASSERT_TRUE(m);
    if (m->binary) {
      watched.apply(m->data);
    } else if (m->parsed()["op"] == "update") {
      ++watcher_updates;
    }
  }
  EXPECT_LE(watcher_updates, previous);
  EXPECT_EQ(watched.positions, view.positions);
  EXPECT_EQ(downloaded_positions(server.port(), "pillar"), view.positions);

  // The log holds what was applied; replaying it offline gives the same positions bit for bit,
  // as does applying the last command of each revision.
  const HttpResult history = http_get(server.port(), "/api/meshes/pillar/history");
  ASSERT_EQ(history.status, 200u);
  std::ofstream(dir.file("history.jsonl")) << history.body;
  const std::string replay = dir.file("replay.ply");
  const std::string cmd = std::string(DEFORMD_BINARY) + " apply " + dir.file("pillar.off") +
                          " --inner 32 --outer 32 --commands " + dir.file("history.jsonl") +
                          " --out " + replay + " > /dev/null";
  ASSERT_EQ(std::system(cmd.c_str()), 0) << cmd;
  EXPECT_EQ(read_positions(replay), view.positions);
  ModelOptions options;
  options.control_points.inner_count = 32;
  options.control_points.outer_count = 32;
  MeshEditor editor(precompute_model(read_mesh(dir.file("pillar.off")), options));
  for (const std::size_t k : applied) {
    protocol::CommandLimits limits;
    auto one = protocol::parse_command(commands[k].dump(), limits);
    ASSERT_TRUE(one.ok());
    editor.apply(one.value().command);
  }
  EXPECT_EQ(editor.positions(), view.positions);
  EXPECT_EQ(editor.revision(), previous);

  // One gesture: one undo goes back to the rest positions.
  const json undo = command(sender, view, {{"op", "undo"}, {"id", "u"}});
  ASSERT_EQ(undo["ok"], true) << undo.dump();
  EXPECT_EQ(view.positions, read_mesh(dir.file("pillar.off")).positions);
  const std::string metrics = http_get(server.port(), "/metrics").body;
  EXPECT_EQ(metric_value(metrics, "deformd_commands_coalesced_total"),
            static_cast<double>(commands.size() - previous));
}

TEST(Coalescing, CommandsOfOtherKindsAreAppliedOneByOne) {
  TempDir dir;
  ServerProcess server({"--inner", "32", "--outer", "32", "--mesh", write_small_pillar(dir)},
                       {"DEFORMD_TEST_COMMAND_DELAY_MS=20"});
  ASSERT_TRUE(server.wait_for_line("mesh pillar ready", 60s)) << server.log();
  WsClient sender(server.port());
  MeshView view;
  open_mesh(sender, view, "pillar");
  std::vector<json> commands;
  for (int k = 0; k < 12; ++k) {
    // Relative moves, and absolute ones without a gesture: never merged.
    json c{{"op", "move"}, {"id", k}};
    c["points"] = k % 2 ? json{{{"id", 3}, {"by", {0, 0, 0.01}}}}
                        : json{{{"id", 3}, {"to", {0, 0, 1.0 + 0.01 * k}}}};
    if (k % 2) c["gesture"] = "g";
    commands.push_back(c);
  }
  const std::vector<json> replies = burst(sender, view, commands);
  for (std::size_t k = 0; k < replies.size(); ++k) {
    EXPECT_EQ(replies[k]["id"], k);
    EXPECT_EQ(replies[k]["revision"], k + 1) << replies[k].dump();
  }
}

TEST(FlowControl, CommandsBeyondTheConnectionsCapAreBusyAndAllAreAnsweredInOrder) {
  TempDir dir;
  ServerProcess server({"--inner", "32", "--outer", "32", "--mesh", write_small_pillar(dir),
                        "--max-inflight-commands", "4"},
                       {"DEFORMD_TEST_COMMAND_DELAY_MS=50"});
  ASSERT_TRUE(server.wait_for_line("mesh pillar ready", 60s)) << server.log();
  WsClient sender(server.port());
  MeshView view;
  open_mesh(sender, view, "pillar");
  std::vector<json> commands;
  for (int k = 0; k < 40; ++k) {
    commands.push_back(
        {{"op", "move"}, {"id", k}, {"points", {{{"id", 1}, {"by", {0, 0, 0.001}}}}}});
  }
  // A session request among them is answered in its place too.
  commands.insert(commands.begin() + 20, json{{"op", "list"}, {"id", "list"}});
  const std::vector<json> replies = burst(sender, view, commands);
  ASSERT_EQ(replies.size(), commands.size());
  std::size_t ok = 0, busy = 0;
  for (std::size_t k = 0; k < replies.size(); ++k) {
    EXPECT_EQ(replies[k]["id"], commands[k]["id"]) << "answered out of order at " << k;
    if (replies[k].contains("error")) {
      EXPECT_EQ(replies[k]["error"]["code"], "busy") << replies[k].dump();
      ++busy;
    } else if (replies[k].value("op", "") != "list") {
      ++ok;
    }
  }
  EXPECT_GE(ok, 4u);
  EXPECT_GE(busy, 1u);
  EXPECT_EQ(ok + busy, 40u);
  const std::string metrics = http_get(server.port(), "/metrics").body;
  EXPECT_EQ(metric_value(metrics, "deformd_commands_busy_total"), static_cast<double>(busy));

  // A batch of the documented 1000 fits an idle mesh.
  json batch = json::array();
  for (int k = 0; k < 1000; ++k) {
    batch.push_back({{"op", "move"}, {"points", {{{"id", 1}, {"to", {0, 0, 1.0}}}}}});
  }
  ServerProcess quick({"--inner", "32", "--outer", "32", "--mesh", write_small_pillar(dir)});
  ASSERT_TRUE(quick.wait_for_line("mesh pillar ready", 60s)) << quick.log();
  const HttpResult answered =
      http_request(quick.port(), http::verb::post, "/api/meshes/pillar/commands", batch.dump());
  ASSERT_EQ(answered.status, 200u) << answered.body.substr(0, 300);
  ASSERT_EQ(answered.parsed().size(), 1000u);
  for (const json& reply : answered.parsed()) ASSERT_EQ(reply["ok"], true) << reply.dump();
}

/// Reads `client`'s messages, applying its frames to `view`, until `view` is at `revision`;
/// `saw_state` is set when a STATE came meanwhile. Fails the test when a read waits 10 s.
void catch_up(WsClient& client, MeshView& view, std::uint64_t revision, bool& saw_state) {
  while (view.revision < revision) {
    auto m = client.read(10s);
    ASSERT_TRUE(m) << "stuck at " << view.revision;
    if (m->binary) {
      view.apply(m->data);
    } else if (m->parsed()["op"] == "state") {
      saw_state = true;
    }
  }
}

/// `slow` (a tiny receive buffer, reading nothing) watches while `sender` twists (every frame a
/// 400 KB POSITIONS) until the server has coalesced slow's frames (at most 60 s); returns how
/// many twists that took.
int twist_until_coalesced(ServerProcess& server, WsClient& sender, MeshView& view) {
  const auto start = std::chrono::steady_clock::now();
  int k = 0;
  auto coalesced = [&] {
    return metric_value(http_get(server.port(), "/metrics").body,
                        "deformd_frames_coalesced_total") > 0;
  };
  while (std::chrono::steady_clock::now() - start < 60s) {
    const json reply = command(sender, view,
                               {{"op", "twist"},
                                {"id", k},
                                {"from", {0, 0, 0}},
                                {"to", {0, 0, 4}},
                                {"angle", 0.01 * (k + 1)}});
    ++k;
    EXPECT_EQ(reply["ok"], true) << reply.dump();
    if (k % 5 == 0 && coalesced()) break;
  }
  EXPECT_TRUE(coalesced()) << "the lag bound never coalesced the slow client's frames";
  return k;
}

/// A server whose frames are 400 KB (the sockets' buffers fill after a few) with a lag bound of
/// 100 ms and a byte bound too large to matter (only the lag bound can coalesce); `slow` (a tiny
/// receive buffer, reading nothing) and `sender` have the mesh open, and `sender` has twisted
/// until slow's frames were coalesced.
struct SlowWatcher {
  TempDir dir;
  ServerProcess server{arguments(dir.file("pillar.off"))};
  WsClient slow{server.port(), "/ws", 4096};
  MeshView slow_view;
  WsClient sender{server.port()};
  MeshView view;

  SlowWatcher() {
    if (!server.wait_for_line("mesh pillar ready", 60s)) {
      throw std::runtime_error("mesh pillar not ready: " + server.log());
    }
    open_mesh(slow, slow_view, "pillar");
    open_mesh(sender, view, "pillar");
    twist_until_coalesced(server, sender, view);
  }

  /// Writes the mesh to `mesh`; the server's flags.
  static std::vector<std::string> arguments(const std::string& mesh) {
    write_mesh(subdivide_to(make_square_pillar(), 33'000), mesh);
    return {"--inner",      "32",     "--outer",
            "32",           "--mesh", mesh,
            "--max-lag-ms", "100",    "--max-send-queue-bytes",
            "1099511627776"};
  }
};

TEST(FlowControl, AWatcherBeyondTheLagBoundIsCaughtUpWithOneState) {
  SlowWatcher w;
  ServerProcess& server = w.server;
  WsClient& slow = w.slow;
  MeshView& slow_view = w.slow_view;
  const MeshView& view = w.view;
  // Now it reads: a STATE replaced what it missed, and it ends at the server's positions.
  bool saw_state = false;
  ASSERT_NO_FATAL_FAILURE(catch_up(slow, slow_view, view.revision, saw_state));
  EXPECT_TRUE(saw_state);
  EXPECT_EQ(slow_view.positions, view.positions);
  const std::string metrics = http_get(server.port(), "/metrics").body;
  EXPECT_GT(metric_value(metrics, "deformd_frames_coalesced_total"), 0);
}

TEST(FlowControl, AConnectionBehindOnItsFramesIsPushedBackWithBusyThenServedAgain) {
  SlowWatcher w;
  ServerProcess& server = w.server;
  WsClient& slow = w.slow;
  MeshView& slow_view = w.slow_view;
  const MeshView& view = w.view;
  // slow, behind, edits: busy at once, nothing applied.
  const std::uint64_t before = view.revision;
  slow.send(json{{"op", "move"}, {"id", "late"}, {"points", {{{"id", 0}, {"by", {0, 0, 0.01}}}}}});
  std::optional<json> answer;
  bool saw_state = false;
  int frames_before_state = 0;
  while (!answer || slow_view.revision < view.revision) {
    auto m = slow.read(10s);
    ASSERT_TRUE(m) << "stuck at " << slow_view.revision;
    if (m->binary) {
      slow_view.apply(m->data);
      frames_before_state += saw_state ? 0 : 1;
      continue;
    }
    const json j = m->parsed();
    if (j.value("id", json()) == "late") answer = j;
    if (j["op"] == "state") saw_state = true;
  }
  ASSERT_TRUE(answer);
  ASSERT_TRUE(answer->contains("error")) << answer->dump();
  EXPECT_EQ((*answer)["error"]["code"], "busy") << answer->dump();
  EXPECT_NE((*answer)["error"]["message"].get<std::string>().find("behind"), std::string::npos);
  EXPECT_TRUE(saw_state);
  // The socket holds at most --max-socket-unsent-bytes (128 KiB) not yet sent, so of the 400 KB
  // frames the one being written (and at most one more) got past the queue; the rest waited
  // where the lag bound replaced them (with the system's buffers: 4 frames, 1.6 MB, here).
  EXPECT_LE(frames_before_state, 2);
  EXPECT_EQ(slow_view.positions, view.positions);
  // Caught up, its commands are served again.
  const json served =
      command(slow, slow_view,
              {{"op", "move"}, {"id", "again"}, {"points", {{{"id", 0}, {"by", {0, 0, 0.01}}}}}});
  EXPECT_EQ(served["ok"], true) << served.dump();
  EXPECT_EQ(served["revision"], before + 1);
  EXPECT_GT(metric_value(http_get(server.port(), "/metrics").body, "deformd_commands_busy_total"),
            0);
}

TEST(FlowControl, AClientThatAcknowledgesIsBoundedByTheFramesItHasApplied) {
  TempDir dir;
  ServerProcess server(
      {"--inner", "32", "--outer", "32", "--mesh", write_small_pillar(dir), "--max-lag-ms", "150"});
  ASSERT_TRUE(server.wait_for_line("mesh pillar ready", 60s)) << server.log();
  WsClient watcher(server.port());
  MeshView watched;
  open_mesh(watcher, watched, "pillar");
  // An ack beyond the frames sent is refused; one of another mesh is late, not wrong: ignored.
  watcher.send(json{{"op", "ack"}, {"mesh", "pillar"}, {"revision", watched.revision + 5}});
  const json refused = watcher.read_json();
  ASSERT_TRUE(refused.contains("error")) << refused.dump();
  EXPECT_EQ(refused["error"]["code"], "bad_argument");
  EXPECT_NE(refused["error"]["message"].get<std::string>().find("beyond"), std::string::npos);
  watcher.send(json{{"op", "ack"}, {"mesh", "other"}, {"revision", 0}});
  watcher.send(json{{"op", "ack"}, {"mesh", "pillar"}, {"revision", watched.revision}});
  EXPECT_EQ(watcher.request({{"op", "list"}, {"id", "after acks"}})["id"], "after acks")
      << "an ack was answered";

  // The watcher's frames are small: its socket takes them all, so only its acks can show the
  // server that it applies none of them. The sender moves for well over the lag bound.
  WsClient sender(server.port());
  MeshView view;
  open_mesh(sender, view, "pillar");
  const int moves = 30;
  for (int k = 0; k < moves; ++k) {
    const json reply =
        command(sender, view,
                {{"op", "move"}, {"id", k}, {"points", {{{"id", 1}, {"by", {0, 0, 0.001}}}}}});
    ASSERT_EQ(reply["ok"], true) << reply.dump();
    std::this_thread::sleep_for(20ms);
  }
  // What the watcher was sent: the frames of the first ~150 ms, then nothing (the list's reply
  // follows whatever was queued).
  watcher.send(json{{"op", "list"}, {"id", "sent"}});
  int frames = 0;
  for (;;) {
    auto m = watcher.read(10s);
    ASSERT_TRUE(m) << "no reply to list";
    if (m->binary) {
      watched.apply(m->data);
      ++frames;
    } else if (m->parsed().value("id", json()) == "sent") {
      break;
    }
  }
  EXPECT_LT(frames, moves) << "frames the watcher did not acknowledge kept coming";
  EXPECT_LT(watched.revision, view.revision);
  // Behind: its command is pushed back.
  const json pushed_back = watcher.request(
      {{"op", "move"}, {"id", "behind"}, {"points", {{{"id", 2}, {"by", {0, 0, 0.001}}}}}});
  ASSERT_TRUE(pushed_back.contains("error")) << pushed_back.dump();
  EXPECT_EQ(pushed_back["error"]["code"], "busy");

  // It acknowledges what it has: one STATE and POSITIONS at the newest revision catch it up.
  watcher.send(json{{"op", "ack"}, {"mesh", "pillar"}, {"revision", watched.revision}});
  bool saw_state = false;
  ASSERT_NO_FATAL_FAILURE(catch_up(watcher, watched, view.revision, saw_state));
  EXPECT_TRUE(saw_state);
  EXPECT_EQ(watched.positions, view.positions);
  watcher.send(json{{"op", "ack"}, {"mesh", "pillar"}, {"revision", watched.revision}});
  const json served = command(
      watcher, watched,
      {{"op", "move"}, {"id", "caught up"}, {"points", {{{"id", 2}, {"by", {0, 0, 0.001}}}}}});
  EXPECT_EQ(served["ok"], true) << served.dump();
}

}  // namespace
}  // namespace deformd::test
