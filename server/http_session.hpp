#pragma once
// One HTTP connection: reads requests (bounded header and body, timed out), answers them through
// http_api, and hands WebSocket upgrades of /ws to a WsSession. Also the listener.

#include <array>
#include <memory>
#include <optional>

#include <boost/asio/ip/tcp.hpp>
#include <boost/beast/core.hpp>
#include <boost/beast/http.hpp>

#include "server/context.hpp"
#include "server/http_api.hpp"

namespace deformd::server {

class HttpSession : public Closable, public std::enable_shared_from_this<HttpSession> {
 public:
  /// reject: the connection limit is reached; answer 503 too_many_connections and close.
  HttpSession(ServerContext& context, boost::asio::ip::tcp::socket socket, bool reject);

  void start();
  void close_for_shutdown(bool hard) override;

 private:
  void read_request();
  void on_read(boost::beast::error_code ec);
  void upgrade(HttpRequest&& request);
  void send(HttpResponse response, bool close);
  void drain();

  ServerContext& context_;
  ConnectionSlot slot_;
  boost::beast::tcp_stream stream_;
  boost::beast::flat_buffer buffer_;
  std::optional<boost::beast::http::request_parser<boost::beast::http::string_body>> parser_;
  const bool reject_;
  std::string peer_;
  std::array<char, 16 * 1024> drain_buffer_{};
  std::size_t drained_ = 0;
};

/// Accepts connections and starts an HttpSession for each.
class Listener : public std::enable_shared_from_this<Listener> {
 public:
  /// Binds and listens; throws boost::system::system_error when it cannot.
  Listener(ServerContext& context, const boost::asio::ip::tcp::endpoint& endpoint);
  void start();
  void stop();
  boost::asio::ip::tcp::endpoint local_endpoint() const { return acceptor_.local_endpoint(); }

 private:
  void accept_next();

  ServerContext& context_;
  boost::asio::ip::tcp::acceptor acceptor_;
};

}  // namespace deformd::server
