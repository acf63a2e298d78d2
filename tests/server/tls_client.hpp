#pragma once
// TLS clients for the server tests: a self-signed certificate made with openssl, HTTPS requests
// and a WSS client, each wait bounded as in server_harness.hpp.

#include <boost/asio/ssl.hpp>
#include <boost/beast/ssl.hpp>
#include <boost/beast/websocket/ssl.hpp>

#include <cstdlib>
#include <stdexcept>

#include "beast_harness.hpp"

namespace deformd::test {

namespace ssl = net::ssl;
using TlsStream = beast::ssl_stream<beast::tcp_stream>;

/// A self-signed certificate for 127.0.0.1 (CN and subjectAltName), and its key.
struct Certificate {
  std::string cert, key;
};

inline Certificate make_certificate(const TempDir& dir) {
  Certificate c{dir.file("cert.pem"), dir.file("key.pem")};
  const std::string command =
      "openssl req -x509 -newkey rsa:2048 -nodes -days 2 -subj /CN=127.0.0.1 "
      "-addext subjectAltName=IP:127.0.0.1 -keyout " + c.key + " -out " + c.cert +
      " 2>" + dir.file("openssl.log");
  if (std::system(command.c_str()) != 0) throw std::runtime_error("openssl req failed");
  return c;
}

/// A client TLS context that trusts exactly `cert` and checks the server's name (127.0.0.1).
inline std::unique_ptr<ssl::context> client_context(const std::string& cert) {
  auto ctx = std::make_unique<ssl::context>(ssl::context::tls_client);
  ctx->load_verify_file(cert);
  ctx->set_verify_mode(ssl::verify_peer);
  ctx->set_verify_callback(ssl::host_name_verification("127.0.0.1"));
  return ctx;
}

/// Connects and does the TLS handshake; throws on failure.
inline void connect_tls(net::io_context& io, TlsStream& stream, std::uint16_t port) {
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

/// One HTTPS request on a fresh connection to 127.0.0.1:`port`, with `Authorization: Bearer
/// token` when `token` is not empty. host: the Host header ("": 127.0.0.1:PORT).
inline HttpResult https_request(std::uint16_t port, ssl::context& ctx, http::verb method,
                                const std::string& target, const std::string& token,
                                const std::string& host = "", const std::string& body = "",
                                const std::string& type = "") {
  net::io_context io;
  TlsStream stream(io, ctx);
  connect_tls(io, stream, port);
  auto& tcp = beast::get_lowest_layer(stream);
  http::request<http::string_body> req{method, target, 11};
  req.set(http::field::host, host.empty() ? "127.0.0.1:" + std::to_string(port) : host);
  if (!token.empty()) req.set(http::field::authorization, "Bearer " + token);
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

/// A WSS client: connect, TLS handshake, WebSocket upgrade with `headers`; then JSON text out
/// and messages in. Throws std::runtime_error when a step fails.
class WssClient {
 public:
  WssClient(std::uint16_t port, ssl::context& ctx, const std::string& host,
            const std::string& target, const Headers& headers)
      : ws_(io_, ctx) {
    connect_tls(io_, ws_.next_layer(), port);
    ws_.set_option(websocket::stream_base::decorator([headers](websocket::request_type& req) {
      for (const auto& [name, value] : headers) req.set(name, value);
    }));
    if (auto ec = run_bounded(
            io_, tcp(), [&](auto h) { ws_.async_handshake(host, target, h); }, 5s)) {
      throw std::runtime_error("WebSocket handshake: " + ec.message());
    }
  }

  void send(const json& message) {
    const std::string text = message.dump();
    ws_.text(true);
    if (auto ec = run_bounded(
            io_, tcp(), [&](auto h) { ws_.async_write(net::buffer(text), h); }, 5s)) {
      throw std::runtime_error("write: " + ec.message());
    }
  }

  Message read() {
    buffer_.clear();
    if (auto ec = run_bounded(io_, tcp(), [&](auto h) { ws_.async_read(buffer_, h); }, 5s)) {
      throw std::runtime_error("read: " + ec.message());
    }
    return {ws_.got_binary(), beast::buffers_to_string(buffer_.data())};
  }

  /// Opens `mesh` (bound in the URL): the reply, METADATA, TRIANGLES, POSITIONS into `view`.
  void open(MeshView& view) {
    send({{"op", "open"}, {"id", "open"}});
    const json reply = read().parsed();
    if (reply.value("ok", false) != true) throw std::runtime_error("open: " + reply.dump());
    if (read().parsed()["op"] != "metadata") throw std::runtime_error("open: no metadata");
    for (int k = 0; k < 2; ++k) {
      const Message frame = read();
      if (!frame.binary) throw std::runtime_error("open: expected a binary frame");
      view.apply(frame.data);
    }
  }

 private:
  beast::tcp_stream& tcp() { return beast::get_lowest_layer(ws_); }

  net::io_context io_;
  websocket::stream<beast::ssl_stream<beast::tcp_stream>> ws_;
  beast::flat_buffer buffer_;
};

}  // namespace deformd::test
