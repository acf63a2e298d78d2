#pragma once
// One HTTP connection: reads requests (bounded header and body, each within a deadline),
// answers them through http_api, and hands WebSocket upgrades of /ws to a WsSession. Also the
// listener, which admits connections under the connection limits (PROTOCOL.md 4).

#include <array>
#include <chrono>
#include <cstddef>
#include <memory>
#include <optional>
#include <string>
#include <type_traits>

#include <boost/asio/ip/tcp.hpp>
#include <boost/asio/steady_timer.hpp>
#include <boost/beast/core.hpp>
#include <boost/beast/http.hpp>
#include <boost/beast/ssl.hpp>

#include "server/context.hpp"
#include "server/http_api.hpp"

namespace deformd::server {

/// The two transports: plain TCP, and TLS over TCP (--tls-cert, --tls-key).
using PlainStream = boost::beast::tcp_stream;
using TlsStream = boost::beast::ssl_stream<boost::beast::tcp_stream>;

/// The limit a connection is over when it is accepted, if any.
enum class Refusal { none, max_connections, max_connections_per_address };

/// Deadlines of one HTTP connection (PROTOCOL.md 4):
/// - the first request's header must be complete within --first-request-timeout of the accept;
/// - a later request on a keep-alive connection may wait --idle-timeout for its first byte, and
///   its header must then be complete within --first-request-timeout of that byte;
/// - a body must arrive within body_grace plus one second per body_min_rate bytes received so
///   far, counted from the end of its header (an average of body_min_rate after the grace).
/// A connection past a deadline is closed without an answer. Over TLS (Stream = TlsStream) the
/// handshake comes first and must end within --first-request-timeout of the accept.
template <class Stream>
class HttpSession : public Closable, public std::enable_shared_from_this<HttpSession<Stream>> {
 public:
  static constexpr std::chrono::seconds body_grace{30};
  static constexpr std::size_t body_min_rate = 32 * 1024;  ///< bytes per second
  /// Bytes a body is read in at a time: the read buffer grows to this while a body arrives (it
  /// would stay at the few hundred bytes of a header otherwise, a system call per 512 bytes of
  /// an upload) and shrinks back when the request is in.
  static constexpr std::size_t body_read_bytes = 64 * 1024;
  static constexpr bool tls = std::is_same_v<Stream, TlsStream>;

  /// stream: the accepted connection (TLS: its handshake not done yet). slot: the connection's
  /// counts. refusal other than none: answer 503 too_many_connections at once, without reading
  /// a request, and close within about a second.
  HttpSession(ServerContext& context, Stream stream, ConnectionSlot slot, Refusal refusal);

  void start();
  void close_for_shutdown(bool hard) override;

 private:
  boost::beast::tcp_stream& lowest() { return boost::beast::get_lowest_layer(stream_); }
  void begin();
  void refuse();
  void read_request();
  void read_header(std::chrono::steady_clock::time_point deadline);
  void on_header(boost::beast::error_code ec);
  /// Answers "Expect: 100-continue" with an interim 100 Continue, then reads the body.
  void send_continue();
  void read_body();
  void on_read(boost::beast::error_code ec);
  void upgrade(HttpRequest&& request);
  void send(HttpResponse response, bool close);
  void close_gracefully();
  void drain();

  ServerContext& context_;
  ConnectionSlot slot_;
  Stream stream_;
  boost::beast::flat_buffer buffer_;
  std::optional<boost::beast::http::request_parser<boost::beast::http::string_body>> parser_;
  const Refusal refusal_;
  const std::chrono::steady_clock::time_point accepted_;
  std::chrono::steady_clock::time_point body_started_;
  std::size_t requests_ = 0;  ///< requests whose header was read
  std::string peer_;
  std::array<char, 16 * 1024> drain_buffer_{};
  std::size_t drained_ = 0;
};

/// Accepts connections, admits each under --max-connections and --max-connections-per-address
/// (counting it in a ConnectionSlot) or refuses it, and starts an HttpSession for it. After an
/// accept error it waits before accepting again: 10 ms, doubling up to 1 s, reset by a success;
/// it logs each error once, with the wait.
class Listener : public std::enable_shared_from_this<Listener> {
 public:
  /// Binds and listens; throws boost::system::system_error when it cannot.
  Listener(ServerContext& context, const boost::asio::ip::tcp::endpoint& endpoint);
  void start();
  /// Thread-safe: stops accepting (and any wait after an error).
  void stop();
  boost::asio::ip::tcp::endpoint local_endpoint() const { return acceptor_.local_endpoint(); }

 private:
  void accept_next();
  void back_off(boost::beast::error_code ec);
  void start_session(boost::asio::ip::tcp::socket socket);

  ServerContext& context_;
  boost::asio::ip::tcp::acceptor acceptor_;
  boost::asio::steady_timer retry_timer_;
  std::chrono::milliseconds backoff_{0};  ///< the wait after the last error; 0 after a success
  std::size_t accept_errors_ = 0;         ///< since the last success
};

}  // namespace deformd::server
