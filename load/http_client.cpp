#include "load/http_client.hpp"

#include <stdexcept>

#include <boost/asio/connect.hpp>
#include <boost/asio/io_context.hpp>
#include <boost/asio/ip/tcp.hpp>
#include <boost/beast/core.hpp>
#include <boost/beast/http.hpp>
#include <nlohmann/json.hpp>

namespace deformd::load {
namespace {

namespace net = boost::asio;
namespace beast = boost::beast;
namespace http = beast::http;
using tcp = net::ip::tcp;

}  // namespace

std::string describe_http_error(const HttpAnswer& answer) {
  std::string text = "HTTP " + std::to_string(answer.status);
  const auto parsed = nlohmann::json::parse(answer.body, nullptr, false);
  if (parsed.is_object() && parsed.contains("error") && parsed["error"].is_object()) {
    const auto& error = parsed["error"];
    if (error.contains("code") && error["code"].is_string()) {
      text += " " + error["code"].get<std::string>();
    }
    if (error.contains("message") && error["message"].is_string()) {
      text += ": " + error["message"].get<std::string>();
    }
    return text;
  }
  if (!answer.body.empty()) text += ": " + answer.body.substr(0, 200);
  return text;
}

HttpClient::HttpClient(ServerUrl url, std::string token)
    : url_(std::move(url)), token_(std::move(token)) {}

HttpAnswer HttpClient::request(std::string_view method, const std::string& target, std::string body,
                               std::string_view content_type,
                               std::chrono::milliseconds timeout) const {
  const std::string what = std::string(method) + " " + url_.api_prefix + target;
  net::io_context io;
  tcp::resolver resolver(io);
  beast::tcp_stream stream(io);
  // Runs the operation `start` begins to its end (the stream's deadline bounds it); returns its
  // error.
  const auto run = [&](auto start) {
    beast::error_code result = net::error::operation_aborted;
    start([&](beast::error_code ec, auto&&...) { result = ec; });
    io.restart();
    io.run();
    return result;
  };
  const auto check = [&](const char* step, beast::error_code result) {
    if (!result) return;
    throw std::runtime_error(what + ": " + step + ": " +
                             (result == beast::error::timeout
                                  ? "not done within " + std::to_string(timeout.count()) + " ms"
                                  : result.message()));
  };
  beast::error_code ec;
  const auto endpoints = resolver.resolve(url_.host, std::to_string(url_.port), ec);
  if (ec) throw std::runtime_error(what + ": cannot resolve " + url_.host + ": " + ec.message());
  stream.expires_after(timeout);
  check("connect", run([&](auto handler) { stream.async_connect(endpoints, handler); }));
  stream.socket().set_option(tcp::no_delay(true), ec);

  http::request<http::string_body> req;
  const auto verb = http::string_to_verb(method);
  if (verb == http::verb::unknown) throw std::invalid_argument("unknown HTTP method");
  req.method(verb);
  req.target(url_.api_prefix + target);
  req.version(11);
  req.set(http::field::host, url_.host_header());
  req.set(http::field::user_agent, "deformd-load");
  req.set(http::field::connection, "close");
  if (!token_.empty()) req.set(http::field::authorization, "Bearer " + token_);
  if (!content_type.empty()) req.set(http::field::content_type, content_type);
  req.body() = std::move(body);
  req.prepare_payload();
  const beast::error_code sent =
      run([&](auto handler) { http::async_write(stream, req, handler); });
  // A server may answer and close before it has read a body over its limit: read the answer.
  if (sent != net::error::broken_pipe && sent != net::error::connection_reset) check("send", sent);

  beast::flat_buffer buffer;
  http::response_parser<http::string_body> parser;
  parser.body_limit(max_http_body_bytes);
  if (verb == http::verb::head) parser.skip(true);
  check("answer", run([&](auto handler) { http::async_read(stream, buffer, parser, handler); }));
  auto res = parser.release();
  stream.socket().shutdown(tcp::socket::shutdown_both, ec);
  return HttpAnswer{res.result_int(), std::move(res.body()),
                    std::string(res[http::field::content_type])};
}

}  // namespace deformd::load
