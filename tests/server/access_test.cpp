// Who may do what, against the real server (PROTOCOL.md 5): tokens and roles on every route and
// on the WebSocket, Origin and Host checks, CORS preflights, HEAD, the SIGHUP reload, tokens
// from the environment, and the refusal to listen beyond loopback without a token. Every refused
// request is checked to have changed nothing.

#include <regex>

#include <signal.h>
#include <sys/wait.h>
#include <fstream>
#include <iterator>
#include <stdexcept>
#include <tuple>

#include "beast_harness.hpp"

namespace deformd::test {
namespace {

const std::string edit_token = "edit-token-0123456789abcdef";
const std::string read_token = "read-token-0123456789abcdef";
const std::string other_token = "not-a-token-0123456789abcd";

std::string bearer(const std::string& token) { return "Bearer " + token; }

/// The headers of a WebSocket upgrade request, to send it as plain HTTP and read the answer.
Headers upgrade_headers(Headers extra = {}) {
  Headers headers{{"Connection", "Upgrade"},
                  {"Upgrade", "websocket"},
                  {"Sec-WebSocket-Version", "13"},
                  {"Sec-WebSocket-Key", "dGhlIHNhbXBsZSBub25jZQ=="}};
  headers.insert(headers.end(), extra.begin(), extra.end());
  return headers;
}

class Access : public ::testing::Test {
 protected:
  void start(std::vector<std::string> extra = {}, std::vector<std::string> env = {},
             bool with_token_file = true) {
    std::vector<std::string> args{"--mesh", write_small_pillar(dir_), "--inner", "16", "--outer",
                                  "32"};
    if (with_token_file) {
      token_file_ = dir_.file("tokens");
      std::ofstream(token_file_) << "# deformd tokens\n\nedit " << edit_token << "\n  read "
                                 << read_token << "  \n";
      args.insert(args.end(), {"--token-file", token_file_});
    }
    args.insert(args.end(), extra.begin(), extra.end());
    server_ = std::make_unique<ServerProcess>(args, env);
    ASSERT_TRUE(server_->wait_for_line("mesh pillar ready")) << server_->log();
    port_ = server_->port();
  }

  HttpResult as(const std::string& token, http::verb method, const std::string& target,
                const std::string& body = "", const std::string& type = "", Headers extra = {}) {
    if (!token.empty()) extra.emplace_back("Authorization", bearer(token));
    return http_request(port_, method, target, body, type, extra);
  }

  /// Revision, positions and mesh count, read with the edit token.
  std::tuple<std::uint64_t, std::string, std::size_t> state() {
    const HttpResult summary = as(edit_token, http::verb::get, "/api/meshes/pillar");
    const HttpResult mesh = as(edit_token, http::verb::get, "/api/meshes/pillar/mesh?format=ply");
    const HttpResult list = as(edit_token, http::verb::get, "/api/meshes");
    EXPECT_EQ(mesh.status, 200u) << mesh.body;
    if (summary.status != 200 || list.status != 200) return {0, "", 0};
    return {summary.parsed()["revision"].get<std::uint64_t>(), mesh.body,
            list.parsed()["meshes"].size()};
  }

  std::string pillar_off() {
    std::ifstream in(dir_.file("pillar.off"));
    return std::string(std::istreambuf_iterator<char>(in), {});
  }

