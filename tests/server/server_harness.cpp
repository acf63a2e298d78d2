#include "server_harness.hpp"

#include <fcntl.h>
#include <signal.h>
#include <sys/prctl.h>
#include <sys/wait.h>
#include <unistd.h>

#include <algorithm>
#include <cctype>
#include <cstdlib>
#include <regex>
#include <stdexcept>

#include "beast_harness.hpp"

namespace deformd::test {
namespace {

/// With DEFORMD_RECORD_REQUESTS naming a file, appends `{"via":VIA,"version":V,"text":TEXT}`
/// and a newline to it, in one write (O_APPEND: whole lines from parallel tests): what the
/// protocol_schema test checks against the schemas afterwards. Texts over 64 KiB (the tests of
/// size limits) are counted, not kept. Never fails a test.
void record_request(std::string_view via, int version, const std::string& text) {
  static const char* const path = std::getenv("DEFORMD_RECORD_REQUESTS");
  if (path == nullptr || *path == '\0') return;
  json line{{"via", via}, {"version", version}};
  if (text.size() <= 65536) {
    line["text"] = text;
  } else {
    line["bytes"] = text.size();
  }
  const std::string bytes = line.dump(-1, ' ', false, json::error_handler_t::replace) + "\n";
  const int fd = ::open(path, O_WRONLY | O_CREAT | O_APPEND | O_CLOEXEC, 0644);
  if (fd < 0) return;
  [[maybe_unused]] const ssize_t written = ::write(fd, bytes.data(), bytes.size());
  ::close(fd);
}

}  // namespace

TempDir::TempDir() {
  std::string pattern = (std::filesystem::temp_directory_path() / "deformd-test-XXXXXX").string();
  if (!mkdtemp(pattern.data())) throw std::runtime_error("mkdtemp failed");
  path_ = pattern;
}

TempDir::~TempDir() {
  std::error_code ignored;
  std::filesystem::remove_all(path_, ignored);
}

std::string write_small_pillar(const TempDir& dir, const std::string& name) {
  PillarOptions options;
  options.across = 4;
  options.along = 12;
  const std::string path = dir.file(name);
  write_mesh(make_square_pillar(options), path);
  return path;
}

ServerProcess::ServerProcess(const std::vector<std::string>& args,
                             const std::vector<std::string>& env) {
  int fds[2];
  if (pipe(fds) != 0) throw std::runtime_error("pipe failed");
  std::vector<std::string> argv_strings{DEFORMD_BINARY, "serve",  "--host",
                                        "127.0.0.1",    "--port", "0"};
  argv_strings.insert(argv_strings.end(), args.begin(), args.end());
  // Memory only unless the test gives a data directory: tests must not see each other's meshes.
  const auto has = [&](const char* flag) {
    return std::any_of(args.begin(), args.end(),
                       [&](const std::string& a) { return a.rfind(flag, 0) == 0; });
  };
  if (!has("--data-dir") && !has("--ephemeral")) argv_strings.push_back("--ephemeral");
  pid_ = fork();
  if (pid_ < 0) throw std::runtime_error("fork failed");
  if (pid_ == 0) {
    // Dies with the test process, even when that one aborts: an orphaned server would keep
    // the test's output open and ctest waiting.
    prctl(PR_SET_PDEATHSIG, SIGKILL);
    dup2(fds[1], STDERR_FILENO);
    close(fds[0]);
    close(fds[1]);
    for (const std::string& entry : env) putenv(const_cast<char*>(entry.c_str()));
    std::vector<char*> argv;
    for (auto& s : argv_strings) argv.push_back(s.data());
    argv.push_back(nullptr);
    execv(argv[0], argv.data());
    _exit(127);
  }
  close(fds[1]);
  reader_ = std::thread([this, fd = fds[0]] {
    char buffer[4096];
    for (;;) {
      const ssize_t n = read(fd, buffer, sizeof buffer);
      if (n <= 0) break;
      std::lock_guard lock(mutex_);
      log_.append(buffer, static_cast<std::size_t>(n));
      changed_.notify_all();
    }
    close(fd);
    std::lock_guard lock(mutex_);
    eof_ = true;
    changed_.notify_all();
  });
  // The port is read while the log is locked: the reader thread may grow the log after.
  const std::regex listening(R"(listening on https?://127\.0\.0\.1:(\d+)/)");
  const auto read_port = [&](const std::string& log) {
    std::smatch match;
    if (!std::regex_search(log, match, listening)) return false;
    port_ = static_cast<std::uint16_t>(std::stoi(match[1].str()));
    return true;
  };
  if (!wait_for_log(read_port, 20s)) {
    stop_child(SIGKILL);
    if (reader_.joinable()) reader_.join();
    throw std::runtime_error("the server did not start; its log:\n" + log());
  }
}

ServerProcess::~ServerProcess() {
  if (pid_ > 0) stop_child(SIGKILL);
  if (reader_.joinable()) reader_.join();
}

std::string ServerProcess::log() const {
  std::lock_guard lock(mutex_);
  return log_;
}

bool ServerProcess::wait_for_line(const std::string& text, std::chrono::milliseconds timeout) {
  return wait_for_log([&](const std::string& log) { return log.find(text) != std::string::npos; },
                      timeout);
}

int ServerProcess::terminate(int signal, std::chrono::milliseconds timeout) {
  if (pid_ <= 0) return -1;
  kill(pid_, signal);
  const auto deadline = std::chrono::steady_clock::now() + timeout;
  int status = 0;
  while (std::chrono::steady_clock::now() < deadline) {
    if (waitpid(pid_, &status, WNOHANG) == pid_) {
      pid_ = -1;
      return WIFEXITED(status) ? WEXITSTATUS(status) : 128 + WTERMSIG(status);
    }
    std::this_thread::sleep_for(20ms);
  }
  stop_child(SIGKILL);
  return -1;
}

void ServerProcess::stop_child(int signal) {
  kill(pid_, signal);
  int status = 0;
  waitpid(pid_, &status, 0);
  pid_ = -1;
}

struct WsClient::Impl {
  net::io_context io;
  websocket::stream<beast::tcp_stream> ws{io};
  websocket::response_type upgrade_response;
  beast::flat_buffer buffer;
};

WsClient::WsClient(std::uint16_t port, const std::string& target, int receive_buffer,
                   const Headers& headers)
    : impl_(std::make_unique<Impl>()) {
  auto& ws = impl_->ws;
  auto& io = impl_->io;
  auto& stream = beast::get_lowest_layer(ws);
  stream.socket().open(net::ip::tcp::v4());
  if (receive_buffer > 0) {
    stream.socket().set_option(net::socket_base::receive_buffer_size(receive_buffer));
  }
  const net::ip::tcp::endpoint endpoint(net::ip::make_address("127.0.0.1"), port);
  if (auto ec = run_bounded(
          io, stream, [&](auto h) { stream.async_connect(endpoint, h); }, 5s)) {
    throw std::runtime_error("connect: " + ec.message());
  }
  ws.set_option(websocket::stream_base::decorator([headers](websocket::request_type& req) {
    for (const auto& [name, value] : headers) req.set(name, value);
  }));
  std::string host = "127.0.0.1";
  for (const auto& [name, value] : headers) {
    if (name == "Host") host = value;
  }
  if (auto ec = run_bounded(
          io, stream, [&](auto h) { ws.async_handshake(impl_->upgrade_response, host, target, h); },
          5s)) {
    throw std::runtime_error("handshake: " + ec.message() + " (HTTP " +
                             std::to_string(impl_->upgrade_response.result_int()) + ")");
  }
}

WsClient::~WsClient() = default;

std::string WsClient::upgrade_header(const std::string& name) const {
  return std::string(impl_->upgrade_response[name]);
}

void WsClient::send(const std::string& data, bool binary) {
  if (!binary) {
    record_request("ws", version_, data);
    // The version the next requests speak (PROTOCOL.md section 0).
    const json sent = json::parse(data, nullptr, false);
    if (sent.is_object() && sent.value("op", json()) == "hello" && sent.contains("version") &&
        sent["version"].is_number_integer()) {
      const auto version = sent["version"].get<std::int64_t>();
      if (version == 1 || version == 2) version_ = static_cast<int>(version);
    }
  }
  auto& ws = impl_->ws;
  ws.binary(binary);
  auto& stream = beast::get_lowest_layer(ws);
  if (auto ec = run_bounded(
          impl_->io, stream, [&](auto h) { ws.async_write(net::buffer(data), h); }, 10s)) {
    throw std::runtime_error("write: " + ec.message());
  }
}

std::optional<Message> WsClient::read(std::chrono::milliseconds timeout) {
  auto& ws = impl_->ws;
  impl_->buffer.clear();
  auto& stream = beast::get_lowest_layer(ws);
  const auto ec = run_bounded(
      impl_->io, stream, [&](auto h) { ws.async_read(impl_->buffer, h); }, timeout);
  if (ec) {
    last_error_ = ec;
    return std::nullopt;
  }
  return Message{ws.got_binary(), beast::buffers_to_string(impl_->buffer.data())};
}

json WsClient::read_json(std::chrono::milliseconds timeout) {
  auto m = read(timeout);
  if (!m) throw std::runtime_error("no message: " + last_error_.message());
  if (m->binary) throw std::runtime_error("expected text, got a binary frame");
  return m->parsed();
}

bool WsClient::is_open() const {
  return impl_->ws.is_open();
}

void MeshView::apply(const std::string& bytes) {
  const auto decoded = protocol::decode_frame(bytes);
  ASSERT_TRUE(decoded.ok()) << decoded.error().message;
  const auto& f = decoded.value();
  switch (f.type) {
    case protocol::FrameType::triangles:
      triangles = f.indices;
      break;
    case protocol::FrameType::positions:
      positions = exact = f.positions;
      revision = exact_revision = f.revision;
      have_positions = true;
      break;
    case protocol::FrameType::delta:
      ASSERT_TRUE(have_positions);
      ASSERT_EQ(f.base_revision, exact_revision) << "delta does not follow the client's state";
      ASSERT_EQ(exact.size(), 3u * f.vertex_count);
      for (std::size_t k = 0; k < f.indices.size(); ++k) {
        for (int c = 0; c < 3; ++c) exact[3 * f.indices[k] + c] = f.positions[3 * k + c];
      }
      positions = exact;
      revision = exact_revision = f.revision;
      break;
    case protocol::FrameType::compact:
      ASSERT_TRUE(have_positions);
      ASSERT_EQ(f.base_revision, exact_revision) << "compact frame of another base";
      ASSERT_TRUE(protocol::apply_compact(f, exact, positions));
      revision = f.revision;
      ++compact_frames;
      break;
  }
}

json open_mesh(WsClient& client, MeshView& view, const std::string& mesh) {
  const json reply = client.request({{"op", "open"}, {"mesh", mesh}, {"id", "open"}});
  EXPECT_EQ(reply.value("ok", false), true) << reply.dump();
  EXPECT_EQ(reply["state"], "ready") << reply.dump();
  const json metadata = client.read_json();
  // Version 1 names a push by "op", version 2 by "type".
  EXPECT_EQ(metadata.contains("type") ? metadata["type"] : metadata["op"], "metadata");
  for (int k = 0; k < 2; ++k) {
    auto m = client.read();
    if (!m || !m->binary) {
      ADD_FAILURE() << "expected the binary frames after metadata";
      return metadata;
    }
    view.apply(m->data);
  }
  return metadata;
}

json command(WsClient& client, MeshView& view, const json& cmd) {
  const json reply = client.request(cmd);
  if (reply.contains("error")) return reply;
  auto frame = client.read();
  if (!frame || !frame->binary) {
    ADD_FAILURE() << "expected a binary frame after " << reply.dump();
    return reply;
  }
  view.apply(frame->data);
  EXPECT_EQ(view.revision, reply["revision"].get<std::uint64_t>());
  return reply;
}

std::string natural_content_type(http::verb method, const std::string& target) {
  if (method != http::verb::post && method != http::verb::put) return "";
  if (target.find("/commands") != std::string::npos ||
      target.find("/twist-region") != std::string::npos) {
    return "application/json";
  }
  if (target.find("format=") != std::string::npos) return "application/octet-stream";
  return "";
}

HttpResult http_request(std::uint16_t port, http::verb method, const std::string& target,
                        const std::string& body, const std::string& content_type,
                        const Headers& headers) {
  net::io_context io;
  beast::tcp_stream stream(io);
  const net::ip::tcp::endpoint endpoint(net::ip::make_address("127.0.0.1"), port);
  if (auto ec = run_bounded(
          io, stream, [&](auto h) { stream.async_connect(endpoint, h); }, 5s)) {
    throw std::runtime_error("connect: " + ec.message());
  }
  http::request<http::string_body> req{method, target, 11};
  req.set(http::field::host, "127.0.0.1");
  const std::string type =
      content_type.empty() ? natural_content_type(method, target) : content_type;
  if (!type.empty() && type != "-") req.set(http::field::content_type, type);
  for (const auto& [name, value] : headers) req.set(name, value);
  req.body() = body;
  req.prepare_payload();
  if (method == http::verb::post && target.find("/commands") != std::string::npos) {
    record_request("http", 1, body);
  }
  if (auto ec = run_bounded(
          io, stream, [&](auto h) { http::async_write(stream, req, h); }, 10s)) {
    // The server may answer and close before reading a body over its limit: read the answer.
    if (ec != net::error::broken_pipe && ec != net::error::connection_reset) {
      throw std::runtime_error("write: " + ec.message());
    }
  }
  beast::flat_buffer buffer;
  http::response_parser<http::string_body> parser;
  parser.body_limit(std::uint64_t{1} << 30);
  if (method == http::verb::head) parser.skip(true);  // a HEAD answer has no body
  if (auto ec = run_bounded(
          io, stream, [&](auto h) { http::async_read(stream, buffer, parser, h); }, 10s)) {
    throw std::runtime_error("read: " + ec.message());
  }
  auto res = parser.release();
  HttpResult result{res.result_int(),
                    res.body(),
                    std::string(res[http::field::content_type]),
                    std::string(res[http::field::allow]),
                    std::string(res[http::field::location]),
                    {}};
  for (const auto& field : res) {
    std::string name(field.name_string());
    for (char& c : name) c = static_cast<char>(std::tolower(static_cast<unsigned char>(c)));
    result.headers[name] = std::string(field.value());
  }
  return result;
}

double metric_value(const std::string& text, const std::string& name) {
  const std::size_t at = text.find("\n" + name + " ");
  if (at == std::string::npos) return -1;
  return std::stod(text.substr(at + name.size() + 2));
}

}  // namespace deformd::test
