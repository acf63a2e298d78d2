#include "server/http_session.hpp"

#include <boost/asio/post.hpp>
#include <boost/asio/strand.hpp>
#include <boost/beast/websocket.hpp>

#include "protocol/frames.hpp"
#include "protocol/messages.hpp"
#include "server/ws_session.hpp"

namespace deformd::server {
namespace {

namespace beast = boost::beast;
namespace http = beast::http;
namespace net = boost::asio;
using tcp = net::ip::tcp;
namespace sc = protocol::session_error_code;

constexpr std::size_t max_header_bytes = 16 * 1024;
constexpr std::size_t max_drain_bytes = std::size_t{256} << 20;

std::chrono::milliseconds idle_timeout(const ServerContext& context) {
  return std::chrono::milliseconds(
      static_cast<std::int64_t>(context.options.idle_timeout_seconds * 1000));
}

}  // namespace

HttpSession::HttpSession(ServerContext& context, tcp::socket socket, bool reject)
    : context_(context),
      slot_(context.tcp_connections),
      stream_(std::move(socket)),
      reject_(reject) {
  beast::error_code ec;
  const auto remote = stream_.socket().remote_endpoint(ec);
  if (!ec) peer_ = remote.address().to_string() + ":" + std::to_string(remote.port());
}

void HttpSession::start() {
  context_.track(shared_from_this());
  net::dispatch(stream_.get_executor(), [self = shared_from_this()] { self->read_request(); });
}

void HttpSession::close_for_shutdown(bool) {
  net::post(stream_.get_executor(), [self = shared_from_this()] {
    beast::error_code ignored;
    self->stream_.socket().shutdown(tcp::socket::shutdown_both, ignored);
    self->stream_.close();
  });
}

void HttpSession::read_request() {
  parser_.emplace();
  parser_->header_limit(max_header_bytes);
  parser_->body_limit(context_.options.max_upload_bytes);
  stream_.expires_after(idle_timeout(context_));
  http::async_read(
      stream_, buffer_, *parser_,
      [self = shared_from_this()](beast::error_code ec, std::size_t) { self->on_read(ec); });
}

void HttpSession::on_read(beast::error_code ec) {
  if (ec == http::error::end_of_stream) {
    beast::error_code ignored;
    stream_.socket().shutdown(tcp::socket::shutdown_send, ignored);
    return;
  }
  if (ec == http::error::body_limit) {
    send(error_response(protocol::make_error(protocol::error_code::too_large,
                                             "request body over --max-upload-bytes " +
                                                 std::to_string(context_.options.max_upload_bytes)),
                        11),
         true);
    return;
  }
  if (ec == http::error::header_limit) {
    send(error_response(
             protocol::make_error(protocol::error_code::too_large, "request header over 16 KiB"),
             11),
         true);
    return;
  }
  if (ec) {
    if (ec != beast::error::timeout && ec != net::error::operation_aborted &&
        ec != net::error::connection_reset && ec != net::error::eof) {
      send(error_response(protocol::make_error(sc::bad_request, "malformed HTTP: " + ec.message()),
                          11),
           true);
    }
    return;
  }
  HttpRequest request = parser_->release();
  if (reject_ || context_.stopping) {
    send(
        error_response(protocol::make_error(
                           context_.stopping ? std::string_view(protocol::error_code::busy)
                                             : sc::too_many_connections,
                           context_.stopping
                               ? "the server is stopping"
                               : "--max-connections " +
                                     std::to_string(context_.options.max_connections) + " reached"),
                       request.version()),
        true);
    return;
  }
  if (beast::websocket::is_upgrade(request)) return upgrade(std::move(request));
  const bool keep_alive = request.keep_alive();
  handle_http_request(context_, std::move(request),
                      [self = shared_from_this(), keep_alive](HttpResponse response) {
                        net::post(self->stream_.get_executor(),
                                  [self, keep_alive, response = std::move(response)]() mutable {
                                    self->send(std::move(response), !keep_alive);
                                  });
                      });
}

void HttpSession::upgrade(HttpRequest&& request) {
  const std::string_view target = request.target();
  const std::size_t question = target.find('?');
  const unsigned v = request.version();
  if (target.substr(0, question) != "/ws") {
    return send(error_response(protocol::make_error(sc::not_found, "WebSocket is at /ws"), v),
                true);
  }
  std::optional<std::string> mesh;
  const auto query =
      parse_query(question == std::string_view::npos ? "" : target.substr(question + 1));
  if (!query) {
    return send(error_response(protocol::make_error(sc::bad_request, "malformed query"), v), true);
  }
  for (const auto& [name, value] : *query) {
    if (name != "mesh" || !protocol::is_valid_mesh_id(value)) {
      return send(error_response(protocol::make_error(sc::bad_request,
                                                      "/ws takes only ?mesh=ID (a valid mesh id)"),
                                 v),
                  true);
    }
    mesh = value;
  }
  stream_.expires_never();
  auto session = std::make_shared<WsSession>(context_, std::move(slot_), stream_.release_socket(),
                                             std::move(mesh), peer_);
  session->start(std::move(request));
}

void HttpSession::send(HttpResponse response, bool close) {
  context_.metrics.count_http(response.result_int());
  response.keep_alive(!close);
  auto shared = std::make_shared<HttpResponse>(std::move(response));
  stream_.expires_after(std::chrono::seconds(30));
  http::async_write(stream_, *shared,
                    [self = shared_from_this(), shared](beast::error_code ec, std::size_t) {
                      if (ec) return;
                      if (shared->need_eof()) {
                        beast::error_code ignored;
                        self->stream_.socket().shutdown(tcp::socket::shutdown_send, ignored);
                        self->drain();
                        return;
                      }
                      self->read_request();
                    });
}

// After an answer that ends the connection, read and discard what the client still sends (an
// over-limit body) until it closes, so that closing does not reset the connection before the
// client has read the answer.
void HttpSession::drain() {
  stream_.expires_after(std::chrono::seconds(5));
  stream_.async_read_some(net::buffer(drain_buffer_),
                          [self = shared_from_this()](beast::error_code ec, std::size_t bytes) {
                            self->drained_ += bytes;
                            if (!ec && self->drained_ < max_drain_bytes) self->drain();
                          });
}

Listener::Listener(ServerContext& context, const tcp::endpoint& endpoint)
    : context_(context), acceptor_(net::make_strand(context.io)) {
  acceptor_.open(endpoint.protocol());
  acceptor_.set_option(net::socket_base::reuse_address(true));
  acceptor_.bind(endpoint);
  acceptor_.listen(net::socket_base::max_listen_connections);
}

void Listener::start() {
  accept_next();
}

void Listener::stop() {
  net::post(acceptor_.get_executor(), [self = shared_from_this()] {
    beast::error_code ignored;
    self->acceptor_.close(ignored);
  });
}

void Listener::accept_next() {
  acceptor_.async_accept(
      net::make_strand(context_.io),
      [self = shared_from_this()](beast::error_code ec, tcp::socket socket) {
        if (ec) {
          if (ec == net::error::operation_aborted) return;
          log_line("error: accept: " + ec.message());
        } else {
          beast::error_code ignored;
          socket.set_option(tcp::no_delay(true), ignored);
          const bool reject =
              self->context_.tcp_connections.load() >= self->context_.options.max_connections;
          std::make_shared<HttpSession>(self->context_, std::move(socket), reject)->start();
        }
        if (self->acceptor_.is_open()) self->accept_next();
      });
}

}  // namespace deformd::server
