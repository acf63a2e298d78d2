// A table of bad inputs, over WebSocket and HTTP: each gets the right error code, changes
// nothing, and leaves the connection (WebSocket) and the server healthy.

#include "server_harness.hpp"

namespace deformd::test {
namespace {

struct WsCase {
  std::string name;
  std::string message;
  std::string code;
  bool binary = false;
};

struct HttpCase {
  std::string name;
  http::verb method;
  std::string target;
  std::string body;
  std::string content_type;
  unsigned status;
  std::string code;  // empty: no JSON error body expected
};

std::string nested(int depth) {
  return std::string(depth, '[') + std::string(depth, ']');
}

class BadInputs : public ::testing::Test {
 protected:
  void SetUp() override {
    server_ = std::make_unique<ServerProcess>(std::vector<std::string>{
        "--mesh", write_small_pillar(dir_), "--inner", "16", "--outer", "32", "--max-message-bytes",
        "4096", "--max-upload-bytes", "100000"});
    ASSERT_TRUE(server_->wait_for_line("mesh pillar ready")) << server_->log();
  }

  /// Revision and positions of the pillar, to check that nothing changed.
  std::pair<std::uint64_t, std::string> state() {
    const HttpResult summary = http_get(server_->port(), "/api/meshes/pillar");
    const HttpResult mesh = http_get(server_->port(), "/api/meshes/pillar/mesh?format=ply");
    return {summary.parsed()["revision"].get<std::uint64_t>(), mesh.body};
  }

  TempDir dir_;
  std::unique_ptr<ServerProcess> server_;
};

TEST_F(BadInputs, WebSocketTableEachAnsweredNothingChangedConnectionOpen) {
  WsClient client(server_->port());
  MeshView view;
  open_mesh(client, view, "pillar");
  const auto before = state();
  const std::string move_tail = R"(,"points":[{"id":0,"by":[0,0,1]}]})";
  const std::vector<WsCase> cases{
      {"not JSON", "hello there", "bad_json"},
      {"truncated JSON", R"({"op":"move","points":[)", "bad_json"},
      {"an array", "[1,2,3]", "bad_json"},
      {"a string", R"("move")", "bad_json"},
      {"a number", "42", "bad_json"},
      {"NaN literal", R"({"op":"move","points":[{"id":0,"by":[NaN,0,0]}]})", "bad_json"},
      {"nesting 100 deep", nested(100), "bad_json"},
      {"no op", R"({"points":[]})", "unknown_op"},
      {"op not a string", R"({"op":5})", "unknown_op"},
      {"unknown op", R"({"op":"explode"})", "unknown_op"},
      {"two-number vector", R"({"op":"move","points":[{"id":0,"by":[1,2]}]})", "bad_argument"},
      {"string in vector", R"({"op":"move","points":[{"id":0,"by":[1,2,"x"]}]})", "bad_argument"},
      {"points not an array", R"({"op":"move","points":"all"})", "bad_argument"},
      {"negative point id", R"({"op":"move","points":[{"id":-1,"by":[0,0,1]}]})", "bad_argument"},
      {"fractional point id", R"({"op":"move","points":[{"id":1.5,"by":[0,0,1]}]})",
       "bad_argument"},
      {"both to and by", R"({"op":"move","points":[{"id":0,"to":[0,0,0],"by":[0,0,0]}]})",
       "bad_argument"},
      {"unknown field", R"({"op":"undo","colour":"red"})", "bad_argument"},
      {"gesture not a string", R"({"op":"undo","gesture":5})", "bad_argument"},
      {"negative scale", R"({"op":"scale","id":0,"factor":-1})", "bad_argument"},
      {"zero rotation axis", R"({"op":"rotate","id":0,"axis":[0,0,0],"angle":1})", "bad_argument"},
      {"rotate with point and points",
       R"({"op":"rotate","point":0,"points":[1],"axis":[0,0,1],"angle":1})", "bad_argument"},
      {"rotate of no points", R"({"op":"rotate","points":[],"axis":[0,0,1],"angle":1})",
       "bad_argument"},
      {"scale naming a point twice", R"({"op":"scale","points":[2,0,2],"factor":2})",
       "bad_argument"},
      {"scale with a bad pivot", R"({"op":"scale","points":[0,1],"factor":2,"pivot":[0,1]})",
       "bad_argument"},
      {"a result beyond the float range",
       R"({"op":"scale","points":[0,1],"factor":3,"pivot":[-3e38,0,0]})", "bad_argument"},
      {"rotate of points one unknown",
       R"({"op":"rotate","points":[0,99999],"axis":[0,0,1],"angle":1,"pivot":[0,0,0]})",
       "unknown_control_point"},
      {"zero-length twist axis", R"({"op":"twist","from":[0,0,1],"to":[0,0,1],"angle":1})",
       "bad_argument"},
      {"unknown control point", R"({"op":"move","points":[{"id":99999,"by":[0,0,1]}]})",
       "unknown_control_point"},
      {"unknown mesh field", R"({"op":"move","mesh":"nope")" + move_tail, "unknown_mesh"},
      {"invalid mesh field", R"({"op":"move","mesh":"../x")" + move_tail, "bad_argument"},
      {"open unknown mesh", R"({"op":"open","mesh":"nope"})", "unknown_mesh"},
      {"open mesh not a string", R"({"op":"open","mesh":5})", "bad_argument"},
      {"hello version 3", R"({"op":"hello","version":3})", "unsupported_version"},
      {"list with object id", R"({"op":"list","id":{"a":1}})", "bad_argument"},
      {"redo with nothing to redo", R"({"op":"redo"})", "nothing_to_redo"},
      {"undo with nothing to undo", R"({"op":"undo"})", "nothing_to_undo"},
      {"oversized message", R"({"op":"undo","gesture":")" + std::string(6000, 'x') + "\"}",
       "too_large"},
      {"binary where text is expected", std::string("\x01\x02\x03", 3), "binary_not_expected",
       true},
  };
  ASSERT_GE(cases.size(), 25u);
  int id = 1000;
  for (const WsCase& c : cases) {
    SCOPED_TRACE(c.name);
    client.send(c.message, c.binary);
    const auto m = client.read();
    ASSERT_TRUE(m.has_value()) << "no answer; the connection may be closed";
    ASSERT_FALSE(m->binary);
    const json reply = m->parsed();
    ASSERT_TRUE(reply.contains("error")) << reply.dump();
    EXPECT_EQ(reply["error"]["code"], c.code) << reply.dump();
    EXPECT_FALSE(reply["error"]["message"].get<std::string>().empty());
    // Still open and in order: a request with an id gets its own reply next.
    const json hello = client.request({{"op", "hello"}, {"id", ++id}});
    EXPECT_EQ(hello["id"], id);
  }
  // A request id is echoed on errors too.
  const json with_id = client.request(json::parse(R"({"op":"explode","id":"x1"})"));
  EXPECT_EQ(with_id["id"], "x1");
  EXPECT_EQ(state(), before) << "a rejected input changed the mesh";

