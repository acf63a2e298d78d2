// `deformd serve` over HTTP: uploads (PUT idempotent, POST), background precomputation seen
// over WebSocket and GET, export, command batches, delete, health, metrics, static files, limits.

#include <fstream>
#include <regex>

#include <tiny_gltf.h>

#include <boost/asio/connect.hpp>
#include <boost/asio/io_context.hpp>
#include <boost/asio/ip/tcp.hpp>
#include <boost/asio/write.hpp>

#include <cstring>

#include "core/twist.hpp"
#include "protocol/command_json.hpp"
#include "protocol/weight_column.hpp"
#include "server/gunzip.hpp"
#include "server_harness.hpp"

namespace deformd::test {
namespace {

namespace net = boost::asio;

std::string pillar_off(int along = 12) {
  PillarOptions options;
  options.across = 4;
  options.along = along;
  return write_mesh(make_square_pillar(options), MeshFormat::off);
}

/// Polls GET /api/meshes/ID until it is no longer precomputing (bounded).
json wait_ready(std::uint16_t port, const std::string& id) {
  json summary;
  for (int k = 0; k < 200; ++k) {
    summary = http_get(port, "/api/meshes/" + id).parsed();
    if (summary["state"] != "precomputing") break;
    std::this_thread::sleep_for(50ms);
  }
  return summary;
}

class HttpTest : public ::testing::Test {
 protected:
  void SetUp() override {
    web_ = std::filesystem::path(dir_.file("web"));
    std::filesystem::create_directories(web_ / "assets");
    std::ofstream(web_ / "index.html") << "<!doctype html><title>editor</title>";
    std::ofstream(web_ / "assets" / "app.js") << "console.log(1);";
    std::ofstream(dir_.file("secret.txt")) << "secret";
    server_ = std::make_unique<ServerProcess>(
        std::vector<std::string>{"--mesh", write_small_pillar(dir_), "--inner", "16", "--outer",
                                 "32", "--web-root", web_.string(), "--max-upload-bytes", "200000",
                                 "--max-vertices", "2000", "--max-meshes", "4"});
    ASSERT_TRUE(server_->wait_for_line("mesh pillar ready")) << server_->log();
    port_ = server_->port();
  }

