// Durability against the real server (PROTOCOL.md 6): what a reply acknowledged survives
// SIGKILL and restarts bit for bit, with its undo history; torn and damaged logs; DELETE; a
// failing disk. The oracle for positions is `deformd apply` of the stored log on the stored mesh.

#include <gtest/gtest.h>

#include <algorithm>
#include <atomic>
#include <filesystem>
#include <fstream>
#include <iterator>
#include <random>
#include <set>
#include <sstream>

#include "protocol/log_record.hpp"
#include "server_harness.hpp"

namespace deformd::test {
namespace {

namespace fs = std::filesystem;

constexpr const char* mesh_query = "?inner=16&outer=16";
constexpr const char* model_flags = "--inner 16 --outer 16";

std::string read_file(const fs::path& path) {
  std::ifstream in(path, std::ios::binary);
  std::stringstream s;
  s << in.rdbuf();
  return s.str();
}

void write_file(const fs::path& path, const std::string& bytes) {
  std::ofstream out(path, std::ios::binary | std::ios::trunc);
  out << bytes;
}

/// Starts a server on `data_dir` and waits until every stored mesh is ready.
std::unique_ptr<ServerProcess> start(const fs::path& data_dir, std::vector<std::string> extra = {},
                                     std::vector<std::string> env = {}) {
  std::vector<std::string> args{"--data-dir", data_dir.string()};
  args.insert(args.end(), extra.begin(), extra.end());
  return std::make_unique<ServerProcess>(args, env);
}

json mesh_info(std::uint16_t port, const std::string& id) {
  const HttpResult r = http_request(port, http::verb::get, "/api/meshes/" + id);
  if (r.status != 200) return json{{"status", r.status}};
  return r.parsed();
}

/// Waits (at most 30 s) until mesh `id` is ready; returns its details.
json wait_ready(std::uint16_t port, const std::string& id) {
  for (int i = 0; i < 600; ++i) {
    const json info = mesh_info(port, id);
    if (info.value("state", "") == "ready") return info;
    if (info.value("state", "") == "failed") return info;
    std::this_thread::sleep_for(50ms);
  }
  return json{{"state", "timeout"}};
}

/// Uploads the small pillar as `id` (16 + 16 control points) and waits until it is ready.
void upload(std::uint16_t port, const TempDir& dir, const std::string& id) {
  const std::string body = read_file(write_small_pillar(dir, id + ".off"));
  const HttpResult r =
      http_request(port, http::verb::put, "/api/meshes/" + id + mesh_query, body, "model/x-off");
  ASSERT_EQ(r.status, 201) << r.body;
  ASSERT_EQ(wait_ready(port, id)["state"], "ready");
}

HttpResult post(std::uint16_t port, const std::string& id, const json& command) {
  return http_request(port, http::verb::post, "/api/meshes/" + id + "/commands", command.dump());
}

/// The stored log of `id`, one parsed record per line (by GET .../history).
std::vector<json> history(std::uint16_t port, const std::string& id) {
  const HttpResult r = http_request(port, http::verb::get, "/api/meshes/" + id + "/history");
  EXPECT_EQ(r.status, 200) << r.body;
  EXPECT_EQ(r.content_type, "application/x-ndjson");
  std::vector<json> records;
  std::istringstream lines(r.body);
  for (std::string line; std::getline(lines, line);) records.push_back(json::parse(line));
  return records;
}

/// Current positions as the server exports them (binary PLY: floats as held).
std::vector<float> server_positions(std::uint16_t port, const std::string& id, const TempDir& dir) {
  const HttpResult r =
      http_request(port, http::verb::get, "/api/meshes/" + id + "/mesh?format=ply");
  EXPECT_EQ(r.status, 200);
  const std::string path = dir.file("server-" + id + ".ply");
  write_file(path, r.body);
  return read_mesh(path).positions;
}

/// `deformd apply` of `log_text` on `mesh_file` with the test's model options.
std::vector<float> applied_positions(const std::string& mesh_file, const std::string& log_text,
                                     const TempDir& dir) {
  const std::string log_path = dir.file("log.jsonl"), out = dir.file("applied.ply");
  write_file(log_path, log_text);
  const std::string command = std::string(DEFORMD_BINARY) + " apply " + mesh_file + " " +
                              model_flags + " --commands " + log_path + " --out " + out +
                              " > /dev/null";
  EXPECT_EQ(std::system(command.c_str()), 0) << command;
  return read_mesh(out).positions;
}

std::string history_text(std::uint16_t port, const std::string& id) {
  return http_request(port, http::verb::get, "/api/meshes/" + id + "/history").body;
}

/// A random command of every kind the log can hold (gestures: drags and twist scrubs).
json random_command(std::mt19937& rng, int client, int& gesture_count) {
  std::uniform_real_distribution<double> small(-0.05, 0.05);
  std::uniform_int_distribution<int> point(0, 20);
  json c;
  switch (rng() % 9) {
    case 0:
    case 1:
      c = {{"op", "move"},
           {"points", {{{"id", point(rng)}, {"by", {small(rng), small(rng), small(rng)}}}}}};
      break;
    case 2:
      c = {{"op", "rotate"}, {"id", point(rng)}, {"axis", {0, 0, 1}}, {"angle", small(rng)}};
      break;
    case 3:
      c = {{"op", "scale"}, {"id", point(rng)}, {"factor", 1 + small(rng)}};
      break;
    case 4:
    case 5:
      c = {{"op", "twist"}, {"from", {0, 0, 0}}, {"to", {0, 0, 1}}, {"angle", 10 * small(rng)}};
      break;
    case 6:
      c = {{"op", "undo"}};
      break;
    case 7:
      c = {{"op", "redo"}};
      break;
    default:
      c = {{"op", "move"},
           {"points", {{{"id", point(rng)}, {"to", {small(rng), small(rng), 0.5}}}}}};
  }
  // Half of the moves and twists join a gesture of this client (a drag, a scrub).
  if ((c["op"] == "move" || c["op"] == "twist") && rng() % 2) {
    if (rng() % 4 == 0) ++gesture_count;
    c["gesture"] = std::string("c").append(std::to_string(client)).append("-g").append(
        std::to_string(gesture_count));
  }
  return c;
}

struct Acked {
  std::uint64_t revision;
  std::string op;
};

TEST(Durability, KilledAtRandomMomentsKeepsEveryAcknowledgedCommand) {
  TempDir dir;
  const fs::path data = dir.file("data");
  const std::string id = "kill";
  auto server = start(data, {"--snapshot-commands", "40"});
  upload(server->port(), dir, id);
  const std::string stored_mesh = (data / "meshes" / id / "mesh.off").string();
  std::uint64_t acked_total = 0;
  for (unsigned seed = 1; seed <= 10; ++seed) {
    const std::uint16_t port = server->port();
    std::mutex mutex;
    std::vector<Acked> acked;
    std::atomic<bool> stop{false};
    std::vector<std::thread> clients;
    for (int client = 0; client < 4; ++client) {
      clients.emplace_back([&, client] {
        std::mt19937 rng(seed * 31 + client);
        int gestures = 0;
        auto record = [&](const json& reply) {
          if (reply.value("ok", false)) {
            std::lock_guard lock(mutex);
            acked.push_back(
                {reply["revision"].get<std::uint64_t>(), reply["op"].get<std::string>()});
          }
        };
        try {
          if (client < 2) {
            WsClient ws(port);
            MeshView view;
            open_mesh(ws, view, id);
            while (!stop) {
              json reply = ws.request(random_command(rng, client, gestures));
              // Skip the frames and updates of this and other clients' commands.
              while (!reply.contains("ok") && !reply.contains("error")) reply = ws.read_json(2s);
              record(reply);
            }
          } else {
            while (!stop) {
              const HttpResult r = post(port, id, random_command(rng, client, gestures));
              if (r.status == 200) record(r.parsed());
            }
          }
        } catch (const std::exception&) {
          // The server was killed under this client.
        }
      });
    }
    std::mt19937 rng(seed);
    std::this_thread::sleep_for(std::chrono::milliseconds(150 + rng() % 500));
    kill(server->pid(), SIGKILL);
    stop = true;
    for (auto& t : clients) t.join();
    server.reset();

    server = start(data, {"--snapshot-commands", "40"});
    const json info = wait_ready(server->port(), id);
    ASSERT_EQ(info["state"], "ready") << server->log();
    EXPECT_FALSE(info.contains("recovered_at_revision")) << server->log();
    const std::vector<json> log = history(server->port(), id);
    // The log is revisions 1..R without a gap, and R is the mesh's revision.
    for (std::size_t i = 0; i < log.size(); ++i) ASSERT_EQ(log[i]["revision"], i + 1);
    EXPECT_EQ(info["revision"], log.size());
    // Every acknowledged command is there, as itself.
    for (const Acked& a : acked) {
      ASSERT_LE(a.revision, log.size())
          << "seed " << seed << ": revision " << a.revision << " was acknowledged and is lost";
      EXPECT_EQ(log[a.revision - 1]["op"], a.op) << "seed " << seed;
    }
    acked_total += acked.size();
    // Nothing half applied: the positions are those of the log replayed offline.
    EXPECT_EQ(server_positions(server->port(), id, dir),
              applied_positions(stored_mesh, history_text(server->port(), id), dir))
        << "seed " << seed;
  }
  EXPECT_GT(acked_total, 50u) << "the clients hardly got anything done";
  // Snapshots were taken and their segments kept the log whole.
  const auto files = std::distance(fs::directory_iterator(data / "meshes" / id), {});
  EXPECT_GT(files, 4) << "expected several log segments and snapshots";
}

/// A data directory with mesh `id` after `commands` (answered), the server stopped by SIGKILL.
void prepare(const TempDir& dir, const fs::path& data, const std::vector<std::string>& ids,
             const std::vector<json>& commands) {
  auto server = start(data, {"--snapshot-commands", "100000"});
  for (const std::string& id : ids) {
    upload(server->port(), dir, id);
    for (const json& c : commands) ASSERT_EQ(post(server->port(), id, c).status, 200) << c.dump();
  }
  kill(server->pid(), SIGKILL);
}

const std::vector<json> five_commands = {
    {{"op", "move"}, {"points", {{{"id", 1}, {"by", {0.1, 0, 0}}}}}},
    {{"op", "twist"}, {"from", {0, 0, 0}}, {"to", {0, 0, 1}}, {"angle", 0.4}},
    {{"op", "rotate"}, {"id", 2}, {"axis", {1, 0, 0}}, {"angle", 0.2}},
    {{"op", "scale"}, {"id", 3}, {"factor", 1.1}},
    {{"op", "undo"}},
};

TEST(Durability, TornLastRecordIsCutAtEveryByte) {
  TempDir dir;
  const fs::path pristine = dir.file("pristine");
  prepare(dir, pristine, {"torn"}, five_commands);
  const fs::path segment = pristine / "meshes" / "torn" / "log-00000000000000000000.jsonl";
  const std::string log = read_file(segment);
  ASSERT_EQ(std::count(log.begin(), log.end(), '\n'), 5);
  const std::size_t last_start = log.rfind('\n', log.size() - 2) + 1;
  // Every cut inside the last record (and one without its newline) recovers to revision 4.
  for (std::size_t cut = last_start; cut <= log.size(); ++cut) {
    const fs::path data = dir.file("cut-" + std::to_string(cut));
    fs::copy(pristine, data, fs::copy_options::recursive);
    fs::resize_file(data / "meshes" / "torn" / segment.filename(), cut);
    auto server = start(data);
    const json info = wait_ready(server->port(), "torn");
    const std::uint64_t expected = cut == log.size() ? 5 : 4;
    ASSERT_EQ(info["revision"], expected) << "cut at " << cut << ":\n" << server->log();
    EXPECT_FALSE(info.contains("recovered_at_revision"));
    if (cut != log.size() && cut != last_start) {
      EXPECT_NE(server->log().find("torn"), std::string::npos) << server->log();
    }
    // The cut is repaired: the next command is revision expected + 1, and the log replays.
    const HttpResult r = post(server->port(), "torn", {{"op", "reset"}});
    ASSERT_EQ(r.status, 200) << r.body;
    EXPECT_EQ(r.parsed()["revision"], expected + 1);
    EXPECT_EQ(history(server->port(), "torn").size(), expected + 1);
    fs::remove_all(data);
  }
}

// Twists in a row about one axis: the second takes the first's region and its record says so
// ("kept_region"), so a restart (after SIGKILL, no snapshot) and `deformd apply` of the log give
// the acknowledged positions. A log written before the rule (the same records without
// "kept_region") replays as it was made then: each twist finds its region anew.
TEST(Durability, TwistsInARowReplayAsTheyWereMadeWithOrWithoutTheKeptRegionRule) {
  TempDir dir;
  const fs::path data = dir.file("data");
  // A falloff band below the lower limit, turned by start_angle: a region found again on the
  // twisted mesh has other band weights, so the two rules give other positions.
  const json banded = {{"op", "twist"},        {"from", {0, 0, 0.5}}, {"to", {0, 0, 3.5}},
                       {"limits", {0.1, 0.9}}, {"falloff", 0.6},      {"start_angle", 0.4}};
  prepare(dir, data, {"rows"}, {});
  std::vector<float> acknowledged;
  std::string log_text;
  {
    auto server = start(data, {"--snapshot-commands", "100000"});
    ASSERT_EQ(wait_ready(server->port(), "rows")["state"], "ready") << server->log();
    for (const double angle : {0.7, 0.5, 0.3}) {
      json twist = banded;
      twist["end_angle"] = angle;
      ASSERT_EQ(post(server->port(), "rows", twist).status, 200);
    }
    acknowledged = server_positions(server->port(), "rows", dir);
    const std::vector<json> records = history(server->port(), "rows");
    ASSERT_EQ(records.size(), 3u);
    EXPECT_FALSE(records[0].contains("kept_region")) << records[0].dump();
    EXPECT_EQ(records[1].value("kept_region", false), true) << records[1].dump();
    EXPECT_EQ(records[2].value("kept_region", false), true) << records[2].dump();
    log_text = history_text(server->port(), "rows");
    kill(server->pid(), SIGKILL);
  }
  const std::string mesh_file = dir.file("rows.off");
  EXPECT_EQ(applied_positions(mesh_file, log_text, dir), acknowledged);
  const fs::path mesh_dir = data / "meshes" / "rows";
  const auto no_snapshots = [&] {
    for (const auto& entry : fs::directory_iterator(mesh_dir)) {
      if (entry.path().filename().string().rfind("snapshot-", 0) == 0) fs::remove(entry.path());
    }
  };
  no_snapshots();
  {
    auto server = start(data, {"--snapshot-commands", "100000"});
    ASSERT_EQ(wait_ready(server->port(), "rows")["revision"], 3) << server->log();
    EXPECT_EQ(server_positions(server->port(), "rows", dir), acknowledged);
    kill(server->pid(), SIGKILL);
  }

  // The log as a version without the rule wrote it: the same records, no "kept_region".
  std::string old_log;
  std::istringstream lines(log_text);
  for (std::string line; std::getline(lines, line);) {
    const auto record = protocol::decode_log_record(line);
    ASSERT_TRUE(record.ok()) << line;
    old_log += protocol::encode_log_record(record.value().revision, record.value().command,
                                           record.value().author);
  }
  ASSERT_EQ(old_log.find("kept_region"), std::string::npos);
  const std::vector<float> as_made = applied_positions(mesh_file, old_log, dir);
  EXPECT_NE(as_made, acknowledged) << "the rule changes these positions";
  write_file(mesh_dir / "log-00000000000000000000.jsonl", old_log);
  no_snapshots();
  auto server = start(data, {"--snapshot-commands", "100000"});
  ASSERT_EQ(wait_ready(server->port(), "rows")["revision"], 3) << server->log();
  EXPECT_EQ(server_positions(server->port(), "rows", dir), as_made);
  // A twist after the replay takes the region of the replayed one, as it would have live.
  json next = banded;
  next["end_angle"] = 0.2;
  ASSERT_EQ(post(server->port(), "rows", next).status, 200);
  EXPECT_EQ(history(server->port(), "rows").back().value("kept_region", false), true);
}

TEST(Durability, DamagedMiddleRecordStopsThatMeshOnlyAndSaysSo) {
  TempDir dir;
  const fs::path data = dir.file("data");
  prepare(dir, data, {"bad", "good"}, five_commands);
  const fs::path segment = data / "meshes" / "bad" / "log-00000000000000000000.jsonl";
  std::string log = read_file(segment);
  // Flip a byte inside the third record's numbers.
  std::size_t third = 0;
  for (int k = 0; k < 2; ++k) third = log.find('\n', third) + 1;
  log[third + 20] = static_cast<char>(log[third + 20] ^ 0x04);
  write_file(segment, log);

  // A mesh whose meta.json is garbage, and one whose log's first segment is gone: logged, and
  // neither stops the server nor the other meshes.
  fs::create_directories(data / "meshes" / "garbage");
  write_file(data / "meshes" / "garbage" / "meta.json", "{not json");
  fs::copy(data / "meshes" / "good", data / "meshes" / "nolog", fs::copy_options::recursive);
  {
    std::string meta = read_file(data / "meshes" / "nolog" / "meta.json");
    meta.replace(meta.find("\"good\""), 6, "\"nolog\"");
    write_file(data / "meshes" / "nolog" / "meta.json", meta);
    fs::remove(data / "meshes" / "nolog" / "log-00000000000000000000.jsonl");
  }

  auto server = start(data);
  EXPECT_EQ(mesh_info(server->port(), "garbage")["status"], 404);
  EXPECT_EQ(wait_ready(server->port(), "nolog")["state"], "failed") << server->log();
  EXPECT_NE(server->log().find("stored mesh garbage not served"), std::string::npos)
      << server->log();
  const json bad = wait_ready(server->port(), "bad");
  ASSERT_EQ(bad["state"], "ready") << server->log();
  EXPECT_EQ(bad["revision"], 2);
  EXPECT_EQ(bad["recovered_at_revision"], 2);
  EXPECT_NE(server->log().find("damaged record"), std::string::npos) << server->log();
  // The damaged segment is kept aside; the mesh's log now ends at the good records.
  EXPECT_TRUE(fs::is_directory(data / "meshes" / "bad" / "aside"));
  EXPECT_EQ(history(server->port(), "bad").size(), 2u);
  const json good = wait_ready(server->port(), "good");
  EXPECT_EQ(good["revision"], 5);
  EXPECT_FALSE(good.contains("recovered_at_revision"));
  // The recovered mesh takes commands again, and they are durable.
  ASSERT_EQ(post(server->port(), "bad", {{"op", "undo"}}).status, 200);
  kill(server->pid(), SIGKILL);
  server = start(data);
  EXPECT_EQ(wait_ready(server->port(), "bad")["revision"], 3);
}

TEST(Durability, RestartKeepsUndoAndRedoAndDeleteLeavesNoFiles) {
  TempDir dir;
  const fs::path data = dir.file("data");
  std::vector<float> after_twist, after_move;
  json entries_before;
  const auto entries = [](std::uint16_t port) {
    const HttpResult r = http_get(port, "/api/meshes/keep/entries");
    EXPECT_EQ(r.status, 200u) << r.body;
    return r.parsed();
  };
  {
    auto server = start(data);
    upload(server->port(), dir, "keep");
    ASSERT_EQ(post(server->port(), "keep", five_commands[1]).status, 200);
    after_twist = server_positions(server->port(), "keep", dir);
    ASSERT_EQ(post(server->port(), "keep", five_commands[0]).status, 200);
    after_move = server_positions(server->port(), "keep", dir);
    ASSERT_EQ(post(server->port(), "keep", {{"op", "undo"}}).status, 200);
    entries_before = entries(server->port());
    ASSERT_EQ(entries_before["undo"][0]["by"], "http") << entries_before.dump();
    // A clean stop (SIGTERM) is a restart as well as a crash is.
    EXPECT_EQ(server->terminate(SIGTERM), 0);
  }
  // What a crash can leave half made (an upload's directory before its rename, a snapshot's
  // temporary) is removed on start.
  fs::create_directories(data / "meshes" / ".new-half-1797439540-abcd");
  write_file(data / "meshes" / "keep" / "snapshot-00000000000000000009.bin.tmp-1797439540-abcd",
             "x");
  auto server = start(data);
  ASSERT_EQ(wait_ready(server->port(), "keep")["revision"], 3) << server->log();
  EXPECT_FALSE(fs::exists(data / "meshes" / ".new-half-1797439540-abcd"));
  EXPECT_FALSE(fs::exists(data / "meshes" / "keep" /
                          "snapshot-00000000000000000009.bin.tmp-1797439540-abcd"));
  EXPECT_EQ(server_positions(server->port(), "keep", dir), after_twist);
  // The history's entries, who made each included (the log's "by"), are as they were.
  EXPECT_EQ(entries(server->port()), entries_before);
  // Redo right after the restart gives the moved positions back, bit for bit; undo again.
  HttpResult r = post(server->port(), "keep", {{"op", "redo"}});
  ASSERT_EQ(r.status, 200) << r.body;
  EXPECT_EQ(server_positions(server->port(), "keep", dir), after_move);
  ASSERT_EQ(post(server->port(), "keep", {{"op", "undo"}}).status, 200);
  ASSERT_EQ(post(server->port(), "keep", {{"op", "undo"}}).status, 200);
  EXPECT_EQ(post(server->port(), "keep", {{"op", "undo"}}).status, 409);  // nothing left

  // The history download: JSON lines, a file name, replayable.
  const HttpResult h = http_request(server->port(), http::verb::get, "/api/meshes/keep/history");
  EXPECT_EQ(h.header("content-disposition"), "attachment; filename=\"keep-edits.jsonl\"");

  const fs::path mesh_dir = data / "meshes" / "keep";
  ASSERT_TRUE(fs::exists(mesh_dir));
  EXPECT_EQ(http_request(server->port(), http::verb::delete_, "/api/meshes/keep").status, 204);
  EXPECT_FALSE(fs::exists(mesh_dir));
  for (const auto& entry : fs::directory_iterator(data / "meshes")) {
    // The demo meshes stay; nothing of "keep" (nor a half-removed copy) does.
    EXPECT_EQ(entry.path().filename().string().find("keep"), std::string::npos)
        << "left behind: " << entry.path();
  }
  EXPECT_EQ(mesh_info(server->port(), "keep")["status"], 404);
  server->terminate(SIGTERM);
  server = start(data);
  EXPECT_EQ(mesh_info(server->port(), "keep")["status"], 404);
}

TEST(Durability, StorageFailureAcknowledgesNothingUnstoredAndKeepsServingReads) {
  TempDir dir;
  const fs::path data = dir.file("data");
  const std::string fault = dir.file("disk-full");
  auto server = start(data, {}, {"DEFORMD_TEST_STORAGE_FAULT=" + fault});
  const std::uint16_t port = server->port();
  upload(port, dir, "disk");
  ASSERT_EQ(post(port, "disk", five_commands[0]).status, 200);
  const std::vector<float> stored = server_positions(port, "disk", dir);

  write_file(fault, "");
  for (const json& c : five_commands) {
    const HttpResult r = post(port, "disk", c);
    EXPECT_EQ(r.status, 503) << r.body;
    EXPECT_EQ(r.parsed()["error"]["code"], "storage_failed");
  }
  WsClient ws(port);
  MeshView view;
  open_mesh(ws, view, "disk");
  const json reply = ws.request(five_commands[1]);
  EXPECT_EQ(reply["error"]["code"], "storage_failed") << reply.dump();
  // Reads still work and show the stored state.
  EXPECT_EQ(wait_ready(port, "disk")["revision"], 1);
  EXPECT_EQ(server_positions(port, "disk", dir), stored);
  // An upload is refused too, and leaves nothing.
  const HttpResult up = http_request(port, http::verb::put, "/api/meshes/other",
                                     read_file(write_small_pillar(dir, "o.off")), "model/x-off");
  EXPECT_EQ(up.status, 503) << up.body;
  EXPECT_EQ(mesh_info(port, "other")["status"], 404);
  EXPECT_FALSE(fs::exists(data / "meshes" / "other"));

  // The disk has room again: commands are stored and acknowledged.
  fs::remove(fault);
  HttpResult r = post(port, "disk", five_commands[1]);
  ASSERT_EQ(r.status, 200) << r.body;
  EXPECT_EQ(r.parsed()["revision"], 2);
  const std::vector<float> twisted = server_positions(port, "disk", dir);
  kill(server->pid(), SIGKILL);
  server = start(data);
  EXPECT_EQ(wait_ready(server->port(), "disk")["revision"], 2);
  EXPECT_EQ(server_positions(server->port(), "disk", dir), twisted);
  EXPECT_EQ(twisted, applied_positions((data / "meshes" / "disk" / "mesh.off").string(),
                                       history_text(server->port(), "disk"), dir));
}

TEST(Durability, WeightsCacheIsUsedAndRebuiltWhenDamaged) {
  TempDir dir;
  const fs::path data = dir.file("data");
  prepare(dir, data, {"cache"}, five_commands);
  {
    auto server = start(data);
    EXPECT_EQ(wait_ready(server->port(), "cache")["revision"], 5);
    // (A demo mesh killed before its first precompute ended may precompute; "cache" does not.)
    std::istringstream lines(server->log());
    for (std::string line; std::getline(lines, line);) {
      EXPECT_FALSE(line.rfind("deformd: mesh cache: ", 0) == 0 &&
                   line.find("precomputing") != std::string::npos)
          << line;
    }
    kill(server->pid(), SIGKILL);
  }
  const fs::path cache = data / "meshes" / "cache" / "model.bin";
  std::string bytes = read_file(cache);
  bytes[bytes.size() / 2] = static_cast<char>(bytes[bytes.size() / 2] ^ 0x10);
  write_file(cache, bytes);
  auto server = start(data);
  EXPECT_EQ(wait_ready(server->port(), "cache")["revision"], 5) << server->log();
  EXPECT_NE(server->log().find("checksum mismatch; precomputing"), std::string::npos)
      << server->log();
}

}  // namespace
}  // namespace deformd::test
