// docs/nginx-tls.conf as it is (names, ports and paths replaced): nginx terminates TLS on a
// loopback port and passes HTTP and WebSocket on to deformd, whose Host, Origin and token rules
// still hold behind it. nginx comes from scripts/setup.sh --services.

#include <signal.h>
#include <sys/prctl.h>
#include <sys/socket.h>
#include <sys/wait.h>

#include <boost/algorithm/string/replace.hpp>
#include <fstream>
#include <iterator>
#include <stdexcept>

#include "tls_client.hpp"

namespace deformd::test {
namespace {

const std::string token = "nginx-edit-token-0123456789";
const std::string public_name = "deformd.example.com";
constexpr const char* nginx_binary = "/usr/sbin/nginx";

/// A free TCP port on 127.0.0.1 (the OS's choice; free when this returns).
std::uint16_t free_port() {
  net::io_context io;
  net::ip::tcp::acceptor acceptor(io, {net::ip::make_address("127.0.0.1"), 0});
  return acceptor.local_endpoint().port();
}

/// True once 127.0.0.1:`port` accepts a connection (within `timeout`).
bool wait_for_port(std::uint16_t port, std::chrono::milliseconds timeout) {
  const auto deadline = std::chrono::steady_clock::now() + timeout;
  while (std::chrono::steady_clock::now() < deadline) {
    net::io_context io;
    net::ip::tcp::socket socket(io);
    beast::error_code ec;
    socket.connect({net::ip::make_address("127.0.0.1"), port}, ec);
    if (!ec) return true;
    std::this_thread::sleep_for(50ms);
  }
  return false;
}

/// nginx in the foreground with `config`, killed when this goes.
class Nginx {
 public:
  explicit Nginx(const std::string& config) {
    pid_ = fork();
    if (pid_ < 0) throw std::runtime_error("fork failed");
    if (pid_ == 0) {
      prctl(PR_SET_PDEATHSIG, SIGKILL);
      execl(nginx_binary, nginx_binary, "-c", config.c_str(), static_cast<char*>(nullptr));
      _exit(127);
    }
  }
  ~Nginx() {
    kill(pid_, SIGKILL);
    int status = 0;
    waitpid(pid_, &status, 0);
  }

 private:
  pid_t pid_ = -1;
};

std::string read_file(const std::string& path) {
  std::ifstream in(path);
  return std::string(std::istreambuf_iterator<char>(in), {});
}

class NginxTls : public ::testing::Test {
 protected:
  void SetUp() override {
    ASSERT_TRUE(std::filesystem::exists(nginx_binary))
        << nginx_binary << " is missing: scripts/setup.sh --services installs it";
    certificate_ = make_certificate(dir_);
    server_ = std::make_unique<ServerProcess>(
        std::vector<std::string>{"--mesh", write_small_pillar(dir_), "--inner", "16", "--outer",
                                 "32", "--allow-host", public_name, "--allow-origin",
                                 "https://" + public_name},
        std::vector<std::string>{"DEFORMD_TOKEN=" + token});
    ASSERT_TRUE(server_->wait_for_line("mesh pillar ready")) << server_->log();

    // The documented site, its names, ports and paths replaced, and nothing else.
    std::string site = read_file(std::string(DEFORMD_SOURCE_DIR) + "/docs/nginx-tls.conf");
    ASSERT_NE(site.find("listen 443 ssl;"), std::string::npos);
    port_ = free_port();
    boost::replace_all(site, "listen 443 ssl;", "listen 127.0.0.1:" + std::to_string(port_) + " ssl;");
    boost::replace_all(site, "/etc/ssl/deformd/fullchain.pem", certificate_.cert);
    boost::replace_all(site, "/etc/ssl/deformd/privkey.pem", certificate_.key);
    boost::replace_all(site, "http://127.0.0.1:8080",
                       "http://127.0.0.1:" + std::to_string(server_->port()));
    std::ofstream(dir_.file("deformd.conf")) << site;
    // The frame a distribution's nginx.conf would give it, in the test's folder.
    const std::string d = dir_.file("");
    std::ofstream(dir_.file("nginx.conf"))
        << "daemon off;\nmaster_process off;\npid " << d << "nginx.pid;\nerror_log " << d
        << "error.log info;\nevents { worker_connections 64; }\nhttp {\n  access_log off;\n"
        << "  client_body_temp_path " << d << "body;\n  proxy_temp_path " << d << "proxy;\n"
        << "  fastcgi_temp_path " << d << "fastcgi;\n  uwsgi_temp_path " << d << "uwsgi;\n"
        << "  scgi_temp_path " << d << "scgi;\n  include " << d << "deformd.conf;\n}\n";
    nginx_ = std::make_unique<Nginx>(dir_.file("nginx.conf"));
    ASSERT_TRUE(wait_for_port(port_, 10s)) << read_file(dir_.file("error.log"));
    ctx_ = client_context(certificate_.cert);
  }

  TempDir dir_;
  Certificate certificate_;
  std::unique_ptr<ServerProcess> server_;
  std::unique_ptr<Nginx> nginx_;
  std::unique_ptr<ssl::context> ctx_;
  std::uint16_t port_ = 0;
};

TEST_F(NginxTls, HttpsAndWssThroughTheDocumentedProxy) {
  // HTTP through the proxy: the token and the public name pass.
  const HttpResult list = https_request(port_, *ctx_, http::verb::get, "/api/meshes", token,
                                        public_name);
  ASSERT_EQ(list.status, 200u) << list.body << read_file(dir_.file("error.log"));
  EXPECT_EQ(list.parsed()["meshes"][0]["id"], "pillar");
  EXPECT_EQ(https_request(port_, *ctx_, http::verb::get, "/api/meshes", "", public_name).status,
            401u);
  EXPECT_EQ(https_request(port_, *ctx_, http::verb::get, "/api/meshes", token, "evil.example")
                .status,
            403u);
  // An upload passes through whole.
  const std::string off = read_file(dir_.file("pillar.off"));
  const HttpResult upload =
      https_request(port_, *ctx_, http::verb::put, "/api/meshes/copy?format=off&inner=4&outer=8",
                    token, public_name, off, "application/octet-stream");
  EXPECT_EQ(upload.status, 201u) << upload.body;

  // WSS through the proxy, as the editor served from https://deformd.example.com opens it.
  WssClient ws(port_, *ctx_, public_name, "/ws?mesh=pillar",
               {{"Sec-WebSocket-Protocol", "deformd, deformd.bearer." + token},
                {"Origin", "https://" + public_name}});
  MeshView view;
  ws.open(view);
  ws.send(json::parse(R"({"op":"move","id":1,"points":[{"id":0,"by":[0,0,0.5]}]})"));
  EXPECT_EQ(ws.read().parsed()["revision"], 1);
  const Message delta = ws.read();
  ASSERT_TRUE(delta.binary);
  view.apply(delta.data);
  EXPECT_EQ(view.revision, 1u);
  EXPECT_EQ(https_request(port_, *ctx_, http::verb::get, "/api/meshes/pillar", token, public_name)
                .parsed()["revision"],
            1);
  // Another site's page is still refused behind the proxy.
  EXPECT_THROW(WssClient(port_, *ctx_, public_name, "/ws?mesh=pillar",
                         {{"Sec-WebSocket-Protocol", "deformd, deformd.bearer." + token},
                          {"Origin", "https://evil.example"}}),
               std::runtime_error);
}

}  // namespace
}  // namespace deformd::test
