// `deformd serve` over WebSocket: session messages, edits checked against the offline tool,
// broadcasts between clients, late joiners, and a slow client that must not stall a fast one.

#include <cstdlib>
#include <fstream>

#include "server_harness.hpp"

namespace deformd::test {
namespace {

const std::vector<std::string> small_model{"--inner", "16", "--outer", "32"};

class WsTest : public ::testing::Test {
 protected:
  void SetUp() override {
    pillar_ = write_small_pillar(dir_);
    std::vector<std::string> args{"--mesh", pillar_};
    args.insert(args.end(), small_model.begin(), small_model.end());
    server_ = std::make_unique<ServerProcess>(args);
    ASSERT_TRUE(server_->wait_for_line("mesh pillar ready")) << server_->log();
  }

  TempDir dir_;
  std::string pillar_;
  std::unique_ptr<ServerProcess> server_;
};

TEST_F(WsTest, HelloListOpenClose) {
  WsClient client(server_->port());
  const json hello = client.request({{"op", "hello"}, {"version", 1}, {"id", 1}});
  EXPECT_EQ(hello["op"], "hello");
  EXPECT_EQ(hello["version"], 1);
  EXPECT_EQ(hello["id"], 1);
  EXPECT_EQ(hello["server"].get<std::string>().rfind("deformd ", 0), 0u);
  EXPECT_TRUE(hello["limits"].contains("max_message_bytes"));

  const json list = client.request({{"op", "list"}, {"id", "l"}});
  ASSERT_EQ(list["meshes"].size(), 1u);
  EXPECT_EQ(list["meshes"][0]["id"], "pillar");
  EXPECT_EQ(list["meshes"][0]["state"], "ready");

  MeshView view;
  const json metadata = open_mesh(client, view, "pillar");
  const Mesh rest = read_mesh(pillar_);
  EXPECT_EQ(metadata["vertices"], rest.vertex_count());
  EXPECT_EQ(metadata["faces"], rest.face_count());
  EXPECT_EQ(metadata["revision"], 0);
  EXPECT_EQ(view.positions, rest.positions);
  EXPECT_EQ(view.triangles, rest.triangles);
  const json& points = metadata["control_points"];
  ASSERT_GT(points.size(), 2u);
  EXPECT_EQ(points.back()["kind"], "master");
  for (std::size_t j = 0; j < points.size(); ++j) {
    EXPECT_EQ(points[j]["id"], j);
    EXPECT_EQ(points[j]["position"], points[j]["rest_position"]);
    EXPECT_GT(points[j]["radius"].get<double>(), 0);
  }

  const json closed = client.request({{"op", "close"}});
  EXPECT_EQ(closed["ok"], true);
  EXPECT_EQ(closed["mesh"], "pillar");
  // With the mesh closed, a command needs a mesh.
  const json no_mesh = client.request({{"op", "undo"}, {"id", 9}});
  EXPECT_EQ(no_mesh["error"]["code"], "no_mesh_open");
  EXPECT_EQ(no_mesh["id"], 9);
}

TEST_F(WsTest, EditsMatchTheOfflineToolBitForBit) {
  WsClient client(server_->port());
  MeshView view;
  const json metadata = open_mesh(client, view, "pillar");
  const json& points = metadata["control_points"];
  // An inner point near the middle, and the pillar's axis for the twist.
  const std::uint32_t inner = points[points.size() / 4]["id"];
  const std::vector<json> commands{
      {{"op", "move"}, {"points", {{{"id", inner}, {"by", {0.05, -0.1, 0.2}}}}}},
      {{"op", "twist"}, {"from", {0, 0, 0.5}}, {"to", {0, 0, 3.5}}, {"angle", 1.2}},
      {{"op", "move"}, {"points", {{{"id", inner}, {"to", {0.0, 0.1, 1.0}}}}}},
      {{"op", "undo"}},
      {{"op", "rotate"}, {"id", inner}, {"axis", {0, 1, 0}}, {"angle", 0.3}},
      // Several points at once, about a pivot.
      {{"op", "rotate"},
       {"points", {inner, inner + 1, 0}},
       {"axis", {1, 0, 1}},
       {"angle", -0.4},
       {"pivot", {0.1, 0.2, 2.0}}},
      {{"op", "scale"}, {"points", {inner + 1, inner}}, {"factor", {1.25, 1, 0.8}}},
  };
  std::ofstream file(dir_.file("commands.jsonl"));
  std::uint64_t revision = 0;
  for (std::size_t k = 0; k < commands.size(); ++k) {
    json request = commands[k];
    if (request["op"] != "rotate") request["id"] = k;
    const json reply = command(client, view, request);
    ASSERT_EQ(reply.value("ok", false), true) << reply.dump();
    if (request["op"] != "rotate") {
      EXPECT_EQ(reply["id"], k);
    }
    EXPECT_EQ(reply["revision"], ++revision);
    EXPECT_EQ(reply["mesh"], "pillar");
    file << commands[k].dump() << '\n';
  }
  file.close();
  const std::string out = dir_.file("offline.ply");
  std::string cmd = std::string(DEFORMD_BINARY) + " apply " + pillar_ + " --commands " +
                    dir_.file("commands.jsonl") + " --out " + out;
  for (const auto& a : small_model) cmd += " " + a;
  ASSERT_EQ(std::system((cmd + " > /dev/null").c_str()), 0) << cmd;
  const std::vector<float> offline = read_positions(out);
  ASSERT_EQ(offline.size(), view.positions.size());
  std::size_t differing = 0;
  for (std::size_t i = 0; i < offline.size(); ++i) differing += offline[i] != view.positions[i];
  EXPECT_EQ(differing, 0u) << "positions differ from `deformd apply` (binary PLY, exact floats)";
  // The HTTP export is the same state.
  const HttpResult exported = http_get(server_->port(), "/api/meshes/pillar/mesh?format=ply");
  ASSERT_EQ(exported.status, 200u);
  std::ofstream(dir_.file("exported.ply"), std::ios::binary) << exported.body;
  EXPECT_EQ(read_positions(dir_.file("exported.ply")), view.positions);
}

TEST_F(WsTest, TwoClientsSeeEachOthersEditsAndALateJoinerGetsTheCurrentState) {
  WsClient a(server_->port());
  WsClient b(server_->port(), "/ws?mesh=pillar");
  const std::string b_session = b.request({{"op", "hello"}})["session"];
  MeshView va, vb;
  open_mesh(a, va, "pillar");
  const json b_open = b.request({{"op", "open"}});  // the URL names the mesh
  ASSERT_EQ(b_open["mesh"], "pillar");
  b.read_json();
  for (int k = 0; k < 2; ++k) vb.apply(b.read()->data);

  // a edits: b receives update + the same frame.
  const json reply =
      command(a, va, {{"op", "move"}, {"points", {{{"id", 3}, {"by", {0, 0, 0.3}}}}}});
  ASSERT_EQ(reply["ok"], true);
  const json update = b.read_json();
  EXPECT_EQ(update["op"], "update");
  EXPECT_EQ(update["revision"], 1);
  EXPECT_EQ(update["command"], "move");
  EXPECT_EQ(update["points"], reply["points"]);
  vb.apply(b.read()->data);
  EXPECT_EQ(vb.positions, va.positions);

  // b edits: a receives it, by b's session.
  ASSERT_EQ(
      command(b, vb,
              {{"op", "twist"}, {"from", {0, 0, 0}}, {"to", {0, 0, 4}}, {"angle", 0.8}})["ok"],
      true);
  const json update_a = a.read_json();
  EXPECT_EQ(update_a["by"], b_session);
  va.apply(a.read()->data);
  EXPECT_EQ(va.positions, vb.positions);
  EXPECT_EQ(va.revision, 2u);

  // HTTP edits reach both, by "http".
  const HttpResult http = http_request(server_->port(), http::verb::post,
                                       "/api/meshes/pillar/commands", R"({"op":"undo","id":"u"})");
  ASSERT_EQ(http.status, 200u) << http.body;
  EXPECT_EQ(http.parsed()["revision"], 3);
  for (auto* pair : {&a, &b}) {
    const json u = pair->read_json();
    EXPECT_EQ(u["by"], "http");
  }
  va.apply(a.read()->data);
  vb.apply(b.read()->data);
  EXPECT_EQ(va.positions, vb.positions);

  // A late joiner starts at the current state and revision.
  WsClient c(server_->port());
  MeshView vc;
  const json metadata = open_mesh(c, vc, "pillar");
  EXPECT_EQ(metadata["revision"], 3);
  EXPECT_EQ(vc.revision, 3u);
  EXPECT_EQ(vc.positions, va.positions);

  // A connection bound to a mesh by its URL cannot name another.
  const json mismatch = b.request({{"op", "open"}, {"mesh", "other"}});
  EXPECT_EQ(mismatch["error"]["code"], "mesh_mismatch");
}

// PROTOCOL.md 1.2, History entries: one history shared by the mesh's editors; an undo names the
// entry it took back (whoever made it), the others' update says so, GET .../entries lists both
// stacks with their authors; a gesture and a reset are one entry each.
TEST_F(WsTest, UndoNamesTheEntryItTookBackAndItsAuthor) {
  WsClient a(server_->port());
  WsClient b(server_->port());
  const std::string a_session = a.request({{"op", "hello"}})["session"];
  const std::string b_session = b.request({{"op", "hello"}})["session"];
  MeshView va, vb;
  open_mesh(a, va, "pillar");
  open_mesh(b, vb, "pillar");
  const auto entries = [&] {
    const HttpResult got = http_get(server_->port(), "/api/meshes/pillar/entries");
    EXPECT_EQ(got.status, 200u) << got.body;
    return got.parsed();
  };
  const auto entry = [](std::uint64_t revision, const char* op, int commands, const json& by) {
    return json{{"revision", revision}, {"op", op}, {"commands", commands}, {"by", by}};
  };
  EXPECT_EQ(
      entries(),
      (json{
          {"mesh", "pillar"}, {"revision", 0}, {"undo", json::array()}, {"redo", json::array()}}));

  ASSERT_EQ(command(a, va, {{"op", "move"}, {"points", {{{"id", 3}, {"by", {0, 0, 0.3}}}}}})["ok"],
            true);  // 1
  b.read_json();    // a's update
  vb.apply(b.read()->data);
  ASSERT_EQ(
      command(b, vb,
              {{"op", "twist"}, {"from", {0, 0, 0}}, {"to", {0, 0, 4}}, {"angle", 0.8}})["ok"],
      true);  // 2
  a.read_json();
  va.apply(a.read()->data);
  json got = entries();
  EXPECT_EQ(got["revision"], 2);
  EXPECT_EQ(got["undo"], (json{entry(1, "move", 1, a_session), entry(2, "twist", 1, b_session)}));

  // a's undo takes back b's twist, and says so; b's update says so too.
  const json undo = command(a, va, {{"op", "undo"}, {"id", "u"}});  // 3
  ASSERT_EQ(undo["ok"], true) << undo.dump();
  EXPECT_EQ(undo["undone"], entry(2, "twist", 1, b_session));
  const json update = b.read_json();
  EXPECT_EQ(update["op"], "update");
  EXPECT_EQ(update["by"], a_session);
  EXPECT_EQ(update["undone"], json::array({entry(2, "twist", 1, b_session)}));
  EXPECT_FALSE(update.contains("redone"));
  vb.apply(b.read()->data);
  got = entries();
  EXPECT_EQ(got["revision"], 3);
  EXPECT_EQ(got["undo"], json::array({entry(1, "move", 1, a_session)}));
  EXPECT_EQ(got["redo"], json::array({entry(2, "twist", 1, b_session)}));

  // Redo over HTTP: the same fields in its reply and in both updates.
  const HttpResult redo = http_request(server_->port(), http::verb::post,
                                       "/api/meshes/pillar/commands", R"({"op":"redo"})");
  ASSERT_EQ(redo.status, 200u) << redo.body;
  EXPECT_EQ(redo.parsed()["redone"], entry(2, "twist", 1, b_session));
  for (auto* client : {&a, &b}) {
    const json u = client->read_json();
    EXPECT_EQ(u["redone"], json::array({entry(2, "twist", 1, b_session)}));
    EXPECT_FALSE(u.contains("undone"));
  }
  va.apply(a.read()->data);
  vb.apply(b.read()->data);

  // A gesture of three commands and a reset (over HTTP): one entry each.
  for (int k = 1; k <= 3; ++k) {
    ASSERT_EQ(command(b, vb,
                      {{"op", "move"},
                       {"points", {{{"id", 2}, {"to", {0.1 * k, 0, 1}}}}},
                       {"gesture", "drag-1"}})["ok"],
              true);  // 5, 6, 7
    a.read_json();
    va.apply(a.read()->data);
  }
  ASSERT_EQ(http_request(server_->port(), http::verb::post, "/api/meshes/pillar/commands",
                         R"({"op":"reset"})")
                .status,
            200u);  // 8
  got = entries();
  EXPECT_EQ(got["revision"], 8);
  EXPECT_EQ(got["undo"], (json{entry(1, "move", 1, a_session), entry(2, "twist", 1, b_session),
                               entry(7, "move", 3, b_session), entry(8, "reset", 1, "http")}));
  EXPECT_EQ(got["redo"], json::array());
  EXPECT_EQ(http_get(server_->port(), "/api/meshes/nothing/entries").status, 404u);
}

/// The next presence push `client` receives (other messages are skipped); null after 5 s.
json next_presence(WsClient& client) {
  const auto until = std::chrono::steady_clock::now() + 5s;
  while (std::chrono::steady_clock::now() < until) {
    const auto m = client.read(1s);
    if (!m || m->binary) continue;
    const json message = json::parse(m->data);
    if (message.value("type", message.value("op", "")) == "presence") return message;
  }
  ADD_FAILURE() << "no presence push within 5 s";
  return nullptr;
}

json who(const std::string& session, const json& name) {
  return {{"session", session}, {"name", name}, {"role", "edit"}};
}

// PROTOCOL.md 1.3: a connection whose hello asked for presence is told who has its mesh open,
// by name, on every open, close, rename and disconnection; the others never see such a push.
TEST_F(WsTest, PresenceListsWhoHasTheMeshOpenToTheConnectionsThatAskedForIt) {
  WsClient a(server_->port()), c(server_->port());
  auto b = std::make_unique<WsClient>(server_->port());
  const json a_hello =
      a.request({{"op", "hello"}, {"version", 2}, {"name", "Ann"}, {"presence", true}});
  ASSERT_EQ(a_hello["type"], "reply") << a_hello.dump();
  const std::string sa = a_hello["session"];
  const std::string sb =
      b->request({{"op", "hello"}, {"name", "Bob"}, {"presence", true}})["session"];
  const std::string sc = c.request({{"op", "hello"}})["session"];
  MeshView va, vb, vc;

  open_mesh(a, va, "pillar");
  EXPECT_EQ(next_presence(a), (json{{"type", "presence"},
                                    {"mesh", "pillar"},
                                    {"sessions", json::array({who(sa, "Ann")})}}));
  open_mesh(*b, vb, "pillar");
  // Version 1 names the push by "op".
  const json both = json::array({who(sa, "Ann"), who(sb, "Bob")});
  EXPECT_EQ(next_presence(*b), (json{{"op", "presence"}, {"mesh", "pillar"}, {"sessions", both}}));
  EXPECT_EQ(next_presence(a)["sessions"], both);

  open_mesh(c, vc, "pillar");
  const json three = json::array({who(sa, "Ann"), who(sb, "Bob"), who(sc, nullptr)});
  EXPECT_EQ(next_presence(a)["sessions"], three);
  EXPECT_EQ(next_presence(*b)["sessions"], three);

  // A rename reaches the others (and the renamed); a hello without a name keeps it.
  EXPECT_EQ(b->request({{"op", "hello"}, {"name", "Robert"}})["op"], "hello");
  const json renamed = json::array({who(sa, "Ann"), who(sb, "Robert"), who(sc, nullptr)});
  EXPECT_EQ(next_presence(a)["sessions"], renamed);
  EXPECT_EQ(next_presence(*b)["sessions"], renamed);
  EXPECT_EQ(b->request({{"op", "hello"}})["op"], "hello");

  // c never asked: the next message after all this is the reply to its own request.
  EXPECT_EQ(c.request({{"op", "list"}, {"id", "l"}})["id"], "l");

  // A close and a dropped connection both leave the list.
  EXPECT_EQ(c.request({{"op", "close"}})["ok"], true);
  const json without_c = json::array({who(sa, "Ann"), who(sb, "Robert")});
  EXPECT_EQ(next_presence(a)["sessions"], without_c);
  EXPECT_EQ(next_presence(*b)["sessions"], without_c);
  b.reset();
  EXPECT_EQ(next_presence(a)["sessions"], json::array({who(sa, "Ann")}));

  // presence false: no more pushes.
  EXPECT_EQ(a.request({{"op", "hello"}, {"presence", false}})["type"], "reply");
  open_mesh(c, vc, "pillar");
  EXPECT_EQ(a.request({{"op", "list"}, {"id", "after"}})["id"], "after");

  // A wrong type is refused.
  EXPECT_EQ(c.request({{"op", "hello"}, {"presence", 1}})["error"]["code"], "bad_argument");
}

// PROTOCOL.md section 0: a connection that says hello with version 2 gets "type" on every
// message, names control points by "point" and has every update carry its commands; a version 1
// connection on the same mesh meanwhile gets the version 1 shapes.
TEST_F(WsTest, VersionTwoTypesEveryMessageAndUpdatesCarryAReplayableLog) {
  WsClient editor(server_->port());
  WsClient watcher(server_->port());
  WsClient old_client(server_->port());
  const json hello = editor.request({{"op", "hello"}, {"version", 2}, {"id", "h"}});
  EXPECT_EQ(hello["type"], "reply");
  EXPECT_EQ(hello["op"], "hello");
  EXPECT_EQ(hello["id"], "h");
  EXPECT_EQ(hello["version"], 2);
  EXPECT_EQ(hello["versions"], json::array({1, 2}));
  EXPECT_FALSE(hello.contains("deprecated"));
  ASSERT_EQ(watcher.request({{"op", "hello"}, {"version", 2}})["version"], 2);
  const json old_hello = old_client.request({{"op", "hello"}});
  EXPECT_EQ(old_hello["version"], 1);
  EXPECT_FALSE(old_hello.contains("type"));
  EXPECT_NE(old_hello.value("deprecated", "").find("2027-12-31"), std::string::npos);

  MeshView ve, vw, vo;
  const json metadata = open_mesh(editor, ve, "pillar");
  EXPECT_FALSE(metadata.contains("op"));
  const json& points = metadata["control_points"];
  for (std::size_t j = 0; j < points.size(); ++j) {
    EXPECT_EQ(points[j]["point"], j);
    EXPECT_FALSE(points[j].contains("id"));
  }
  open_mesh(watcher, vw, "pillar");
  const json old_metadata = open_mesh(old_client, vo, "pillar");
  EXPECT_EQ(old_metadata["op"], "metadata");
  EXPECT_EQ(old_metadata["control_points"][0]["id"], 0);

  const std::uint32_t inner = points[points.size() / 4]["point"];
  const std::vector<json> commands{
      {{"op", "move"}, {"points", {{{"point", inner}, {"by", {0.05, -0.1, 0.2}}}}}, {"id", 0}},
      {{"op", "rotate"}, {"point", inner}, {"axis", {0, 1, 0}}, {"angle", 0.3}, {"id", "r"}},
      {{"op", "scale"}, {"point", inner}, {"factor", {1.1, 1, 0.9}}, {"id", 2}},
      {{"op", "twist"},
       {"from", {0, 0, 0.5}},
       {"to", {0, 0, 3.5}},
       {"angle", 0.4},
       {"gesture", "t"},
       {"id", 3}},
      {{"op", "twist"},
       {"from", {0, 0, 0.5}},
       {"to", {0, 0, 3.5}},
       {"angle", 0.9},
       {"gesture", "t"},
       {"id", 4}},
      {{"op", "undo"}, {"id", 5}},
      {{"op", "move"}, {"points", {{{"point", inner}, {"to", {0.0, 0.1, 1.0}}}}}, {"id", 6}},
      {{"op", "rotate"},
       {"points", {0, inner}},
       {"axis", {0, 0, 1}},
       {"angle", 0.7},
       {"pivot", {0.5, 0.5, 2}},
       {"id", 7}},
      {{"op", "scale"}, {"points", {inner, 1}}, {"factor", 1.2}, {"pivot", {0, 0, 1}}, {"id", 8}},
  };
  std::ofstream log(dir_.file("watched.jsonl"));
  std::uint64_t revision = 0;
  for (const json& c : commands) {
    const json reply = command(editor, ve, c);
    ASSERT_EQ(reply["type"], "reply") << reply.dump();
    EXPECT_EQ(reply["id"], c["id"]);  // rotate and scale too
    EXPECT_EQ(reply["op"], c["op"]);
    EXPECT_EQ(reply["revision"], ++revision);
    for (const json& p : reply["points"]) {
      EXPECT_TRUE(p.contains("point") && !p.contains("id")) << p.dump();
    }
    if (c.contains("pivot")) {
      // Every named point's pose changed (its position too: it turned about the pivot), one
      // revision for all; the update's log names them as the command did.
      EXPECT_EQ(reply["points"].size(), c["points"].size()) << reply.dump();
    }
    const json update = watcher.read_json();
    ASSERT_EQ(update["type"], "update") << update.dump();
    EXPECT_FALSE(update.contains("op"));
    EXPECT_EQ(update["points"], reply["points"]);
    ASSERT_EQ(update["commands"].size(), update["revision"].get<std::uint64_t>() -
                                             update["base_revision"].get<std::uint64_t>());
    for (const json& applied : update["commands"]) {
      EXPECT_FALSE(applied.contains("id"));
      log << applied.dump() << '\n';
    }
    if (c.contains("pivot")) {
      ASSERT_EQ(update["commands"].size(), 1u);
      EXPECT_EQ(update["commands"][0]["points"], c["points"]);
      EXPECT_EQ(update["commands"][0]["pivot"], c["pivot"]);
    }
    vw.apply(watcher.read()->data);
    const json old_update = old_client.read_json();
    EXPECT_EQ(old_update["op"], "update");
    EXPECT_FALSE(old_update.contains("type"));
    EXPECT_EQ(old_update["command"], c["op"]);
    EXPECT_EQ(old_update["commands"], 1);
    if (!old_update["points"].empty()) {
      EXPECT_TRUE(old_update["points"][0].contains("id"));
      EXPECT_FALSE(old_update["points"][0].contains("point"));
    }
    vo.apply(old_client.read()->data);
  }
  log.close();
  EXPECT_EQ(vw.positions, ve.positions);
  EXPECT_EQ(vo.positions, ve.positions);

  // What the watcher recorded replays to the same positions, bit for bit.
  const std::string out = dir_.file("watched.ply");
  std::string cmd = std::string(DEFORMD_BINARY) + " apply " + pillar_ + " --commands " +
                    dir_.file("watched.jsonl") + " --out " + out;
  for (const auto& a : small_model) cmd += " " + a;
  ASSERT_EQ(std::system((cmd + " > /dev/null").c_str()), 0) << cmd;
  EXPECT_EQ(read_positions(out), ve.positions);

  // Errors are typed and carry the request id; version 2 reads no control point from "id".
  const json error =
      editor.request({{"op", "move"}, {"points", {{{"id", inner}, {"by", {0, 0, 0}}}}}, {"id", 7}});
  EXPECT_EQ(error["type"], "error");
  EXPECT_EQ(error["id"], 7);
  EXPECT_EQ(error["error"]["code"], "bad_argument");
  const json old_error = old_client.request({{"op", "scale"}, {"id", 99999}, {"factor", 2}});
  EXPECT_EQ(old_error["error"]["code"], "unknown_control_point");
  EXPECT_FALSE(old_error.contains("type"));
  // The version 1 "id" of a scale names the point: no request id.
  EXPECT_TRUE(!old_error.contains("id") || old_error.at("id").is_null()) << old_error.dump();

  // The HTTP API gains "type" and both names of a point.
  const HttpResult http =
      http_request(server_->port(), http::verb::post, "/api/meshes/pillar/commands",
                   json{{"op", "scale"}, {"point", inner}, {"factor", 1.5}, {"id", "x"}}.dump());
  ASSERT_EQ(http.status, 200u) << http.body;
  EXPECT_EQ(http.parsed()["type"], "reply");
  EXPECT_EQ(http.parsed()["id"], "x");
  EXPECT_EQ(http.parsed()["points"][0]["point"], inner);
  EXPECT_EQ(http.parsed()["points"][0]["id"], inner);
  const json update = watcher.read_json();
  EXPECT_EQ(update["by"], "http");
  EXPECT_EQ(update["commands"][0]["op"], "scale");
  EXPECT_EQ(update["commands"][0]["point"], inner);
}

// PROTOCOL.md 1.2, Compact frames: a connection whose hello asked gets a gesture's later steps as
// COMPACT frames (offsets from the exact positions of the gesture's first step, within half a
// step of the server's), then, when the gesture settles or another command ends it, the exact
// positions, bit for bit. Others, and a connection that opened during the gesture, get exact
// frames throughout.
TEST(WsCompact, GesturesStreamCompactFramesThenSettleExactly) {
  TempDir dir;
  ServerProcess server({"--mesh", write_small_pillar(dir), "--inner", "16", "--outer", "32",
                        "--compact-from-vertices", "1"});
  ASSERT_TRUE(server.wait_for_line("mesh pillar ready")) << server.log();
  WsClient a(server.port()), w(server.port());
  ASSERT_EQ(a.request({{"op", "hello"}, {"compact", true}})["op"], "hello");
  EXPECT_EQ(a.request({{"op", "hello"}, {"compact", 1}})["error"]["code"], "bad_argument");
  MeshView va, vw;
  open_mesh(a, va, "pillar");
  open_mesh(w, vw, "pillar");
  const auto twist = [](double angle, const char* gesture) {
    json t = {{"op", "twist"}, {"from", {0, 0, 0}}, {"to", {0, 0, 4}}, {"angle", angle}};
    if (gesture) t["gesture"] = gesture;
    return t;
  };
  // The watcher's update and exact frame of each of a's commands.
  const auto watch = [&] {
    EXPECT_EQ(w.read_json()["op"], "update");
    const auto m = w.read();
    ASSERT_TRUE(m && m->binary);
    vw.apply(m->data);
    EXPECT_EQ(vw.compact_frames, 0u);
  };

  // The gesture's first step is exact, the next ones COMPACT from it.
  ASSERT_EQ(command(a, va, twist(0.3, "g"))["ok"], true);
  watch();
  EXPECT_EQ(va.compact_frames, 0u);
  EXPECT_EQ(va.positions, vw.positions);
  for (const double angle : {0.6, 0.9}) {
    const json reply = a.request(twist(angle, "g"));
    ASSERT_EQ(reply["ok"], true) << reply.dump();
    const auto m = a.read();
    ASSERT_TRUE(m && m->binary);
    const auto frame = protocol::decode_frame(m->data);
    ASSERT_TRUE(frame.ok()) << frame.error().message;
    ASSERT_EQ(frame.value().type, protocol::FrameType::compact);
    EXPECT_EQ(frame.value().base_revision, 1u);
    EXPECT_EQ(frame.value().revision, reply["revision"].get<std::uint64_t>());
    va.apply(m->data);
    watch();
    ASSERT_EQ(va.revision, vw.revision);
    EXPECT_NE(va.positions, vw.positions);  // approximate...
    double worst = 0;
    for (std::size_t i = 0; i < va.positions.size(); ++i) {
      const double bound = 0.5 * frame.value().compact.step[i % 3] * 1.0001 + 1e-6;
      worst = std::max(worst, std::fabs(va.positions[i] - vw.positions[i]) / bound);
    }
    EXPECT_LE(worst, 1.0) << "...within half a step of the exact positions";
  }
  EXPECT_EQ(va.compact_frames, 2u);
  // Nothing more for a while: the gesture settles with the exact positions of revision 3.
  const auto settled = a.read(2s);
  ASSERT_TRUE(settled && settled->binary);
  va.apply(settled->data);
  EXPECT_EQ(va.exact_revision, 3u);
  EXPECT_EQ(va.positions, vw.positions);
  EXPECT_EQ(va.positions, downloaded_positions(server.port(), "pillar"));

  // Another command ends a gesture: its frame brings the exact positions since the base.
  ASSERT_EQ(command(a, va, twist(-0.4, "h"))["ok"], true);
  watch();
  ASSERT_EQ(command(a, va, twist(-0.8, "h"))["ok"], true);
  // The epoch's base copy is part of what the mesh holds (and of its budget) while it lasts.
  const auto compact_base = [&] {
    const std::string metrics = http_get(server.port(), "/metrics").body;
    const auto part = [&](const std::string& name) {
      return metric_value(metrics,
                          "deformd_mesh_memory_bytes{mesh=\"pillar\",part=\"" + name + "\"}");
    };
    EXPECT_EQ(metric_value(metrics, "deformd_memory_budget_used_bytes{use=\"meshes\"}"),
              part("total") - part("history"))
        << metrics;
    return part("compact_base");
  };
  EXPECT_EQ(compact_base(), 4.0 * static_cast<double>(va.positions.size()));
  watch();
  EXPECT_EQ(va.compact_frames, 3u);
  // c opens during the gesture: it gets exact frames, as does a connection that did not ask.
  WsClient c(server.port());
  ASSERT_EQ(c.request({{"op", "hello"}, {"compact", true}})["op"], "hello");
  MeshView vc;
  open_mesh(c, vc, "pillar");
  ASSERT_EQ(command(a, va, twist(-1.2, "h"))["ok"], true);
  watch();
  EXPECT_EQ(c.read_json()["op"], "update");
  vc.apply(c.read()->data);
  EXPECT_EQ(vc.compact_frames, 0u);
  EXPECT_EQ(vc.positions, vw.positions);
  EXPECT_EQ(va.compact_frames, 4u);
  const json move = {{"op", "move"}, {"points", {{{"id", 3}, {"by", {0, 0, 0.2}}}}}};
  ASSERT_EQ(command(a, va, move)["ok"], true);
  watch();
  EXPECT_EQ(c.read_json()["op"], "update");
  vc.apply(c.read()->data);
  EXPECT_EQ(va.compact_frames, 4u);
  EXPECT_EQ(va.exact_revision, 7u);
  EXPECT_EQ(va.positions, vw.positions);
  EXPECT_EQ(vc.positions, vw.positions);
  // The epoch ended with that frame: no settle frame follows.
  EXPECT_EQ(a.request({{"op", "list"}, {"id", "after"}})["id"], "after");
  EXPECT_EQ(compact_base(), 0);
}

// A COMPACT client that falls behind is caught up with STATE + exact POSITIONS as any other.
TEST(WsCompact, ASlowCompactClientIsCaughtUpExactly) {
  TempDir dir;
  SphereOptions sphere;
  sphere.subdivisions = 5;  // 10242 vertices
  const std::string path = dir.file("sphere.off");
  write_mesh(make_sphere(sphere), path);
  ServerProcess server({"--mesh", path, "--inner", "8", "--outer", "16", "--max-send-queue-bytes",
                        "262144", "--max-lag-ms", "50"});
  ASSERT_TRUE(server.wait_for_line("mesh sphere ready", 20s)) << server.log();
  WsClient slow(server.port(), "/ws", 4096);
  ASSERT_EQ(slow.request({{"op", "hello"}, {"compact", true}})["op"], "hello");
  MeshView slow_view;
  const json metadata = open_mesh(slow, slow_view, "sphere");
  const std::uint32_t master = metadata["control_points"].back()["id"];
  WsClient fast(server.port());
  ASSERT_EQ(fast.request({{"op", "hello"}, {"compact", true}})["op"], "hello");
  MeshView fast_view;
  open_mesh(fast, fast_view, "sphere");
  // A drag of the master point moves every vertex: a gesture of COMPACT frames.
  constexpr int commands = 150;
  for (int k = 1; k <= commands; ++k) {
    const json reply = command(fast, fast_view,
                               {{"op", "move"},
                                {"points", {{{"id", master}, {"to", {0.001 * k, 0, 0.002 * k}}}}},
                                {"gesture", "drag"}});
    ASSERT_EQ(reply["ok"], true) << reply.dump();
  }
  EXPECT_GT(fast_view.compact_frames, 100u);
  // The fast client's gesture settles; the slow one catches up.
  const auto settled = fast.read(2s);
  ASSERT_TRUE(settled && settled->binary);
  fast_view.apply(settled->data);
  const auto deadline = std::chrono::steady_clock::now() + 15s;
  bool saw_state = false;
  while ((slow_view.revision < static_cast<std::uint64_t>(commands) ||
          slow_view.exact_revision < slow_view.revision) &&
         std::chrono::steady_clock::now() < deadline) {
    auto m = slow.read(5s);
    ASSERT_TRUE(m.has_value()) << "the slow client stopped at revision " << slow_view.revision;
    if (m->binary) {
      slow_view.apply(m->data);
    } else {
      saw_state = saw_state || m->parsed()["op"] == "state";
    }
  }
  EXPECT_TRUE(saw_state) << "the slow client should have been sent a coalesced STATE";
  EXPECT_EQ(slow_view.exact_revision, static_cast<std::uint64_t>(commands));
  EXPECT_EQ(slow_view.positions, fast_view.positions);
  EXPECT_EQ(fast_view.positions, downloaded_positions(server.port(), "sphere"));
}

TEST(WsSlowClient, DoesNotStallAFastClientAndEndsWithTheServersState) {
  TempDir dir;
  SphereOptions sphere;
  sphere.subdivisions = 5;  // 10242 vertices: a full frame is 123 KB
  const std::string path = dir.file("sphere.off");
  write_mesh(make_sphere(sphere), path);
  ServerProcess server(
      {"--mesh", path, "--inner", "8", "--outer", "16", "--max-send-queue-bytes", "262144"});
  ASSERT_TRUE(server.wait_for_line("mesh sphere ready", 20s)) << server.log();

  WsClient slow(server.port(), "/ws", 4096);
  MeshView slow_view;
  const json metadata = open_mesh(slow, slow_view, "sphere");
  const std::uint32_t master = metadata["control_points"].back()["id"];

  WsClient fast(server.port());
  MeshView fast_view;
  open_mesh(fast, fast_view, "sphere");
  // Each move of the master point changes every vertex: a full frame to every client. The slow
  // client reads nothing meanwhile.
  constexpr int commands = 120;
  const auto start = std::chrono::steady_clock::now();
  for (int k = 0; k < commands; ++k) {
    const json reply = command(
        fast, fast_view, {{"op", "move"}, {"points", {{{"id", master}, {"by", {0, 0, 0.001}}}}}});
    ASSERT_EQ(reply["ok"], true) << reply.dump();
  }
  const double fast_seconds =
      std::chrono::duration<double>(std::chrono::steady_clock::now() - start).count();
  EXPECT_LT(fast_seconds, 15.0) << "the fast client was held up";
  const std::string metrics = http_get(server.port(), "/metrics").body;
  EXPECT_GT(metric_value(metrics, "deformd_frames_coalesced_total"), 0) << metrics;

  // The slow client now reads: it must end at the newest revision with the same positions.
  const auto deadline = std::chrono::steady_clock::now() + 15s;
  bool saw_state = false;
  while (slow_view.revision < static_cast<std::uint64_t>(commands) &&
         std::chrono::steady_clock::now() < deadline) {
    auto m = slow.read(5s);
    ASSERT_TRUE(m.has_value()) << "the slow client stopped receiving at revision "
                               << slow_view.revision;
    if (m->binary) {
      slow_view.apply(m->data);
    } else {
      saw_state = saw_state || m->parsed()["op"] == "state";
    }
  }
  EXPECT_TRUE(saw_state) << "the slow client should have been sent a coalesced STATE";
  EXPECT_EQ(slow_view.revision, static_cast<std::uint64_t>(commands));
  EXPECT_EQ(slow_view.positions, fast_view.positions);
  EXPECT_TRUE(slow.request({{"op", "hello"}}).contains("session"));
}

TEST(WsLimits, IdleConnectionsAreDroppedAndConnectionsAreCapped) {
  TempDir dir;
  ServerProcess server({"--mesh", write_small_pillar(dir), "--inner", "16", "--outer", "32",
                        "--idle-timeout", "2", "--max-connections", "2"});
  ASSERT_TRUE(server.wait_for_line("mesh pillar ready")) << server.log();
  {
    WsClient a(server.port());
    WsClient b(server.port());
    EXPECT_TRUE(b.request({{"op", "hello"}}).contains("session"));
    // A third connection is refused with a clear error.
    const HttpResult refused = http_get(server.port(), "/healthz");
    EXPECT_EQ(refused.status, 503u);
    EXPECT_EQ(refused.parsed()["error"]["code"], "too_many_connections");
    // a sends and reads nothing (so answers no ping) for longer than the idle timeout.
    std::this_thread::sleep_for(3500ms);
    EXPECT_FALSE(a.read(2s).has_value()) << "an idle connection was kept";
    EXPECT_TRUE(server.wait_for_line("closed (idle timeout)", 5s)) << server.log();
  }
  // Both gone: the server accepts again.
  bool healthy = false;
  for (int k = 0; k < 50 && !healthy; ++k) {
    healthy = http_get(server.port(), "/healthz").status == 200;
    if (!healthy) std::this_thread::sleep_for(50ms);
  }
  EXPECT_TRUE(healthy);
}

TEST(WsShutdown, SigtermClosesClientsAndExitsCleanly) {
  TempDir dir;
  const std::string pillar = write_small_pillar(dir);
  ServerProcess server({"--mesh", pillar, "--inner", "16", "--outer", "32"});
  ASSERT_TRUE(server.wait_for_line("mesh pillar ready")) << server.log();
  WsClient client(server.port());
  MeshView view;
  open_mesh(client, view, "pillar");
  EXPECT_EQ(server.terminate(SIGTERM), 0) << server.log();
  EXPECT_FALSE(client.read(3s).has_value());  // the close frame ends the connection
  const std::string log = server.log();
  EXPECT_NE(log.find("stopping (SIGTERM)"), std::string::npos) << log;
  EXPECT_NE(log.find("stopped"), std::string::npos) << log;
  EXPECT_NE(log.find("closed (server stopping)"), std::string::npos) << log;
}

}  // namespace
}  // namespace deformd::test