  TempDir dir_;
  std::string token_file_;
  std::unique_ptr<ServerProcess> server_;
  std::uint16_t port_ = 0;
};

void expect_error(const HttpResult& r, unsigned status, const std::string& code) {
  EXPECT_EQ(r.status, status) << r.body;
  const json body = json::parse(r.body, nullptr, false);
  ASSERT_TRUE(body.is_object()) << r.body;
  EXPECT_EQ(body["error"]["code"], code) << r.body;
}

struct Route {
  std::string name;
  http::verb method;
  std::string target;
  std::string body;
  std::string type;
};

TEST_F(Access, EveryWriteRouteRefusesNoTokenWrongTokenAndReadTokenAndChangesNothing) {
  start();
  const auto before = state();
  const std::string off = pillar_off();
  const std::vector<Route> writes{
      {"upload", http::verb::post, "/api/meshes?format=off&inner=4&outer=8", off, ""},
      {"put", http::verb::put, "/api/meshes/copy?format=off&inner=4&outer=8", off, ""},
      {"delete", http::verb::delete_, "/api/meshes/pillar", "", ""},
      {"command", http::verb::post, "/api/meshes/pillar/commands",
       R"({"op":"move","points":[{"id":0,"by":[0,0,0.5]}]})", ""},
      {"batch", http::verb::post, "/api/meshes/pillar/commands", R"([{"op":"reset"}])", ""},
  };
  for (const Route& route : writes) {
    SCOPED_TRACE(route.name);
    const HttpResult none = as("", route.method, route.target, route.body, route.type);
    expect_error(none, 401, "unauthorized");
    EXPECT_EQ(none.header("www-authenticate"), R"(Bearer realm="deformd")");
    const HttpResult wrong = as(other_token, route.method, route.target, route.body, route.type);
    expect_error(wrong, 401, "unauthorized");
    EXPECT_NE(wrong.header("www-authenticate").find("invalid_token"), std::string::npos);
    // Another scheme is no token either.
    const HttpResult basic = http_request(port_, route.method, route.target, route.body,
                                          route.type, {{"Authorization", "Basic " + edit_token}});
    expect_error(basic, 401, "unauthorized");
    expect_error(as(read_token, route.method, route.target, route.body, route.type), 403,
                 "forbidden");
    EXPECT_EQ(state(), before) << "a refused request changed something";
  }
  // The edit token may do each.
  EXPECT_EQ(as(edit_token, http::verb::post, "/api/meshes/pillar/commands",
               R"({"op":"move","points":[{"id":0,"by":[0,0,0.5]}]})")
                .status,
            200u);
  EXPECT_EQ(std::get<0>(state()), std::get<0>(before) + 1);
  EXPECT_EQ(as(edit_token, http::verb::put, "/api/meshes/copy?format=off&inner=4&outer=8", off)
                .status,
            201u);
  EXPECT_EQ(as(edit_token, http::verb::delete_, "/api/meshes/copy").status, 204u);
  // Tokens never reach the log.
  const std::string log = server_->log();
  EXPECT_EQ(log.find(read_token), std::string::npos);
  EXPECT_EQ(log.find(other_token), std::string::npos);
}

TEST_F(Access, ReadRoutesNeedATokenPublicOnesDoNot) {
  start();
  for (const char* target : {"/api/meshes", "/api/meshes/pillar",
                                   "/api/meshes/pillar/mesh?format=obj",
                                   "/api/meshes/pillar/weights?point=0", "/metrics",
                                   "/api/access"}) {
    SCOPED_TRACE(target);
    expect_error(as("", http::verb::get, target), 401, "unauthorized");
    expect_error(as(other_token, http::verb::get, target), 401, "unauthorized");
    EXPECT_EQ(as("", http::verb::head, target).status, 401u);  // HEAD: no body to read
    EXPECT_EQ(as(read_token, http::verb::get, target).status, 200u);
    EXPECT_EQ(as(edit_token, http::verb::get, target).status, 200u);
  }
  EXPECT_EQ(as(read_token, http::verb::get, "/api/access").parsed(),
            json({{"role", "read"}, {"auth", "token"}}));
  EXPECT_EQ(as(edit_token, http::verb::get, "/api/access").parsed(),
            json({{"role", "edit"}, {"auth", "token"}}));
  // The health check and the editor's page need nothing.
  EXPECT_EQ(as("", http::verb::get, "/healthz").status, 200u);
  EXPECT_EQ(as("", http::verb::head, "/healthz").status, 200u);
  EXPECT_EQ(as("", http::verb::get, "/").status, 200u);
}

TEST_F(Access, WebSocketTokensRolesAndSubprotocol) {
  start();
  const auto before = state();
  // Refused upgrades are plain HTTP answers.
  expect_error(http_request(port_, http::verb::get, "/ws?mesh=pillar", "", "", upgrade_headers()),
               401, "unauthorized");
  expect_error(http_request(port_, http::verb::get, "/ws", "", "",
                            upgrade_headers({{"Sec-WebSocket-Protocol",
                                              "deformd, deformd.bearer." + other_token}})),
               401, "unauthorized");
  expect_error(http_request(port_, http::verb::get, "/ws?token=" + edit_token, "", "",
                            upgrade_headers()),
               400, "bad_request");
  EXPECT_THROW(WsClient(port_, "/ws"), std::runtime_error);

  // A read token (header): it lists, opens and watches; its commands are forbidden.
  WsClient reader(port_, "/ws?mesh=pillar", 0, {{"Authorization", bearer(read_token)}});
  EXPECT_EQ(reader.request({{"op", "hello"}})["role"], "read");
  MeshView reader_view;
  open_mesh(reader, reader_view, "pillar");
  const json refused = reader.request(
      json::parse(R"({"op":"move","id":"m","points":[{"id":0,"by":[0,0,1]}]})"));
  EXPECT_EQ(refused["error"]["code"], "forbidden") << refused.dump();
  EXPECT_EQ(refused["id"], "m");
  EXPECT_EQ(reader.request(json::parse(R"({"op":"undo"})"))["error"]["code"], "forbidden");
  EXPECT_EQ(state(), before);

  // An edit token as a browser sends it: in the subprotocol list. The answer selects "deformd"
  // and never repeats the token.
  WsClient editor(port_, "/ws?mesh=pillar", 0,
                  {{"Sec-WebSocket-Protocol", "deformd, deformd.bearer." + edit_token}});
  EXPECT_EQ(editor.upgrade_header("Sec-WebSocket-Protocol"), "deformd");
  EXPECT_EQ(editor.request({{"op", "hello"}})["role"], "edit");
  MeshView editor_view;
  open_mesh(editor, editor_view, "pillar");
  const json moved =
      command(editor, editor_view, json::parse(R"({"op":"move","points":[{"id":0,"by":[0,0,1]}]})"));
  EXPECT_EQ(moved["revision"], std::get<0>(before) + 1) << moved.dump();
  // The reader sees the edit (its update, then the DELTA).
  bool delta = false;
  for (int k = 0; k < 4 && !delta; ++k) {
    auto m = reader.read();
    ASSERT_TRUE(m.has_value());
    if (m->binary) {
      reader_view.apply(m->data);
      delta = true;
    }
  }
  EXPECT_TRUE(delta);
  EXPECT_EQ(reader_view.positions, editor_view.positions);
}

TEST_F(Access, OriginsHostsAndPreflightsWithoutTokens) {
  // No token: the origin, host and content-type rules alone keep other pages out.
  start({"--allow-origin", "http://allowed.example:9000", "--allow-host", "deformd.internal"},
        {}, false);
  const auto before = state();
  const std::string own = "http://127.0.0.1:" + std::to_string(port_);
  const std::string move = R"({"op":"move","points":[{"id":0,"by":[0,0,0.5]}]})";
  // WebSocket upgrades.
  for (const std::string& origin : {std::string("http://evil.example"), std::string("null"),
                                   "http://localhost:" + std::to_string(port_ + 1),
                                   "https://127.0.0.1:" + std::to_string(port_)}) {
    SCOPED_TRACE(origin);
    expect_error(http_request(port_, http::verb::get, "/ws", "", "",
                              upgrade_headers({{"Origin", origin}})),
                 403, "forbidden");
    expect_error(http_request(port_, http::verb::post, "/api/meshes/pillar/commands", move, "",
                              {{"Origin", origin}}),
                 403, "forbidden");
    expect_error(http_request(port_, http::verb::delete_, "/api/meshes/pillar", "", "",
                              {{"Origin", origin}}),
                 403, "forbidden");
    // A read from that page gets no CORS header, so the page cannot read the answer.
    EXPECT_EQ(http_request(port_, http::verb::get, "/api/meshes", "", "", {{"Origin", origin}})
                  .header("access-control-allow-origin"),
              "");
    // Its preflight is refused, without CORS headers.
    const HttpResult preflight =
        http_request(port_, http::verb::options, "/api/meshes/pillar/commands", "", "",
                     {{"Origin", origin}, {"Access-Control-Request-Method", "POST"}});
    EXPECT_EQ(preflight.status, 403u);
    EXPECT_EQ(preflight.header("access-control-allow-origin"), "");
  }
  EXPECT_EQ(state(), before);
  // A cross-site "simple" request (text/plain or a form, no preflight) is refused for its type
  // even without an Origin header.
  expect_error(http_request(port_, http::verb::post, "/api/meshes/pillar/commands", move,
                            "text/plain"),
               415, "bad_format");
  EXPECT_EQ(state(), before);

  // The server's own origin (as a browser sends it: Host with the port) and an allowed one pass.
  const std::string host = "127.0.0.1:" + std::to_string(port_);
  EXPECT_EQ(http_request(port_, http::verb::get, "/ws", "", "",
                         upgrade_headers({{"Origin", own}, {"Host", host}}))
                .status,
            101u);
  EXPECT_EQ(http_request(port_, http::verb::post, "/api/meshes/pillar/commands", move, "",
                         {{"Origin", own}, {"Host", host}})
                .status,
            200u);
  // The same origin with another Host is another site.
  EXPECT_EQ(http_request(port_, http::verb::post, "/api/meshes/pillar/commands", move, "",
                         {{"Origin", own}, {"Host", "localhost:" + std::to_string(port_)}})
                .status,
            403u);
  const HttpResult allowed = http_request(port_, http::verb::post, "/api/meshes/pillar/commands",
                                          move, "", {{"Origin", "http://allowed.example:9000"}});
  EXPECT_EQ(allowed.status, 200u) << allowed.body;
  EXPECT_EQ(allowed.header("access-control-allow-origin"), "http://allowed.example:9000");
  EXPECT_EQ(allowed.header("vary"), "Origin");
  // A download to that page: its tag and file name readable there, both Vary reasons kept.
  const HttpResult download = http_request(port_, http::verb::get, "/api/meshes/pillar/mesh", "",
                                           "", {{"Origin", "http://allowed.example:9000"}});
  EXPECT_EQ(download.status, 200u);
  EXPECT_EQ(download.header("vary"), "Accept-Encoding, Origin");
  EXPECT_NE(download.header("access-control-expose-headers").find("ETag"), std::string::npos);
  EXPECT_NE(download.header("access-control-expose-headers").find("Content-Disposition"),
            std::string::npos);
  WsClient allowed_ws(port_, "/ws", 0, {{"Origin", "http://allowed.example:9000"}});
  EXPECT_EQ(allowed_ws.request({{"op", "hello"}})["role"], "edit");
  EXPECT_EQ(std::get<0>(state()), std::get<0>(before) + 2);
  // Its preflight gets the CORS headers.
  const HttpResult preflight =
      http_request(port_, http::verb::options, "/api/meshes/pillar/commands", "", "",
                   {{"Origin", "http://allowed.example:9000"},
                    {"Access-Control-Request-Method", "POST"},
                    {"Access-Control-Request-Headers", "authorization, content-type"}});
  EXPECT_EQ(preflight.status, 204u);
  EXPECT_EQ(preflight.header("access-control-allow-origin"), "http://allowed.example:9000");
  EXPECT_NE(preflight.header("access-control-allow-methods").find("POST"), std::string::npos);
  EXPECT_NE(preflight.header("access-control-allow-headers").find("Authorization"),
            std::string::npos);
  EXPECT_NE(preflight.header("access-control-allow-headers").find("Content-Type"),
            std::string::npos);

  // Hosts: the bind address, localhost and --allow-host names pass; other names do not (DNS
  // rebinding), on every route, the editor's page included.
  for (const std::string& host : {"127.0.0.1:" + std::to_string(port_),
                                 "localhost:" + std::to_string(port_), std::string("localhost"),
                                 std::string("DEFORMD.internal:80")}) {
    SCOPED_TRACE(host);
    EXPECT_EQ(http_request(port_, http::verb::get, "/api/meshes", "", "", {{"Host", host}}).status,
              200u);
  }
  for (const std::string& host : {std::string("evil.example"), std::string("evil.example:8080"),
                                 std::string("127.0.0.2"), std::string("[::1]:80"),
                                 std::string("localhost.evil.example")}) {
    SCOPED_TRACE(host);
    for (const char* target : {"/", "/healthz", "/api/meshes"}) {
      expect_error(http_request(port_, http::verb::get, target, "", "", {{"Host", host}}), 403,
                   "forbidden");
    }
    expect_error(http_request(port_, http::verb::get, "/ws", "", "",
                              upgrade_headers({{"Host", host}})),
                 403, "forbidden");
  }
  EXPECT_EQ(std::get<0>(state()), std::get<0>(before) + 2);
}

/// Reads one response on `stream` (HEAD: no body).
http::response<http::string_body> read_response(net::io_context& io, beast::tcp_stream& stream,
                                                beast::flat_buffer& buffer, bool head) {
  http::response_parser<http::string_body> parser;
  parser.skip(head);
  if (auto ec = run_bounded(
          io, stream, [&](auto h) { http::async_read(stream, buffer, parser, h); }, 10s)) {
    throw std::runtime_error("read: " + ec.message());
  }
  return parser.release();
}

TEST_F(Access, HeadOnEveryGetRouteKeepsTheConnectionUsable) {
  start();
  const std::vector<std::string> targets{"/",
                                         "/healthz",
                                         "/metrics",
                                         "/api/access",
                                         "/api/meshes",
                                         "/api/meshes/pillar",
                                         "/api/meshes/pillar/mesh?format=obj",
                                         "/api/meshes/nope"};
  net::io_context io;
  beast::tcp_stream stream(io);
  const net::ip::tcp::endpoint endpoint(net::ip::make_address("127.0.0.1"), port_);
  ASSERT_FALSE(run_bounded(io, stream, [&](auto h) { stream.async_connect(endpoint, h); }, 5s));
  beast::flat_buffer buffer;
  // HEAD then GET of each target, all on one keep-alive connection: a HEAD answer with a body
  // would be read as the start of the next answer.
  for (const std::string& target : targets) {
    SCOPED_TRACE(target);
    for (const http::verb method : {http::verb::head, http::verb::get}) {
      http::request<http::string_body> req{method, target, 11};
      req.set(http::field::host, "127.0.0.1");
      req.set(http::field::authorization, bearer(read_token));
      req.keep_alive(true);
      ASSERT_FALSE(run_bounded(io, stream, [&](auto h) { http::async_write(stream, req, h); },
                               5s));
      const auto res = read_response(io, stream, buffer, method == http::verb::head);
      EXPECT_EQ(res.result_int(), target == "/api/meshes/nope" ? 404u : 200u);
      if (method == http::verb::head) {
        EXPECT_TRUE(res.body().empty());
        EXPECT_TRUE(res.has_content_length());
        EXPECT_TRUE(res.keep_alive());
      } else {
        EXPECT_FALSE(res.body().empty());
      }
    }
  }
  // A HEAD's length is its GET's (for an answer that does not change between the two).
  const HttpResult head = as(read_token, http::verb::head, "/api/meshes/pillar/mesh?format=obj");
  const HttpResult get = as(read_token, http::verb::get, "/api/meshes/pillar/mesh?format=obj");
  EXPECT_EQ(head.header("content-length"), std::to_string(get.body.size()));
  EXPECT_TRUE(head.body.empty());
  // HEAD on a route without GET is 405, as GET would be.
  EXPECT_EQ(as(edit_token, http::verb::head, "/api/meshes/pillar/commands").status, 405u);
}

TEST_F(Access, SighupReloadsTheTokenFileAndClosesRevokedConnections) {
  start();
  WsClient revoked(port_, "/ws?mesh=pillar", 0, {{"Authorization", bearer(read_token)}});
  ASSERT_EQ(revoked.request({{"op", "hello"}})["role"], "read");
  WsClient kept(port_, "/ws?mesh=pillar", 0, {{"Authorization", bearer(edit_token)}});
  ASSERT_EQ(kept.request({{"op", "hello"}})["role"], "edit");
  const std::string new_read = "another-read-token-0123456789";
  std::ofstream(token_file_) << "edit " << edit_token << "\nread " << new_read << "\n";
  kill(server_->pid(), SIGHUP);
  ASSERT_TRUE(server_->wait_for_line("tokens reloaded")) << server_->log();
  EXPECT_EQ(as(read_token, http::verb::get, "/api/meshes").status, 401u);
  EXPECT_EQ(as(new_read, http::verb::get, "/api/meshes").status, 200u);
  // The revoked token's connection is closed; the other one goes on.
  EXPECT_FALSE(revoked.read(5s).has_value());
  EXPECT_EQ(kept.request({{"op", "hello"}, {"id", 2}})["id"], 2);
  // A broken file on reload: the old tokens stay, the error is logged without the token.
  std::ofstream(token_file_) << "edit short\n";
  kill(server_->pid(), SIGHUP);
  ASSERT_TRUE(server_->wait_for_line("tokens not reloaded")) << server_->log();
  EXPECT_NE(server_->log().find("line 1"), std::string::npos);
  EXPECT_EQ(as(new_read, http::verb::get, "/api/meshes").status, 200u);
  EXPECT_EQ(server_->log().find(new_read), std::string::npos);
  EXPECT_EQ(kept.request({{"op", "hello"}, {"id", 3}})["id"], 3);
}

TEST_F(Access, TokensFromTheEnvironmentAndTheEditorUrl) {
  start({}, {"DEFORMD_TOKEN=" + edit_token, "DEFORMD_READ_TOKEN=" + read_token}, false);
  EXPECT_EQ(as(edit_token, http::verb::get, "/api/access").parsed()["role"], "edit");
  EXPECT_EQ(as(read_token, http::verb::get, "/api/access").parsed()["role"], "read");
  EXPECT_EQ(as("", http::verb::get, "/api/access").status, 401u);
  // The editor's URL carries the edit token in its fragment; no other line has a token.
  const std::string log = server_->log();
  const std::string url =
      "editor: http://127.0.0.1:" + std::to_string(port_) + "/#token=" + edit_token;
  EXPECT_NE(log.find(url), std::string::npos) << log;
  EXPECT_EQ(log.find(edit_token), log.rfind(edit_token)) << log;
  EXPECT_EQ(log.find(read_token), std::string::npos) << log;
}

TEST_F(Access, NoTokenMeansEveryoneEditsOnLoopback) {
  start({}, {}, false);
  EXPECT_EQ(http_get(port_, "/api/access").parsed(), json({{"role", "edit"}, {"auth", "none"}}));
  EXPECT_NE(server_->log().find("editor: http://127.0.0.1:" + std::to_string(port_) + "/\n"),
            std::string::npos);
  WsClient client(port_, "/ws", 0, {{"Sec-WebSocket-Protocol", "deformd"}});
  EXPECT_EQ(client.upgrade_header("Sec-WebSocket-Protocol"), "deformd");
  EXPECT_EQ(client.request({{"op", "hello"}})["role"], "edit");
}

/// Runs `deformd serve ARGS` with `env` until it exits (at most 20 s); its stderr and status.
std::pair<int, std::string> run_serve(const std::vector<std::string>& args,
                                      const std::vector<std::string>& env = {}) {
  TempDir dir;
  std::string command;
  for (const std::string& e : env) command += e + " ";
  command += std::string("timeout 20 ") + DEFORMD_BINARY + " serve --ephemeral";
  for (const std::string& a : args) command += " '" + a + "'";
  command += " 2>" + dir.file("err");
  const int status = std::system(command.c_str());
  std::ifstream in(dir.file("err"));
  return {WIFEXITED(status) ? WEXITSTATUS(status) : -1,
          std::string(std::istreambuf_iterator<char>(in), {})};
}

TEST(AccessStartUp, RefusesToListenBeyondLoopbackWithoutAToken) {
  for (const std::string host : {"0.0.0.0", "::", "192.0.2.1"}) {
    SCOPED_TRACE(host);
    const auto [status, err] = run_serve({"--host", host, "--port", "0"});
    EXPECT_EQ(status, 1) << err;
    EXPECT_NE(err.find("refusing to listen on " + host + " without a token"), std::string::npos)
        << err;
    EXPECT_NE(err.find("DEFORMD_TOKEN"), std::string::npos) << err;
    EXPECT_NE(err.find("--insecure-no-auth"), std::string::npos) << err;
  }
  // A bad token or token file is named, the token is not.
  const auto [status, err] = run_serve({"--port", "0"}, {"DEFORMD_TOKEN=tooshort"});
  EXPECT_EQ(status, 1);
  EXPECT_NE(err.find("DEFORMD_TOKEN"), std::string::npos) << err;
  EXPECT_EQ(err.find("tooshort"), std::string::npos) << err;
  const auto [missing_status, missing_err] = run_serve({"--token-file", "/nonexistent/tokens"});
  EXPECT_EQ(missing_status, 1);
  EXPECT_NE(missing_err.find("/nonexistent/tokens"), std::string::npos) << missing_err;
}

}  // namespace
}  // namespace deformd::test
