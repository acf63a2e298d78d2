// Connection limits of `deformd serve`: idle and slow connections cannot lock clients out. The
// connection cap and the per-address cap are answered at once, before any request; a first
// request must come within --first-request-timeout, a trickled header is cut off, keep-alive
// connections keep --idle-timeout, and accept errors back off.

#include <sys/resource.h>

#include <algorithm>
#include <memory>
#include <string_view>

#include <stdexcept>

#include "beast_harness.hpp"

namespace deformd::test {
namespace {

using Clock = std::chrono::steady_clock;
using tcp = net::ip::tcp;

const std::vector<std::string> small_model{"--inner", "16", "--outer", "32"};

double seconds_since(Clock::time_point start) {
  return std::chrono::duration<double>(Clock::now() - start).count();
}

/// A plain TCP client bound to a loopback `source` address (the server counts connections per
/// address: 127.0.0.2 is another client than 127.0.0.1). Every wait is bounded.
class RawConnection {
 public:
  explicit RawConnection(std::uint16_t port, const std::string& source = "127.0.0.1")
      : stream_(io_) {
    auto& socket = stream_.socket();
    socket.open(tcp::v4());
    socket.bind({net::ip::make_address(source), 0});
    const tcp::endpoint server(net::ip::make_address("127.0.0.1"), port);
    if (auto ec = run_bounded(
            io_, stream_, [&](auto h) { stream_.async_connect(server, h); }, 5s)) {
      throw std::runtime_error("connect: " + ec.message());
    }
    connected_at_ = Clock::now();
  }

  Clock::time_point connected_at() const { return connected_at_; }

  /// Sends `bytes`; false when the server has closed the connection.
  bool send(std::string_view bytes) {
    return !run_bounded(
        io_, stream_, [&](auto h) { net::async_write(stream_, net::buffer(bytes), h); }, 5s);
  }

  /// One HTTP response, or nullopt when none comes within `timeout`.
  std::optional<http::response<http::string_body>> read_response(
      std::chrono::milliseconds timeout = 5s) {
    http::response_parser<http::string_body> parser;
    if (run_bounded(
            io_, stream_, [&](auto h) { http::async_read(stream_, buffer_, parser, h); },
            timeout)) {
      return std::nullopt;
    }
    return parser.release();
  }

  /// GET `target` on this connection (kept alive); the status, or 0 without an answer.
  unsigned get(const std::string& target) {
    if (!send("GET " + target + " HTTP/1.1\r\nHost: 127.0.0.1\r\n\r\n")) return 0;
    const auto response = read_response();
    return response ? response->result_int() : 0;
  }

  /// Waits up to `timeout` for the server to close the connection (reading and dropping what
  /// it sends); true when it did.
  bool wait_closed(std::chrono::milliseconds timeout) {
    const auto deadline = Clock::now() + timeout;
    char scratch[4096];
    while (Clock::now() < deadline) {
      const auto left =
          std::chrono::duration_cast<std::chrono::milliseconds>(deadline - Clock::now());
      const auto ec = run_bounded(
          io_, stream_, [&](auto h) { stream_.async_read_some(net::buffer(scratch), h); },
          std::max(left, std::chrono::milliseconds(1)));
      if (ec == beast::error::timeout) return false;
      if (ec) return true;  // eof, or a reset
    }
    return false;
  }