  // No mesh open, and a connection bound by URL to one mesh naming another.
  WsClient fresh(server_->port());
  EXPECT_EQ(fresh.request(json::parse(R"({"op":"undo"})"))["error"]["code"], "no_mesh_open");
  WsClient bound(server_->port(), "/ws?mesh=pillar");
  EXPECT_EQ(bound.request(json::parse(R"({"op":"open","mesh":"other"})"))["error"]["code"],
            "mesh_mismatch");
  EXPECT_EQ(bound.request(json::parse(R"({"op":"undo","mesh":"other"})"))["error"]["code"],
            "mesh_mismatch");

  // A message far over the limit (16x) closes that connection only.
  WsClient huge(server_->port());
  huge.send(std::string(80000, ' '));
  EXPECT_FALSE(huge.read(5s).has_value());
  EXPECT_EQ(client.request({{"op", "hello"}, {"id", 1}})["id"], 1);

  // A good command still works afterwards.
  EXPECT_EQ(command(client, view,
                    json::parse(R"({"op":"move","points":[{"id":0,"by":[0,0,0.1]}]})"))["revision"],
            before.first + 1);
  EXPECT_EQ(http_get(server_->port(), "/healthz").status, 200u);
}

TEST_F(BadInputs, HttpTableEachAnsweredNothingChanged) {
  const auto before = state();
  const std::string garbage_off = "OFF\n3 1 0\n0 0 0\n1 0 0\n";  // truncated
  const std::vector<HttpCase> cases{
      {"unknown path", http::verb::get, "/nope", "", "", 404, "not_found"},
      {"unknown api path", http::verb::get, "/api/nope", "", "", 404, "not_found"},
      {"too deep api path", http::verb::get, "/api/meshes/pillar/mesh/x", "", "", 404, "not_found"},
      {"DELETE /healthz", http::verb::delete_, "/healthz", "", "", 405, "method_not_allowed"},
      {"PATCH /api/meshes", http::verb::patch, "/api/meshes", "", "", 405, "method_not_allowed"},
      {"POST mesh export", http::verb::post, "/api/meshes/pillar/mesh", "", "", 405,
       "method_not_allowed"},
      {"GET commands", http::verb::get, "/api/meshes/pillar/commands", "", "", 405,
       "method_not_allowed"},
      {"PUT a static file", http::verb::put, "/index.html", "x", "", 405, "method_not_allowed"},
      {"unknown mesh", http::verb::get, "/api/meshes/nope", "", "", 404, "unknown_mesh"},
      {"commands to unknown mesh", http::verb::post, "/api/meshes/nope/commands", "{}", "", 404,
       "unknown_mesh"},
      {"invalid mesh id", http::verb::get, "/api/meshes/bad%20id", "", "", 400, "bad_request"},
      // The route table's order: path shape (404), then the id (400), then the method (405).
      {"empty mesh id", http::verb::get, "/api/meshes/", "", "", 400, "bad_request"},
      {"empty mesh id under a route", http::verb::get, "/api/meshes//mesh", "", "", 400,
       "bad_request"},
      {"trailing slash", http::verb::get, "/api/meshes/pillar/", "", "", 404, "not_found"},
      {"unknown route of a bad id", http::verb::get, "/api/meshes/bad%20id/x", "", "", 404,
       "not_found"},
      {"bad id before the method", http::verb::patch, "/api/meshes/bad%20id/mesh", "", "", 400,
       "bad_request"},
      {"POST /ws without an upgrade", http::verb::post, "/ws", "", "", 426, "bad_request"},
      {"malformed query", http::verb::get, "/api/meshes?x=%zz", "", "", 400, "bad_request"},
      {"commands not JSON", http::verb::post, "/api/meshes/pillar/commands", "{bad", "", 400,
       "bad_json"},
      {"command unknown op", http::verb::post, "/api/meshes/pillar/commands", R"({"op":"fly"})", "",
       400, "unknown_op"},
      {"batch with a bad element", http::verb::post, "/api/meshes/pillar/commands",
       R"([{"op":"reset"},{"op":"move","points":[{"id":0,"by":[1]}]}])", "", 400, "bad_argument"},
      {"command unknown point", http::verb::post, "/api/meshes/pillar/commands",
       R"({"op":"move","points":[{"id":4000000,"by":[0,0,1]}]})", "", 400, "unknown_control_point"},
      {"export as stl", http::verb::get, "/api/meshes/pillar/mesh?format=stl", "", "", 400,
       "bad_argument"},
      {"export unknown format", http::verb::get, "/api/meshes/pillar/mesh?format=xyz", "", "", 400,
       "bad_argument"},
      {"upload without format", http::verb::put, "/api/meshes/u1", garbage_off, "", 415,
       "bad_format"},
      {"upload unknown format", http::verb::put, "/api/meshes/u1?format=xyz", garbage_off, "", 415,
       "bad_format"},
      {"upload bad mesh", http::verb::put, "/api/meshes/u1?format=off", garbage_off, "", 422,
       "bad_mesh"},
      {"upload empty body", http::verb::post, "/api/meshes", "", "model/obj", 422, "bad_mesh"},
      {"upload bad option", http::verb::put, "/api/meshes/u1?format=off&inner=-3", garbage_off, "",
       400, "bad_argument"},
      {"upload unknown option", http::verb::put, "/api/meshes/u1?format=off&colour=red",
       garbage_off, "", 400, "bad_argument"},
      {"upload over the size limit", http::verb::post, "/api/meshes?format=off",
       std::string(150000, '#'), "", 413, "too_large"},
      {"replace the pillar", http::verb::put, "/api/meshes/pillar?format=off", garbage_off, "", 409,
       "mesh_exists"},
      {"/ws without upgrade", http::verb::get, "/ws", "", "", 426, "bad_request"},
      // Content types: what a cross-site page may send without a preflight is refused.
      {"commands as text/plain", http::verb::post, "/api/meshes/pillar/commands",
       R"({"op":"reset"})", "text/plain", 415, "bad_format"},
      {"commands as a form", http::verb::post, "/api/meshes/pillar/commands",
       R"({"op":"reset"})", "application/x-www-form-urlencoded", 415, "bad_format"},
      {"commands as multipart", http::verb::post, "/api/meshes/pillar/commands",
       R"({"op":"reset"})", "multipart/form-data; boundary=x", 415, "bad_format"},
      {"commands without a type", http::verb::post, "/api/meshes/pillar/commands",
       R"({"op":"reset"})", "-", 415, "bad_format"},
      {"upload as text/plain", http::verb::put, "/api/meshes/u1?format=off", garbage_off,
       "text/plain", 415, "bad_format"},
      {"upload as a form", http::verb::post, "/api/meshes?format=off", garbage_off,
       "multipart/form-data; boundary=x", 415, "bad_format"},
      {"upload without a type", http::verb::post, "/api/meshes?format=off", garbage_off, "-",
       415, "bad_format"},
      {"upload octet-stream without format", http::verb::post, "/api/meshes", garbage_off,
       "application/octet-stream", 415, "bad_format"},
      {"upload type contradicts format", http::verb::post, "/api/meshes?format=off", garbage_off,
       "model/obj", 415, "bad_format"},
      {"traversal", http::verb::get, "/../../../etc/passwd", "", "", 404, "not_found"},
  };
  ASSERT_GE(cases.size(), 25u);
  for (const HttpCase& c : cases) {
    SCOPED_TRACE(c.name);
    const HttpResult r = http_request(server_->port(), c.method, c.target, c.body, c.content_type);
    EXPECT_EQ(r.status, c.status) << r.body;
    if (!c.code.empty()) {
      const json body = json::parse(r.body, nullptr, false);
      ASSERT_TRUE(body.is_object()) << r.body;
      EXPECT_EQ(body["error"]["code"], c.code) << r.body;
    }
    if (c.status == 405) {
      EXPECT_FALSE(r.allow.empty());
    }
  }
  EXPECT_EQ(state(), before) << "a rejected request changed the mesh";
  EXPECT_EQ(http_get(server_->port(), "/api/meshes").parsed()["meshes"].size(), 1u);
  EXPECT_EQ(http_get(server_->port(), "/healthz").status, 200u);
}

}  // namespace
}  // namespace deformd::test