  TempDir dir_;
  std::filesystem::path web_;
  std::unique_ptr<ServerProcess> server_;
  std::uint16_t port_ = 0;
};

TEST_F(HttpTest, HealthAndMetrics) {
  const HttpResult health = http_get(port_, "/healthz");
  EXPECT_EQ(health.status, 200u);
  EXPECT_EQ(health.parsed()["status"], "ok");
  const HttpResult metrics = http_get(port_, "/metrics");
  EXPECT_EQ(metrics.status, 200u);
  EXPECT_NE(metrics.content_type.find("text/plain"), std::string::npos);
  for (const char* name :
       {"deformd_connections", "deformd_commands_total{result=\"ok\"}",
        "deformd_command_seconds_bucket{le=\"+Inf\"}", "deformd_bytes_sent_total",
        "deformd_meshes{state=\"ready\"}", "deformd_memory_bytes"}) {
    EXPECT_GE(metric_value(metrics.body, name), 0) << name << "\n" << metrics.body;
  }
  EXPECT_EQ(metric_value(metrics.body, "deformd_meshes{state=\"ready\"}"), 1);
  EXPECT_GT(metric_value(metrics.body, "deformd_memory_bytes"), 1e6);
}

TEST_F(HttpTest, PutIsIdempotentPostPicksAnIdAndProgressIsVisible) {
  const std::string body = pillar_off(8);
  // A WebSocket client opens the mesh before it exists? No: it must exist. Upload first.
  const HttpResult put =
      http_request(port_, http::verb::put, "/api/meshes/up1?inner=8&outer=16", body, "model/x-off");
  ASSERT_EQ(put.status, 201u) << put.body;
  EXPECT_EQ(put.parsed()["id"], "up1");
  EXPECT_EQ(put.location, "/api/meshes/up1");
  // Open it over WebSocket at once: precomputing or ready, and ready with data in the end.
  WsClient client(port_);
  const json opened = client.request({{"op", "open"}, {"mesh", "up1"}});
  ASSERT_EQ(opened["ok"], true) << opened.dump();
  if (opened["state"] == "precomputing") {
    // mesh_state with the stage while it precomputes, then ready.
    for (;;) {
      const json state = client.read_json(20s);
      ASSERT_EQ(state["op"], "mesh_state") << state.dump();
      if (state["state"] == "ready") break;
      ASSERT_EQ(state["state"], "precomputing") << state.dump();
      EXPECT_TRUE(state.contains("stage")) << state.dump();
    }
  }
  const json metadata = client.read_json(20s);
  EXPECT_EQ(metadata["op"], "metadata");
  EXPECT_EQ(metadata["control_point_counts"]["master"], 1);
  MeshView view;
  for (int k = 0; k < 2; ++k) view.apply(client.read()->data);
  EXPECT_EQ(view.positions.size(), 3 * metadata["vertices"].get<std::size_t>());

  const json summary = wait_ready(port_, "up1");
  EXPECT_EQ(summary["state"], "ready");
  EXPECT_EQ(summary["source"], "upload");
  EXPECT_EQ(summary["progress"], 1.0);
  EXPECT_TRUE(summary.contains("control_points"));

  // The same body and options again: 200, nothing changes. Other content: 409.
  const HttpResult again =
      http_request(port_, http::verb::put, "/api/meshes/up1?inner=8&outer=16", body, "model/x-off");
  EXPECT_EQ(again.status, 200u) << again.body;
  const HttpResult other =
      http_request(port_, http::verb::put, "/api/meshes/up1?inner=9&outer=16", body, "model/x-off");
  EXPECT_EQ(other.status, 409u);
  EXPECT_EQ(other.parsed()["error"]["code"], "mesh_exists");

  // POST: a server-chosen id; the format from the query.
  const HttpResult post =
      http_request(port_, http::verb::post, "/api/meshes?format=off&inner=8&outer=16", body);
  ASSERT_EQ(post.status, 201u) << post.body;
  const std::string id = post.parsed()["id"];
  EXPECT_NE(id, "up1");
  EXPECT_EQ(wait_ready(port_, id)["state"], "ready");
  const json list = http_get(port_, "/api/meshes").parsed();
  EXPECT_EQ(list["meshes"].size(), 3u);

  // DELETE: gone for HTTP, and the WebSocket client is told.
  EXPECT_EQ(http_request(port_, http::verb::delete_, "/api/meshes/up1").status, 204u);
  EXPECT_EQ(http_get(port_, "/api/meshes/up1").status, 404u);
  const json gone = client.read_json();
  EXPECT_EQ(gone["op"], "mesh_state");
  EXPECT_EQ(gone["state"], "deleted");
  EXPECT_EQ(client.request({{"op", "undo"}})["error"]["code"], "no_mesh_open");
  EXPECT_EQ(http_request(port_, http::verb::delete_, "/api/meshes/up1").status, 404u);
}

/// Sends `head` on a new connection, reads what comes within `wait`; then, when `body` is not
/// empty, sends it and reads the rest until the server's answer is complete (Content-Length).
struct RawExchange {
  std::string before_body, after_body;
};
RawExchange raw_exchange(std::uint16_t port, const std::string& head, const std::string& body,
                         std::chrono::milliseconds wait) {
  net::io_context io;
  net::ip::tcp::socket socket(io);
  socket.connect({net::ip::make_address("127.0.0.1"), port});
  net::write(socket, net::buffer(head));
  RawExchange out;
  auto read_for = [&](std::string& into, std::chrono::milliseconds limit, bool until_answer) {
    const auto deadline = std::chrono::steady_clock::now() + limit;
    socket.non_blocking(true);
    char chunk[4096];
    while (std::chrono::steady_clock::now() < deadline) {
      boost::system::error_code ec;
      const std::size_t n = socket.read_some(net::buffer(chunk), ec);
      if (n > 0) into.append(chunk, n);
      if (ec && ec != net::error::would_block) break;
      if (until_answer && into.find("\r\n\r\n{") != std::string::npos && into.back() == '\n') {
        break;
      }
      if (n == 0) std::this_thread::sleep_for(5ms);
    }
  };
  read_for(out.before_body, wait, false);
  if (!body.empty()) {
    socket.non_blocking(false);
    net::write(socket, net::buffer(body));
    read_for(out.after_body, 10s, true);
  }
  return out;
}

TEST_F(HttpTest, AnExpectedContinueIsSentBeforeTheBody) {
  // curl asks for 100 Continue before a body over 1 MiB and would wait a second without it.
  const std::string body = pillar_off();
  const std::string head =
      "PUT /api/meshes/continued?format=off HTTP/1.1\r\nHost: 127.0.0.1\r\n"
      "Content-Type: application/octet-stream\r\nContent-Length: " +
      std::to_string(body.size()) + "\r\n";
  const RawExchange asked = raw_exchange(port_, head + "Expect: 100-continue\r\n\r\n", body, 2s);
  EXPECT_EQ(asked.before_body, "HTTP/1.1 100 Continue\r\n\r\n");
  EXPECT_EQ(asked.after_body.rfind("HTTP/1.1 201 ", 0), 0u) << asked.after_body;
  EXPECT_EQ(wait_ready(port_, "continued")["state"], "ready");

  // Not asked for: nothing before the body. Over the upload limit: refused, with no 100.
  const RawExchange plain = raw_exchange(port_, head + "\r\n", "", 300ms);
  EXPECT_EQ(plain.before_body, "");
  const RawExchange big = raw_exchange(
      port_,
      "PUT /api/meshes/big?format=off HTTP/1.1\r\nHost: 127.0.0.1\r\nContent-Type: "
      "application/octet-stream\r\nContent-Length: 5000000\r\nExpect: 100-continue\r\n\r\n",
      "", 2s);
  EXPECT_EQ(big.before_body.rfind("HTTP/1.1 413 ", 0), 0u) << big.before_body;
}

TEST_F(HttpTest, CommandsSingleAndBatchAndExport) {
  const HttpResult one = http_request(port_, http::verb::post, "/api/meshes/pillar/commands",
                                      R"({"op":"move","points":[{"id":2,"by":[0,0,0.2]}],"id":7})");
  ASSERT_EQ(one.status, 200u) << one.body;
  EXPECT_EQ(one.parsed()["id"], 7);
  EXPECT_EQ(one.parsed()["revision"], 1);

  const HttpResult batch =
      http_request(port_, http::verb::post, "/api/meshes/pillar/commands",
                   R"([{"op":"undo","id":"a"},{"op":"undo","id":"b"},{"op":"redo","id":"c"}])");
  ASSERT_EQ(batch.status, 200u) << batch.body;
  const json replies = batch.parsed();
  ASSERT_EQ(replies.size(), 3u);
  EXPECT_EQ(replies[0]["revision"], 2);
  EXPECT_EQ(replies[1]["error"]["code"], "nothing_to_undo");  // rejected, the rest still runs
  EXPECT_EQ(replies[1]["id"], "b");
  EXPECT_EQ(replies[2]["revision"], 3);

  const HttpResult undo_error =
      http_request(port_, http::verb::post, "/api/meshes/pillar/commands", R"({"op":"redo"})");
  EXPECT_EQ(undo_error.status, 409u);
  EXPECT_EQ(undo_error.parsed()["error"]["code"], "nothing_to_redo");

  for (const char* format : {"obj", "off", "ply"}) {
    const HttpResult exported =
        http_get(port_, std::string("/api/meshes/pillar/mesh?format=") + format);
    ASSERT_EQ(exported.status, 200u) << format;
    std::ofstream(dir_.file(std::string("e.") + format), std::ios::binary) << exported.body;
    EXPECT_EQ(read_mesh(dir_.file(std::string("e.") + format)).vertex_count(),
              http_get(port_, "/api/meshes/pillar").parsed()["vertices"].get<std::size_t>());
  }
}

TEST_F(HttpTest, DownloadsRevalidateCompressAndNameTheirFile) {
  const std::string url = "/api/meshes/pillar/mesh?format=ply";
  const HttpResult first = http_get(port_, url);
  ASSERT_EQ(first.status, 200u) << first.body;
  const std::string etag = first.header("etag");
  EXPECT_EQ(etag.front(), '"');
  EXPECT_NE(etag.find("pillar.r0.ply."), std::string::npos) << etag;
  EXPECT_EQ(first.header("content-disposition"), "attachment; filename=\"pillar-r0.ply\"");
  EXPECT_EQ(first.header("x-deformd-revision"), "0");
  EXPECT_EQ(first.header("vary"), "Accept-Encoding");
  EXPECT_EQ(first.header("content-encoding"), "");

  // The same tag: 304 without a body; W/ and lists match too; another tag gets the file.
  for (const std::string& condition : {etag, "W/" + etag, "\"x\", " + etag, std::string("*")}) {
    const HttpResult again =
        http_request(port_, http::verb::get, url, "", "", {{"If-None-Match", condition}});
    EXPECT_EQ(again.status, 304u) << condition;
    EXPECT_EQ(again.body, "") << condition;
    EXPECT_EQ(again.header("etag"), etag);
  }
  EXPECT_EQ(http_request(port_, http::verb::get, url, "", "", {{"If-None-Match", "\"x\""}}).status,
            200u);

  // gzip when asked: another tag, and the system's gzip decodes it to the same bytes.
  const HttpResult zipped =
      http_request(port_, http::verb::get, url, "", "", {{"Accept-Encoding", "br, gzip"}});
  ASSERT_EQ(zipped.status, 200u);
  EXPECT_EQ(zipped.header("content-encoding"), "gzip");
  EXPECT_EQ(zipped.header("etag"), etag.substr(0, etag.size() - 1) + "+gzip\"");
  EXPECT_EQ(test::gunzip_with_system_gzip(zipped.body), first.body);
  EXPECT_EQ(http_request(port_, http::verb::get, url, "", "",
                         {{"Accept-Encoding", "gzip"}, {"If-None-Match", zipped.header("etag")}})
                .status,
            304u);
  EXPECT_EQ(http_request(port_, http::verb::get, url, "", "", {{"Accept-Encoding", "gzip;q=0"}})
                .header("content-encoding"),
            "");

  // An edit: the old tag no longer matches; the new one names revision 1 and other bytes.
  ASSERT_EQ(http_request(port_, http::verb::post, "/api/meshes/pillar/commands",
                         R"({"op":"move","points":[{"id":2,"by":[0,0,0.2]}]})")
                .status,
            200u);
  const HttpResult edited =
      http_request(port_, http::verb::get, url, "", "", {{"If-None-Match", etag}});
  ASSERT_EQ(edited.status, 200u);
  EXPECT_NE(edited.header("etag"), etag);
  EXPECT_NE(edited.header("etag").find("pillar.r1.ply."), std::string::npos);
  EXPECT_NE(edited.body, first.body);
  EXPECT_EQ(edited.header("content-disposition"), "attachment; filename=\"pillar-r1.ply\"");
  // Undone: revision 2, the bytes of revision 0, so the same CRC in another tag.
  ASSERT_EQ(http_request(port_, http::verb::post, "/api/meshes/pillar/commands", R"({"op":"undo"})")
                .status,
            200u);
  const HttpResult undone = http_get(port_, url);
  EXPECT_EQ(undone.body, first.body);
  EXPECT_EQ(undone.header("etag").substr(undone.header("etag").size() - 10),
            etag.substr(etag.size() - 10));
  EXPECT_NE(undone.header("etag"), etag);
}

TEST(HttpRevisions, DownloadsEveryRevisionInTheHistoryAsItWasThen) {
  TempDir dir;
  ServerProcess server({"--mesh", write_small_pillar(dir), "--inner", "16", "--outer", "32",
                        "--max-history-entries", "3"});
  ASSERT_TRUE(server.wait_for_line("mesh pillar ready")) << server.log();
  const std::uint16_t port = server.port();
  const std::string url = "/api/meshes/pillar/mesh?format=ply";
  std::vector<std::string> at{http_get(port, url).body};  // at[r]: the PLY downloaded at r
  const auto edit = [&](const std::string& command) {
    const HttpResult reply =
        http_request(port, http::verb::post, "/api/meshes/pillar/commands", command);
    ASSERT_EQ(reply.status, 200u) << reply.body;
    ASSERT_EQ(reply.parsed()["revision"], at.size());
    const HttpResult now = http_get(port, url);
    ASSERT_EQ(now.header("x-deformd-revision"), std::to_string(at.size()));
    at.push_back(now.body);
  };
  edit(R"({"op":"move","points":[{"id":2,"by":[0,0,0.2]}]})");            // 1
  edit(R"({"op":"move","points":[{"id":3,"by":[0.1,0,0]}]})");            // 2
  edit(R"({"op":"twist","from":[0,0,0.5],"to":[0,0,3.5],"angle":0.8})");  // 3
  edit(R"({"op":"move","points":[{"id":5,"by":[0,0.1,0.1]}]})");          // 4: drops 0
  edit(R"({"op":"undo"})");                                               // 5: shows 3
  const auto get = [&](const std::string& revision, const Headers& headers = {}) {
    return http_request(port, http::verb::get, url + "&revision=" + revision, "", "", headers);
  };
  // Undo reaches 1, 2 and 3, redo 4; 5 is the current one.
  for (std::uint64_t r = 1; r <= 5; ++r) {
    const HttpResult old = get(std::to_string(r));
    ASSERT_EQ(old.status, 200u) << "revision " << r << ": " << old.body;
    EXPECT_TRUE(old.body == at[r]) << "revision " << r;
    EXPECT_EQ(old.header("x-deformd-revision"), std::to_string(r));
    EXPECT_EQ(old.header("content-disposition"),
              "attachment; filename=\"pillar-r" + std::to_string(r) + ".ply\"");
    EXPECT_EQ(old.header("etag").rfind("\"pillar.r" + std::to_string(r) + ".ply.", 0), 0u)
        << old.header("etag");
  }
  EXPECT_EQ(get("5").header("etag"), http_get(port, url).header("etag"));
  EXPECT_TRUE(get("0003").body == at[3]);

  // Revalidation, gzip and HEAD name the revision asked for.
  const std::string etag = get("2").header("etag");
  const HttpResult same = get("2", {{"If-None-Match", etag}});
  EXPECT_EQ(same.status, 304u);
  EXPECT_EQ(same.body, "");
  EXPECT_EQ(same.header("etag"), etag);
  EXPECT_EQ(same.header("x-deformd-revision"), "2");
  EXPECT_EQ(get("3", {{"If-None-Match", etag}}).status, 200u);
  const HttpResult zipped = get("2", {{"Accept-Encoding", "gzip"}});
  ASSERT_EQ(zipped.status, 200u);
  EXPECT_EQ(zipped.header("content-encoding"), "gzip");
  EXPECT_EQ(zipped.header("etag"), etag.substr(0, etag.size() - 1) + "+gzip\"");
  EXPECT_TRUE(test::gunzip_with_system_gzip(zipped.body) == at[2]);
  const HttpResult head = http_request(port, http::verb::head, url + "&revision=2");
  EXPECT_EQ(head.status, 200u);
  EXPECT_EQ(head.body, "");
  EXPECT_EQ(head.header("etag"), etag);
  EXPECT_EQ(head.header("content-length"), std::to_string(at[2].size()));
  const HttpResult obj = http_get(port, "/api/meshes/pillar/mesh?revision=4&format=obj");
  EXPECT_EQ(obj.status, 200u);
  EXPECT_EQ(obj.header("content-disposition"), "attachment; filename=\"pillar-r4.obj\"");

  // Not in the history: dropped by the limit, above the current revision: 409.
  const auto expect_refused = [&](const std::string& revision, const char* code) {
    const HttpResult refused = get(revision);
    EXPECT_EQ(refused.status, 409u) << revision;
    EXPECT_EQ(refused.parsed()["error"]["code"], code) << revision << ": " << refused.body;
    EXPECT_EQ(refused.header("etag"), "") << revision;
    EXPECT_EQ(http_request(port, http::verb::head, url + "&revision=" + revision).status, 409u);
  };
  expect_refused("0", "nothing_to_undo");
  expect_refused("6", "nothing_to_redo");
  expect_refused("18446744073709551615", "nothing_to_redo");
  // A new edit clears the redo stack: 4 goes, and 5 (made by undo) is left behind; 3 stays.
  edit(R"({"op":"move","points":[{"id":7,"by":[0.1,0.1,0]}]})");  // 6
  expect_refused("4", "nothing_to_undo");
  expect_refused("5", "nothing_to_undo");
  EXPECT_TRUE(get("3").body == at[3]);
  EXPECT_TRUE(get("6").body == at[6]);

  // Malformed: 400 bad_argument, as for the other parameters' values.
  for (const std::string& revision :
       {std::string(""), std::string("+1"), std::string("%2B1"), std::string("-1"),
        std::string("1.0"), std::string("0x1"), std::string("1e2"), std::string("%201"),
        std::string("1%20"), std::string("18446744073709551616"),
        std::string("99999999999999999999999"), std::string("two")}) {
    const HttpResult bad = get(revision);
    EXPECT_EQ(bad.status, 400u) << revision;
    if (bad.status == 400u) {
      EXPECT_EQ(bad.parsed()["error"]["code"], "bad_argument") << revision << ": " << bad.body;
    }
  }
}

TEST_F(HttpTest, GlbDownloadHasThePlyPositionsBitForBit) {
  ASSERT_EQ(http_request(port_, http::verb::post, "/api/meshes/pillar/commands",
                         R"({"op":"move","points":[{"id":3,"by":[0.1,0,0.3]}]})")
                .status,
            200u);
  const HttpResult glb = http_get(port_, "/api/meshes/pillar/mesh?format=glb");
  ASSERT_EQ(glb.status, 200u) << glb.body;
  EXPECT_EQ(glb.content_type, "model/gltf-binary");
  EXPECT_EQ(glb.header("content-disposition"), "attachment; filename=\"pillar-r1.glb\"");
  tinygltf::Model model;
  tinygltf::TinyGLTF loader;
  std::string error, warning;
  ASSERT_TRUE(loader.LoadBinaryFromMemory(&model, &error, &warning,
                                          reinterpret_cast<const unsigned char*>(glb.body.data()),
                                          static_cast<unsigned>(glb.body.size())))
      << error;
  const auto& primitive = model.meshes.at(0).primitives.at(0);
  const auto& accessor = model.accessors.at(primitive.attributes.at("POSITION"));
  const auto& view = model.bufferViews.at(accessor.bufferView);
  std::vector<float> positions(accessor.count * 3);
  ASSERT_EQ(view.byteLength, positions.size() * sizeof(float));
  std::memcpy(positions.data(), model.buffers.at(0).data.data() + view.byteOffset, view.byteLength);
  std::ofstream(dir_.file("now.ply"), std::ios::binary)
      << http_get(port_, "/api/meshes/pillar/mesh?format=ply").body;
  const Mesh ply = read_mesh(dir_.file("now.ply"));
  ASSERT_EQ(positions.size(), ply.positions.size());
  EXPECT_EQ(std::memcmp(positions.data(), ply.positions.data(), positions.size() * 4), 0);
  EXPECT_EQ(model.accessors.at(primitive.indices).count, ply.triangles.size());
  EXPECT_EQ(primitive.attributes.count("NORMAL"), 1u);
  EXPECT_EQ(http_get(port_, "/api/meshes/pillar/mesh?format=stl").status, 400u);
}

TEST_F(HttpTest, RequestIdsAreEchoedOrMadeAndLogged) {
  const HttpResult sent = http_request(port_, http::verb::get, "/api/meshes/pillar", "", "",
                                       {{"X-Request-Id", "job-17/step-3"}});
  EXPECT_EQ(sent.status, 200u);
  EXPECT_EQ(sent.header("x-request-id"), "job-17/step-3");
  ASSERT_TRUE(server_->wait_for_line("http GET /api/meshes/pillar 200 ")) << server_->log();
  EXPECT_TRUE(server_->wait_for_line(" ms request job-17/step-3")) << server_->log();

  const std::regex hex16("[0-9a-f]{16}");
  const HttpResult made = http_get(port_, "/api/meshes/nothing");
  EXPECT_EQ(made.status, 404u);
  EXPECT_TRUE(std::regex_match(made.header("x-request-id"), hex16)) << made.header("x-request-id");
  EXPECT_TRUE(server_->wait_for_line("http GET /api/meshes/nothing 404 ")) << server_->log();
  EXPECT_TRUE(server_->wait_for_line("request " + made.header("x-request-id"))) << server_->log();
  // An id a log line or a header could not carry is replaced; static files get one, unlogged.
  const HttpResult replaced = http_request(port_, http::verb::get, "/api/meshes", "", "",
                                           {{"X-Request-Id", std::string(200, 'x')}});
  EXPECT_TRUE(std::regex_match(replaced.header("x-request-id"), hex16));
  const HttpResult page = http_get(port_, "/index.html");
  EXPECT_TRUE(std::regex_match(page.header("x-request-id"), hex16));
  EXPECT_EQ(server_->log().find("http GET /index.html"), std::string::npos);
}

TEST_F(HttpTest, StaticFilesAndNoTraversal) {
  const HttpResult index = http_get(port_, "/");
  EXPECT_EQ(index.status, 200u);
  EXPECT_NE(index.body.find("editor"), std::string::npos);
  EXPECT_NE(index.content_type.find("text/html"), std::string::npos);
  const HttpResult js = http_get(port_, "/assets/app.js");
  EXPECT_EQ(js.status, 200u);
  EXPECT_NE(js.content_type.find("javascript"), std::string::npos);
  for (const char* target :
       {"/../secret.txt", "/%2e%2e/secret.txt", "/assets/../../secret.txt",
        "/assets/%2E%2E/%2E%2E/secret.txt", "/..%2fsecret.txt", "/missing.js"}) {
    const HttpResult r = http_get(port_, target);
    EXPECT_EQ(r.status, 404u) << target;
    EXPECT_EQ(r.body.find("secret"), std::string::npos) << target;
  }
}

TEST_F(HttpTest, LimitsAnswerClearlyAndLoseNothing) {
  // Over --max-upload-bytes (200000).
  const HttpResult big =
      http_request(port_, http::verb::put, "/api/meshes/big?format=off", std::string(300000, ' '));
  EXPECT_EQ(big.status, 413u);
  EXPECT_EQ(big.parsed()["error"]["code"], "too_large");
  // Over --max-vertices (2000): a pillar with more vertices.
  PillarOptions options;
  options.across = 8;
  options.along = 64;
  const std::string many = write_mesh(make_square_pillar(options), MeshFormat::off);
  ASSERT_LT(many.size(), 200000u);
  ASSERT_GT(make_square_pillar(options).vertex_count(), 2000u);
  const HttpResult too_many =
      http_request(port_, http::verb::put, "/api/meshes/many?format=off", many);
  EXPECT_EQ(too_many.status, 413u) << too_many.body;
  EXPECT_EQ(too_many.parsed()["error"]["code"], "too_large");
  // --max-meshes 4: the pillar plus three uploads fit, the fifth does not.
  const std::string small = pillar_off(4);
  for (int k = 0; k < 3; ++k) {
    EXPECT_EQ(
        http_request(port_, http::verb::put,
                     "/api/meshes/s" + std::to_string(k) + "?format=off&inner=4&outer=8", small)
            .status,
        201u);
  }
  const HttpResult full =
      http_request(port_, http::verb::put, "/api/meshes/s9?format=off&inner=4&outer=8", small);
  EXPECT_EQ(full.status, 503u);
  EXPECT_EQ(full.parsed()["error"]["code"], "too_many_meshes");
  EXPECT_EQ(http_get(port_, "/api/meshes").parsed()["meshes"].size(), 4u);
  EXPECT_EQ(http_get(port_, "/healthz").status, 200u);
}

/// The positions of a binary PLY export of `id` (exact float32), through a file in `dir`.
// GET /api/meshes/{id}/weights?point=K on a demo mesh, every K. Oracles: each buffer decodes as
// PROTOCOL.md 3 lays it out (protocol/weight_column.hpp: 12 + 8n bytes, ids ascending, weights
// in (0, 1]); ids below the vertex count; over all columns, each vertex's weights sum to 1 (the
// partition of unity of eq. 3, which no column alone can fake); and moving point K by d moves
// exactly the vertices of its column, each by w_iK d (eq. 4), the reply's "changed" being n.
TEST(HttpWeights, EveryColumnOfADemoMeshDecodesSumsToOneAndIsWhatAMoveMoves) {
  TempDir dir;
  ServerProcess server({"--inner", "8", "--outer", "16"});
  ASSERT_TRUE(server.wait_for_line("mesh bunny ready", 20s)) << server.log();
  const std::uint16_t port = server.port();
  const json details = http_get(port, "/api/meshes/bunny").parsed();
  const std::size_t vertices = details["vertices"].get<std::size_t>();
  const std::size_t points = details["control_points"].size();
  ASSERT_GT(points, 2u) << details.dump();

  std::vector<double> row_sum(vertices, 0);
  std::vector<protocol::DecodedWeightColumn> columns;
  for (std::size_t k = 0; k < points; ++k) {
    const std::string target = "/api/meshes/bunny/weights?point=" + std::to_string(k);
    const HttpResult answer = http_get(port, target);
    ASSERT_EQ(answer.status, 200u) << target << ": " << answer.body;
    EXPECT_EQ(answer.content_type, "application/octet-stream");
    auto decoded = protocol::decode_weight_column(answer.body);
    ASSERT_TRUE(decoded.ok()) << target << ": " << decoded.error().message;
    const protocol::DecodedWeightColumn& column = decoded.value();
    EXPECT_EQ(column.point, k);
    EXPECT_EQ(answer.body.size(), 12 + 8 * column.vertices.size());
    for (std::size_t i = 0; i < column.vertices.size(); ++i) {
      ASSERT_LT(column.vertices[i], vertices) << target;
      row_sum[column.vertices[i]] += column.weights[i];
    }
    columns.push_back(std::move(decoded).value());
  }
  for (std::size_t v = 0; v < vertices; ++v) {
    ASSERT_NEAR(row_sum[v], 1.0, 1e-5) << "vertex " << v << ": its weights over all points";
  }
  // HEAD: the same length, no body.
  const HttpResult head = http_request(port, http::verb::head, "/api/meshes/bunny/weights?point=0");
  EXPECT_EQ(head.status, 200u);
  EXPECT_EQ(head.body, "");
  EXPECT_EQ(head.header("content-length"), std::to_string(12 + 8 * columns[0].vertices.size()));

  // A move of point K by d: the reply's changed is n; the column's vertices move by w_iK d, the
  // others not at all; undone after.
  const std::vector<float> rest = downloaded_positions(port, "bunny");
  ASSERT_EQ(rest.size(), 3 * vertices);
  const float d = 0.5f;
  for (const std::size_t k : {std::size_t{0}, points / 2, points - 1}) {
    const protocol::DecodedWeightColumn& column = columns[k];
    const HttpResult moved = http_request(
        port, http::verb::post, "/api/meshes/bunny/commands",
        json({{"op", "move"}, {"points", {{{"point", k}, {"by", {0, d, 0}}}}}}).dump());
    ASSERT_EQ(moved.status, 200u) << moved.body;
    EXPECT_EQ(moved.parsed()["changed"], column.vertices.size()) << "point " << k;
    const std::vector<float> after = downloaded_positions(port, "bunny");
    std::vector<float> weight(vertices, 0);
    for (std::size_t i = 0; i < column.vertices.size(); ++i) {
      weight[column.vertices[i]] = column.weights[i];
    }
    for (std::size_t v = 0; v < vertices; ++v) {
      for (int c = 0; c < 3; ++c) {
        const double want = c == 1 ? double(weight[v]) * d : 0.0;
        ASSERT_NEAR(after[3 * v + c] - rest[3 * v + c], want, 1e-5)
            << "point " << k << ", vertex " << v << ", coordinate " << c;
      }
    }
    ASSERT_EQ(http_request(port, http::verb::post, "/api/meshes/bunny/commands", R"({"op":"undo"})")
                  .status,
              200u);
  }

  // Errors, as JSON with the statuses of PROTOCOL.md 1.4.
  const auto expect_error = [&](const std::string& target, unsigned status, const char* code) {
    const HttpResult answer = http_get(port, target);
    EXPECT_EQ(answer.status, status) << target << ": " << answer.body;
    EXPECT_EQ(answer.content_type, "application/json") << target;
    EXPECT_EQ(answer.parsed()["error"]["code"], code) << target << ": " << answer.body;
  };
  for (const char* query :
       {"", "?point=", "?point=x", "?point=-1", "?point=+1", "?point=1.0", "?point=1e2",
        "?point=%201", "?point=4294967296", "?point=99999999999999999999999", "?point=1&point=2",
        "?points=1", "?point=1&format=obj"}) {
    expect_error(std::string("/api/meshes/bunny/weights") + query, 400, "bad_argument");
  }
  expect_error("/api/meshes/bunny/weights?point=" + std::to_string(points), 400,
               "unknown_control_point");
  expect_error("/api/meshes/bunny/weights?point=4294967295", 400, "unknown_control_point");
  expect_error("/api/meshes/no-such-mesh/weights?point=0", 404, "unknown_mesh");
  const HttpResult post =
      http_request(port, http::verb::post, "/api/meshes/bunny/weights?point=0", "{}");
  EXPECT_EQ(post.status, 405u);
  EXPECT_EQ(post.allow, "GET, HEAD");
  EXPECT_EQ(server.terminate(SIGINT), 0);
}

// POST /api/meshes/{id}/twist-region. Oracles: core's twist_region on the mesh as downloaded
// (positions and triangles) gives the same ids and weights (rounded to float); the twist then
// sent changes that many vertices ("changed") and moves none outside the region; after an edit
// the header's revision and the region follow the mesh.
TEST(HttpTwistRegion, IsTheRegionCoreFindsAndWhatTheNextTwistMoves) {
  ServerProcess server({"--inner", "8", "--outer", "16"});
  ASSERT_TRUE(server.wait_for_line("mesh bunny ready", 20s)) << server.log();
  const std::uint16_t port = server.port();
  const auto download = [&] {
    const HttpResult r = http_get(port, "/api/meshes/bunny/mesh?format=ply");
    EXPECT_EQ(r.status, 200u);
    return read_mesh(r.body, MeshFormat::ply, "download");
  };
  const Box3 box = bounding_box(download());
  const double cx = (box.min[0] + box.max[0]) / 2, cz = (box.min[2] + box.max[2]) / 2;
  const double height = box.max[1] - box.min[1];
  const json from = {cx, box.min[1], cz}, to = {cx, box.max[1], cz};
  const std::vector<json> twists{
      {{"op", "twist"}, {"from", from}, {"to", to}, {"angle", 0}, {"limits", {0.2, 0.8}}},
      {{"op", "twist"},
       {"from", from},
       {"to", to},
       {"angle", 0},
       {"region", {{"mode", "paper"}, {"distance", 0.2 * height}}}},
      {{"op", "twist"},
       {"from", from},
       {"to", to},
       {"start_angle", 0.1},
       {"end_angle", 0.2},
       {"falloff", 0},
       {"gesture", "ignored"},
       {"id", 5}}};
  std::uint64_t revision = 0;
  for (const json& twist : twists) {
    SCOPED_TRACE(twist.dump());
    const Mesh before = download();
    const HttpResult r =
        http_request(port, http::verb::post, "/api/meshes/bunny/twist-region", twist.dump());
    ASSERT_EQ(r.status, 200u) << r.body;
    EXPECT_EQ(r.content_type, "application/octet-stream");
    EXPECT_EQ(r.header("x-deformd-revision"), std::to_string(revision));
    const auto decoded = protocol::decode_twist_region(r.body);
    ASSERT_TRUE(decoded.ok()) << decoded.error().message;
    const auto parsed = protocol::parse_command(twist);
    ASSERT_TRUE(parsed.ok());
    const TwistCommand& command = std::get<TwistCommand>(parsed.value().command.body);
    const TwistRegion expected =
        twist_region(before.positions.data(), before.vertex_count(), before.triangles, command.axis,
                     command.options.region);
    ASSERT_FALSE(expected.vertices.empty());
    EXPECT_EQ(decoded.value().vertices, expected.vertices);
    const std::vector<float> weights(expected.weight.begin(), expected.weight.end());
    EXPECT_EQ(decoded.value().weights, weights);
    EXPECT_EQ(download().positions, before.positions) << "asking moves nothing";

    json applied = twist;
    applied.erase("gesture");
    if (applied.contains("angle")) applied["angle"] = 0.6;
    const HttpResult done =
        http_request(port, http::verb::post, "/api/meshes/bunny/commands", applied.dump());
    ASSERT_EQ(done.status, 200u) << done.body;
    EXPECT_EQ(done.parsed()["changed"], expected.vertices.size());
    ++revision;
    const Mesh after = download();
    std::vector<bool> in_region(before.vertex_count(), false);
    for (const std::uint32_t v : expected.vertices) in_region[v] = true;
    std::size_t moved = 0;
    for (std::size_t v = 0; v < before.vertex_count(); ++v) {
      const bool changed =
          std::memcmp(&after.positions[3 * v], &before.positions[3 * v], 3 * sizeof(float)) != 0;
      moved += changed ? 1 : 0;
      EXPECT_TRUE(!changed || in_region[v]) << "vertex " << v << " moved outside the region";
    }
    EXPECT_GT(moved, 0u);
  }

  // Refused as the twist would be; a command that is not a twist; not JSON; no such mesh.
  const auto post = [&](const std::string& target, const std::string& body,
                        const std::string& type) {
    return http_request(port, http::verb::post, target, body, type);
  };
  json flat = twists[0];
  flat["to"] = flat["from"];
  const HttpResult zero = post("/api/meshes/bunny/twist-region", flat.dump(), "");
  EXPECT_EQ(zero.status, 400u);
  EXPECT_EQ(zero.parsed()["error"]["code"], "bad_argument") << zero.body;
  json tiny = twists[1];
  tiny["region"]["distance"] = 1e-9;  // d_l / (0.8 d) influence points: far over the bound
  const HttpResult many = post("/api/meshes/bunny/twist-region", tiny.dump(), "");
  EXPECT_EQ(many.status, 413u) << many.body;
  EXPECT_EQ(many.parsed()["error"]["code"], "too_large") << many.body;
  const HttpResult move = post("/api/meshes/bunny/twist-region",
                               R"({"op":"move","points":[{"point":1,"by":[0,1,0]}]})", "");
  EXPECT_EQ(move.status, 400u);
  EXPECT_EQ(move.parsed()["error"]["code"], "bad_argument");
  EXPECT_EQ(post("/api/meshes/bunny/twist-region", twists[0].dump(), "text/plain").status, 415u);
  EXPECT_EQ(post("/api/meshes/bunny/twist-region", "{", "").parsed()["error"]["code"], "bad_json");
  EXPECT_EQ(post("/api/meshes/nothing/twist-region", twists[0].dump(), "").status, 404u);
  EXPECT_EQ(http_get(port, "/api/meshes/bunny").parsed()["revision"], revision)
      << "nothing the previews did is an edit";
}

TEST(HttpDemo, ServesTheDemoMeshesAndAPlainPageWithoutAWebClient) {
  TempDir dir;
  std::filesystem::create_directories(dir.file("empty"));
  ServerProcess server({"--inner", "8", "--outer", "16", "--web-root", dir.file("empty")});
  ASSERT_TRUE(server.wait_for_line("mesh bunny ready", 20s)) << server.log();
  ASSERT_TRUE(server.wait_for_line("mesh pillar ready", 20s)) << server.log();
  const json list = http_get(server.port(), "/api/meshes").parsed();
  ASSERT_EQ(list["meshes"].size(), 2u);
  EXPECT_EQ(list["meshes"][0]["id"], "bunny");
  EXPECT_EQ(list["meshes"][0]["vertices"], 1839);
  EXPECT_EQ(list["meshes"][1]["id"], "pillar");
  const HttpResult page = http_get(server.port(), "/");
  EXPECT_EQ(page.status, 200u);
  EXPECT_NE(page.body.find("deformd"), std::string::npos);
  EXPECT_EQ(server.terminate(SIGINT), 0);
  EXPECT_NE(server.log().find("stopping (SIGINT)"), std::string::npos);
}

}  // namespace
}  // namespace deformd::test