 private:
  net::io_context io_;
  beast::tcp_stream stream_;
  beast::flat_buffer buffer_;
  Clock::time_point connected_at_;
};

/// GET `target` on a fresh connection from `source`; the status, or 0 without an answer.
unsigned get_from(std::uint16_t port, const std::string& source, const std::string& target) {
  RawConnection connection(port, source);
  return connection.get(target);
}

/// GET /healthz from 127.0.0.1 until it answers `status` (bounded); true when it did.
bool wait_for_health(std::uint16_t port, unsigned status, std::chrono::milliseconds timeout) {
  const auto deadline = Clock::now() + timeout;
  do {
    if (get_from(port, "127.0.0.1", "/healthz") == status) return true;
    std::this_thread::sleep_for(50ms);
  } while (Clock::now() < deadline);
  return false;
}

/// The JSON error of a 503 refusal, checked for its code.
json refusal_error(const std::optional<http::response<http::string_body>>& response) {
  if (!response) {
    ADD_FAILURE() << "no answer";
    return json::object();
  }
  EXPECT_EQ(response->result_int(), 503u);
  const json body = json::parse(response->body(), nullptr, false);
  EXPECT_TRUE(body.is_object()) << response->body();
  if (!body.is_object()) return json::object();
  EXPECT_EQ(body["error"]["code"], "too_many_connections") << response->body();
  return body["error"];
}

std::unique_ptr<ServerProcess> start_server(const TempDir& dir,
                                            const std::vector<std::string>& limits) {
  std::vector<std::string> args{"--mesh", write_small_pillar(dir)};
  args.insert(args.end(), small_model.begin(), small_model.end());
  args.insert(args.end(), limits.begin(), limits.end());
  auto server = std::make_unique<ServerProcess>(args);
  EXPECT_TRUE(server->wait_for_line("mesh pillar ready")) << server->log();
  return server;
}

TEST(Connections, OverTheCapAnsweredAtOnceAndIdleConnectionsDropped) {
  TempDir dir;
  const auto server = start_server(dir, {"--max-connections", "8", "--first-request-timeout", "1"});
  const std::uint16_t port = server->port();
  std::vector<std::unique_ptr<RawConnection>> idle;
  for (int k = 0; k < 8; ++k) idle.push_back(std::make_unique<RawConnection>(port));

  // The 9th is answered without sending anything, well before any timeout, and closed.
  const auto start = Clock::now();
  RawConnection ninth(port);
  const json error = refusal_error(ninth.read_response(900ms));
  EXPECT_LT(seconds_since(start), 0.5);
  EXPECT_NE(error.value("message", "").find("--max-connections 8"), std::string::npos) << error;
  EXPECT_TRUE(ninth.wait_closed(1500ms)) << "a refused connection was kept open";
  // /healthz, from anywhere, is refused quickly too: the cap counts every connection.
  const auto health_start = Clock::now();
  EXPECT_EQ(get_from(port, "127.0.0.2", "/healthz"), 503u);
  EXPECT_LT(seconds_since(health_start), 0.5);

  // The idle ones are closed at the first-request timeout, not the idle timeout (300 s).
  for (auto& connection : idle) {
    EXPECT_TRUE(connection->wait_closed(3s)) << "an idle connection outlived its first request";
    const double lived = seconds_since(connection->connected_at());
    EXPECT_GT(lived, 0.8);
    EXPECT_LT(lived, 2.5);
  }
  EXPECT_TRUE(wait_for_health(port, 200, 2s));
}

TEST(Connections, PerAddressCapCountsHttpAndWebSocketConnections) {
  TempDir dir;
  const auto server = start_server(dir, {"--max-connections-per-address", "4"});
  const std::uint16_t port = server->port();
  // A new connection from 127.0.0.1 that gets an answer to GET /healthz (retried while a
  // closed connection's count is being released); nullptr when it keeps being refused.
  const auto admitted = [&] {
    for (int attempt = 0; attempt < 40; ++attempt) {
      auto connection = std::make_unique<RawConnection>(port);
      if (connection->get("/healthz") == 200) return connection;
      std::this_thread::sleep_for(50ms);
    }
    return std::unique_ptr<RawConnection>();
  };
  const auto admitted_ws = [&] {
    for (int attempt = 0; attempt < 40; ++attempt) {
      try {
        return std::make_unique<WsClient>(port);
      } catch (const std::runtime_error&) {
        std::this_thread::sleep_for(50ms);
      }
    }
    return std::unique_ptr<WsClient>();
  };
  const auto expect_refused = [&] {
    RawConnection fifth(port);
    const json error = refusal_error(fifth.read_response(900ms));
    EXPECT_NE(error.value("message", "").find("--max-connections-per-address 4"), std::string::npos)
        << error;
  };

  std::vector<std::unique_ptr<RawConnection>> held;
  for (int k = 0; k < 4; ++k) held.push_back(std::make_unique<RawConnection>(port));
  expect_refused();
  // Another address is not held up.
  EXPECT_EQ(get_from(port, "127.0.0.2", "/healthz"), 200u);

  // Closing one lets a new one in.
  held.pop_back();
  auto replacement = admitted();
  ASSERT_TRUE(replacement) << "a closed connection's slot was not released";
  held.push_back(std::move(replacement));
  expect_refused();

  // A WebSocket connection counts (across its upgrade), and closing it frees its slot.
  held.pop_back();
  auto ws = admitted_ws();
  ASSERT_TRUE(ws) << "a closed connection's slot was not released";
  EXPECT_TRUE(ws->request({{"op", "hello"}}).contains("session"));
  expect_refused();
  EXPECT_THROW(WsClient{port}, std::runtime_error);
  EXPECT_EQ(get_from(port, "127.0.0.2", "/healthz"), 200u);
  ws.reset();
  replacement = admitted();
  ASSERT_TRUE(replacement) << "a closed WebSocket connection's slot was not released";
  held.push_back(std::move(replacement));
  expect_refused();

  // Every count released exactly once: after all close, exactly 4 fit again.
  held.clear();
  for (int k = 0; k < 4; ++k) {
    auto connection = admitted();
    ASSERT_TRUE(connection) << k;
    held.push_back(std::move(connection));
  }
  expect_refused();
}

TEST(Connections, TrickledHeadersAreCutOffAndTheServerStaysResponsive) {
  TempDir dir;
  const auto server = start_server(dir, {"--first-request-timeout", "2"});
  const std::uint16_t port = server->port();
  // One header byte per 300 ms: the whole header would take about 12 s.
  const std::string request = "GET /healthz HTTP/1.1\r\nHost: 127.0.0.1\r\nAccept: */*\r\n\r\n";
  constexpr int slow_clients = 4;
  std::vector<std::unique_ptr<RawConnection>> slow;
  for (int k = 0; k < slow_clients; ++k) slow.push_back(std::make_unique<RawConnection>(port));
  std::vector<double> cut_after(slow.size(), -1);
  std::size_t sent = 0;
  const auto start = Clock::now();
  while (sent < request.size() && seconds_since(start) < 6 &&
         std::count(cut_after.begin(), cut_after.end(), -1.0) > 0) {
    for (std::size_t k = 0; k < slow.size(); ++k) {
      if (cut_after[k] >= 0) continue;
      if (!slow[k]->send(request.substr(sent, 1)) || slow[k]->wait_closed(300ms / slow_clients)) {
        cut_after[k] = seconds_since(slow[k]->connected_at());
      }
    }
    ++sent;
    if (sent % 3 == 0) {
      EXPECT_EQ(http_get(port, "/healthz").status, 200u);
    }
  }
  EXPECT_LT(sent, request.size()) << "a trickled header was read to its end";
  for (const double t : cut_after) {
    EXPECT_GT(t, 1.7) << "cut off before the first-request timeout";
    EXPECT_LT(t, 3.5) << "not cut off at the first-request timeout";
  }
  EXPECT_EQ(http_get(port, "/healthz").status, 200u);
}

TEST(Connections, KeepAliveConnectionsKeepTheIdleTimeout) {
  TempDir dir;
  const auto server = start_server(dir, {"--first-request-timeout", "1", "--idle-timeout", "20"});
  const std::uint16_t port = server->port();
  RawConnection connection(port);
  EXPECT_EQ(connection.get("/healthz"), 200u);
  // Longer than the first-request timeout, shorter than the idle timeout: still open.
  std::this_thread::sleep_for(1500ms);
  EXPECT_EQ(connection.get("/api/meshes"), 200u);
  std::this_thread::sleep_for(1200ms);
  EXPECT_EQ(connection.get("/healthz"), 200u);

  // A later request's header, once begun, must also be complete within the first-request
  // timeout (from its first byte, not from the previous request).
  std::this_thread::sleep_for(1200ms);
  const std::string request = "GET /healthz HTTP/1.1\r\nHost: 127.0.0.1\r\n\r\n";
  const auto first_byte = Clock::now();
  bool cut = false;
  for (std::size_t k = 0; k < request.size() && !cut; ++k) {
    cut = !connection.send(request.substr(k, 1)) || connection.wait_closed(300ms);
  }
  EXPECT_TRUE(cut) << "a trickled header on a keep-alive connection was read to its end";
  const double cut_after = seconds_since(first_byte);
  EXPECT_GT(cut_after, 0.7);
  EXPECT_LT(cut_after, 2.5);
  EXPECT_EQ(http_get(port, "/healthz").status, 200u);
}

TEST(Connections, AcceptErrorsBackOff) {
  TempDir dir;
  const std::string pillar = write_small_pillar(dir);
  // The server gets few file descriptors, so that idle connections exhaust them (EMFILE).
  rlimit saved{};
  ASSERT_EQ(getrlimit(RLIMIT_NOFILE, &saved), 0);
  rlimit low = saved;
  low.rlim_cur = std::min<rlim_t>(64, saved.rlim_cur);
  ASSERT_EQ(setrlimit(RLIMIT_NOFILE, &low), 0);
  std::unique_ptr<ServerProcess> server;
  try {
    std::vector<std::string> args{
        "--mesh", pillar, "--first-request-timeout", "5", "--max-connections-per-address", "0"};
    args.insert(args.end(), small_model.begin(), small_model.end());
    server = std::make_unique<ServerProcess>(args);
  } catch (...) {
    setrlimit(RLIMIT_NOFILE, &saved);
    throw;
  }
  ASSERT_EQ(setrlimit(RLIMIT_NOFILE, &saved), 0);
  ASSERT_TRUE(server->wait_for_line("mesh pillar ready")) << server->log();
  const std::uint16_t port = server->port();

  std::vector<std::unique_ptr<RawConnection>> idle;
  for (int k = 0; k < 100; ++k) idle.push_back(std::make_unique<RawConnection>(port));
  ASSERT_TRUE(server->wait_for_line("error: accept: ", 3s)) << server->log();
  std::this_thread::sleep_for(1500ms);
  const auto count_errors = [](const std::string& log) {
    std::size_t n = 0;
    for (std::size_t at = log.find("error: accept: "); at != std::string::npos;
         at = log.find("error: accept: ", at + 1)) {
      ++n;
    }
    return n;
  };
  const std::size_t errors = count_errors(server->log());
  // 10, 20, 40 ... 640 ms: about 8 in 1.5 s (without a back-off: thousands).
  EXPECT_GE(errors, 3u) << server->log();
  EXPECT_LE(errors, 12u) << server->log();

  // Once connections close, accepting resumes and the server answers.
  idle.clear();
  EXPECT_TRUE(server->wait_for_line("accept: resumed after ", 5s)) << server->log();
  EXPECT_TRUE(wait_for_health(port, 200, 5s)) << server->log();
}

}  // namespace
}  // namespace deformd::test
