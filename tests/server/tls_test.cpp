// TLS (--tls-cert, --tls-key) against the real server: a certificate the test makes with
// openssl, an HTTPS request, a WSS session that edits and receives its DELTA, and a plain
// client that gets nothing and does not hurt the server.

#include <boost/asio/ssl.hpp>
#include <boost/beast/ssl.hpp>
#include <boost/beast/websocket/ssl.hpp>

#include "server_harness.hpp"

namespace deformd::test {
namespace {

namespace ssl = net::ssl;
using TlsStream = beast::ssl_stream<beast::tcp_stream>;

const std::string token = "tls-edit-token-0123456789";

/// A self-signed certificate for 127.0.0.1 (CN and subjectAltName), and its key.
struct Certificate {
  std::string cert, key;
};

Certificate make_certificate(const TempDir& dir) {
  Certificate c{dir.file("cert.pem"), dir.file("key.pem")};
  const std::string command =
      "openssl req -x509 -newkey rsa:2048 -nodes -days 2 -subj /CN=127.0.0.1 "
      "-addext subjectAltName=IP:127.0.0.1 -keyout " + c.key + " -out " + c.cert +
      " 2>" + dir.file("openssl.log");
  if (std::system(command.c_str()) != 0) throw std::runtime_error("openssl req failed");
  return c;
}

/// A client TLS context that trusts exactly `cert` and checks the server's name (127.0.0.1).
std::unique_ptr<ssl::context> client_context(const std::string& cert) {
  auto ctx = std::make_unique<ssl::context>(ssl::context::tls_client);
  ctx->load_verify_file(cert);
  ctx->set_verify_mode(ssl::verify_peer);
  ctx->set_verify_callback(ssl::host_name_verification("127.0.0.1"));
  return ctx;
}

/// Connects and does the TLS handshake; throws on failure.
void connect_tls(net::io_context& io, TlsStream& stream, std::uint16_t port) {
  auto& tcp = beast::get_lowest_layer(stream);
  const net::ip::tcp::endpoint endpoint(net::ip::make_address("127.0.0.1"), port);
  if (auto ec = run_bounded(io, tcp, [&](auto h) { tcp.async_connect(endpoint, h); }, 5s)) {
    throw std::runtime_error("connect: " + ec.message());
  }
  if (auto ec = run_bounded(
          io, tcp, [&](auto h) { stream.async_handshake(ssl::stream_base::client, h); }, 5s)) {
    throw std::runtime_error("TLS handshake: " + ec.message());
  }
}

HttpResult https_request(std::uint16_t port, ssl::context& ctx, http::verb method,
                         const std::string& target, const std::string& body = "",
                         const std::string& type = "") {
  net::io_context io;
  TlsStream stream(io, ctx);
  connect_tls(io, stream, port);
  auto& tcp = beast::get_lowest_layer(stream);
  http::request<http::string_body> req{method, target, 11};
  req.set(http::field::host, "127.0.0.1:" + std::to_string(port));
  req.set(http::field::authorization, "Bearer " + token);
  if (!type.empty()) req.set(http::field::content_type, type);
  req.body() = body;
  req.prepare_payload();
  if (auto ec = run_bounded(io, tcp, [&](auto h) { http::async_write(stream, req, h); }, 5s)) {
    throw std::runtime_error("write: " + ec.message());
  }
  beast::flat_buffer buffer;
  http::response<http::string_body> res;
  if (auto ec = run_bounded(io, tcp, [&](auto h) { http::async_read(stream, buffer, res, h); },
                            10s)) {
    throw std::runtime_error("read: " + ec.message());
  }
  return {res.result_int(), res.body(), std::string(res[http::field::content_type]), "", "", {}};
}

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
  const HttpResult list = https_request(port, *ctx_, http::verb::get, "/api/meshes");
  ASSERT_EQ(list.status, 200u) << list.body;
  EXPECT_EQ(list.parsed()["meshes"][0]["id"], "pillar");

  // WSS: the page's own origin is https://HOST.
  net::io_context io;
  websocket::stream<TlsStream> ws(io, *ctx_);
  connect_tls(io, ws.next_layer(), port);
  ws.set_option(websocket::stream_base::decorator([port](websocket::request_type& req) {
    req.set(http::field::sec_websocket_protocol, "deformd, deformd.bearer." + token);
    req.set(http::field::origin, "https://127.0.0.1:" + std::to_string(port));
  }));
  auto& tcp = beast::get_lowest_layer(ws);
  ASSERT_FALSE(run_bounded(
      io, tcp,
      [&](auto h) { ws.async_handshake("127.0.0.1:" + std::to_string(port), "/ws?mesh=pillar", h); },
      5s));
  beast::flat_buffer buffer;
  auto read = [&]() -> Message {
    buffer.clear();
    if (auto ec = run_bounded(io, tcp, [&](auto h) { ws.async_read(buffer, h); }, 5s)) {
      throw std::runtime_error("read: " + ec.message());
    }
    return {ws.got_binary(), beast::buffers_to_string(buffer.data())};
  };
  auto send = [&](const json& message) {
    const std::string text = message.dump();
    ws.text(true);
    if (auto ec = run_bounded(io, tcp, [&](auto h) { ws.async_write(net::buffer(text), h); }, 5s)) {
      throw std::runtime_error("write: " + ec.message());
    }
  };
  send({{"op", "open"}, {"id", 1}});
  EXPECT_EQ(read().parsed()["ok"], true);
  EXPECT_EQ(read().parsed()["op"], "metadata");
  MeshView view;
  for (int k = 0; k < 2; ++k) {
    const Message frame = read();
    ASSERT_TRUE(frame.binary);
    view.apply(frame.data);
  }
  ASSERT_TRUE(view.have_positions);
  const std::vector<float> rest = view.positions;
  send(json::parse(R"({"op":"move","id":2,"points":[{"id":0,"by":[0,0,0.5]}]})"));
  const json reply = read().parsed();
  EXPECT_EQ(reply["revision"], 1) << reply.dump();
  const Message delta = read();
  ASSERT_TRUE(delta.binary);
  const auto decoded = protocol::decode_frame(delta.data);
  ASSERT_TRUE(decoded.ok());
  EXPECT_EQ(decoded.value().type, protocol::FrameType::delta);
  view.apply(delta.data);
  EXPECT_NE(view.positions, rest);
  EXPECT_EQ(view.revision, 1u);
  // The HTTP API sees the WSS edit.
  EXPECT_EQ(https_request(port, *ctx_, http::verb::get, "/api/meshes/pillar").parsed()["revision"],
            1);
}

TEST_F(Tls, PlainClientsGetNothingAndDoNotHurt) {
  const std::uint16_t port = server_->port();
  // Plain HTTP to a TLS port: no answer (the connection closes), and the server goes on.
  EXPECT_THROW(http_get(port, "/healthz"), std::runtime_error);
  // A client that does not trust the certificate fails its handshake.
  ssl::context untrusting(ssl::context::tls_client);
  untrusting.set_verify_mode(ssl::verify_peer);
  EXPECT_THROW(https_request(port, untrusting, http::verb::get, "/healthz"), std::runtime_error);
  const HttpResult metrics = https_request(port, *ctx_, http::verb::get, "/metrics");
  ASSERT_EQ(metrics.status, 200u);
  EXPECT_GE(metric_value(metrics.body, "deformd_tls_handshake_failures_total"), 2);
  EXPECT_EQ(https_request(port, *ctx_, http::verb::get, "/healthz").status, 200u);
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
