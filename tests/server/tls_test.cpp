// TLS (--tls-cert, --tls-key) against the real server: a certificate the test makes with
// openssl, an HTTPS request, a WSS session that edits and receives its DELTA, and a plain
// client that gets nothing and does not hurt the server.

#include <sys/wait.h>
#include <chrono>
#include <stdexcept>
#include <thread>

#include "tls_client.hpp"

namespace deformd::test {
namespace {

const std::string token = "tls-edit-token-0123456789";

class Tls : public ::testing::Test {
 protected:
  void SetUp() override {
    certificate_ = make_certificate(dir_);
    server_ = std::make_unique<ServerProcess>(
        std::vector<std::string>{"--mesh", write_small_pillar(dir_), "--inner", "16", "--outer",
                                 "32", "--tls-cert", certificate_.cert, "--tls-key",
                                 certificate_.key},
        std::vector<std::string>{"DEFORMD_TOKEN=" + token});
    ASSERT_TRUE(server_->wait_for_line("mesh pillar ready")) << server_->log();
    ctx_ = client_context(certificate_.cert);
  }

  TempDir dir_;
  Certificate certificate_;
  std::unique_ptr<ServerProcess> server_;
  std::unique_ptr<ssl::context> ctx_;
};

TEST_F(Tls, HttpsAndAWssSessionThatEdits) {
  const std::uint16_t port = server_->port();
  EXPECT_NE(server_->log().find("listening on https://127.0.0.1:" + std::to_string(port) + "/"),
            std::string::npos);
  EXPECT_NE(server_->log().find("editor: https://127.0.0.1:" + std::to_string(port) +
                                "/#token=" + token),
            std::string::npos);
  const HttpResult list = https_request(port, *ctx_, http::verb::get, "/api/meshes", token);
  ASSERT_EQ(list.status, 200u) << list.body;
  EXPECT_EQ(list.parsed()["meshes"][0]["id"], "pillar");
  EXPECT_EQ(https_request(port, *ctx_, http::verb::get, "/api/meshes", "").status, 401u);

  // WSS, as a browser on the page's own origin (https://HOST) sends it.
  const std::string host = "127.0.0.1:" + std::to_string(port);
  WssClient ws(port, *ctx_, host, "/ws?mesh=pillar",
               {{"Sec-WebSocket-Protocol", "deformd, deformd.bearer." + token},
                {"Origin", "https://" + host}});
  MeshView view;
  ws.open(view);
  ASSERT_TRUE(view.have_positions);
  const std::vector<float> rest = view.positions;
  ws.send(json::parse(R"({"op":"move","id":2,"points":[{"id":0,"by":[0,0,0.5]}]})"));
  const json reply = ws.read().parsed();
  EXPECT_EQ(reply["revision"], 1) << reply.dump();
  const Message delta = ws.read();
  ASSERT_TRUE(delta.binary);
  const auto decoded = protocol::decode_frame(delta.data);
  ASSERT_TRUE(decoded.ok());
  EXPECT_EQ(decoded.value().type, protocol::FrameType::delta);
  view.apply(delta.data);
  EXPECT_NE(view.positions, rest);
  EXPECT_EQ(view.revision, 1u);
  // The HTTP API sees the WSS edit.
  EXPECT_EQ(
      https_request(port, *ctx_, http::verb::get, "/api/meshes/pillar", token).parsed()["revision"],
      1);
  // http:// is another origin than this server's own.
  EXPECT_THROW(WssClient(port, *ctx_, host, "/ws?mesh=pillar",
                         {{"Authorization", "Bearer " + token}, {"Origin", "http://" + host}}),
               std::runtime_error);
}

TEST_F(Tls, PlainClientsGetNothingAndDoNotHurt) {
  const std::uint16_t port = server_->port();
  // Plain HTTP to a TLS port: no answer (the connection closes), and the server goes on.
  EXPECT_THROW(http_get(port, "/healthz"), std::runtime_error);
  // A client that does not trust the certificate fails its handshake.
  ssl::context untrusting(ssl::context::tls_client);
  untrusting.set_verify_mode(ssl::verify_peer);
  EXPECT_THROW(https_request(port, untrusting, http::verb::get, "/healthz", ""),
               std::runtime_error);
  // The untrusting client gives up on its side first; the server counts the failure when it
  // sees the connection go, which may be a moment later.
  double failures = 0;
  for (int i = 0; i < 100 && failures < 2; ++i) {
    if (i > 0) std::this_thread::sleep_for(std::chrono::milliseconds(20));
    const HttpResult metrics = https_request(port, *ctx_, http::verb::get, "/metrics", token);
    ASSERT_EQ(metrics.status, 200u);
    failures = metric_value(metrics.body, "deformd_tls_handshake_failures_total");
  }
  EXPECT_GE(failures, 2);
  EXPECT_EQ(https_request(port, *ctx_, http::verb::get, "/healthz", "").status, 200u);
}

TEST(TlsStartUp, UnusableCertificateOrKeyIsNamed) {
  TempDir dir;
  const Certificate c = make_certificate(dir);
  TempDir other_dir;
  const Certificate other = make_certificate(other_dir);
  const std::string missing = dir.file("missing.pem");
  const auto run = [](const std::string& cert, const std::string& key) {
    const std::string command = std::string("timeout 20 ") + DEFORMD_BINARY +
                                " serve --port 0 --tls-cert " + cert + " --tls-key " + key +
                                " 2>&1";
    FILE* pipe = popen(command.c_str(), "r");
    std::string out;
    char buffer[512];
    while (pipe && fgets(buffer, sizeof buffer, pipe)) out += buffer;
    const int status = pipe ? pclose(pipe) : -1;
    return std::make_pair(WIFEXITED(status) ? WEXITSTATUS(status) : -1, out);
  };
  const auto [missing_status, missing_out] = run(missing, c.key);
  EXPECT_EQ(missing_status, 1);
  EXPECT_NE(missing_out.find("--tls-cert " + missing), std::string::npos) << missing_out;
  const auto [key_status, key_out] = run(c.cert, c.cert);
  EXPECT_EQ(key_status, 1);
  EXPECT_NE(key_out.find("--tls-key " + c.cert), std::string::npos) << key_out;
  const auto [pair_status, pair_out] = run(c.cert, other.key);
  EXPECT_EQ(pair_status, 1);
  EXPECT_NE(pair_out.find("--tls-key " + other.key), std::string::npos) << pair_out;
}

}  // namespace
}  // namespace deformd::test
