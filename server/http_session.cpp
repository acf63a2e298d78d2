#include "server/http_session.hpp"

#include <algorithm>
#include <cstdint>
#include <utility>

#include <boost/asio/post.hpp>
#include <boost/asio/strand.hpp>
#include <boost/asio/write.hpp>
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
/// A refused connection: its 503 is written and the client's request read and dropped within
/// this, then it is closed (so that the close does not reset the answer away).
constexpr auto refused_linger = std::chrono::seconds(1);
constexpr std::size_t refused_drain_bytes = 64 * 1024;
constexpr auto first_accept_backoff = std::chrono::milliseconds(10);
constexpr auto max_accept_backoff = std::chrono::milliseconds(1000);

std::chrono::milliseconds seconds_option(double seconds) {
  return std::chrono::milliseconds(static_cast<std::int64_t>(seconds * 1000));
}

/// The remote address as counted per address: an IPv4-mapped IPv6 address as the IPv4 one.
std::string address_key(const net::ip::address& address) {
  if (address.is_v6() && address.to_v6().is_v4_mapped()) {
    return net::ip::make_address_v4(net::ip::v4_mapped, address.to_v6()).to_string();
  }
  return address.to_string();
}

struct Admission {
  ConnectionSlot slot;
  Refusal refusal;
};

/// Counts `socket` (a refused connection only in the total, for the short time it stays open)
/// and says whether it is over a limit. Runs on the listener's strand, so the total never goes
/// over --max-connections by admitted connections.
Admission admit(ServerContext& context, const tcp::socket& socket) {
  const ServerOptions& o = context.options;
  if (context.tcp_connections.load() >= o.max_connections) {
    return {ConnectionSlot(context.tcp_connections), Refusal::max_connections};
  }
  beast::error_code ec;
  const auto remote = socket.remote_endpoint(ec);
  if (o.max_connections_per_address == 0 || ec) {
    // No limit, or a peer already gone (its first read fails).
    return {ConnectionSlot(context.tcp_connections), Refusal::none};
  }
  std::string key = address_key(remote.address());
  if (!context.connections_per_address.try_acquire(key, o.max_connections_per_address)) {
    return {ConnectionSlot(context.tcp_connections), Refusal::max_connections_per_address};
  }
  return {ConnectionSlot(context.tcp_connections, context.connections_per_address, std::move(key)),
          Refusal::none};
}

}  // namespace

template <class Stream>
HttpSession<Stream>::HttpSession(ServerContext& context, Stream stream, ConnectionSlot slot,
                                 Refusal refusal)
    : context_(context),
      slot_(std::move(slot)),
      stream_(std::move(stream)),
      refusal_(refusal),
      accepted_(std::chrono::steady_clock::now()) {
  beast::error_code ec;
  const auto remote = lowest().socket().remote_endpoint(ec);
  if (!ec) peer_ = remote.address().to_string() + ":" + std::to_string(remote.port());
}

template <class Stream>
void HttpSession<Stream>::start() {
  context_.track(this->shared_from_this());
  net::dispatch(stream_.get_executor(), [self = this->shared_from_this()] {
    if constexpr (tls) {
      // The handshake counts against the first request's deadline.
      self->lowest().expires_at(
          self->accepted_ + seconds_option(self->context_.options.first_request_timeout_seconds));
      self->stream_.async_handshake(net::ssl::stream_base::server, [self](beast::error_code ec) {
        if (ec) {
          self->context_.metrics.tls_handshake_failures.fetch_add(1);
          return;  // not TLS, or a failed one: nothing to answer
        }
        self->begin();
      });
    } else {
      self->begin();
    }
  });
}

template <class Stream>
void HttpSession<Stream>::begin() {
  if (refusal_ != Refusal::none) {
    refuse();
  } else {
    read_request();
  }
}

template <class Stream>
void HttpSession<Stream>::close_for_shutdown(bool) {
  net::post(stream_.get_executor(), [self = this->shared_from_this()] {
    beast::error_code ignored;
    self->lowest().socket().shutdown(tcp::socket::shutdown_both, ignored);
    self->lowest().close();
  });
}

template <class Stream>
void HttpSession<Stream>::refuse() {
  const ServerOptions& o = context_.options;
  const std::string message =
      refusal_ == Refusal::max_connections
          ? "--max-connections " + std::to_string(o.max_connections) + " reached"
          : "--max-connections-per-address " + std::to_string(o.max_connections_per_address) +
                " reached for this address";
  // HTTP/1.1: no request was read, and a 1.0 client reads a 1.1 answer.
  send(error_response(protocol::make_error(sc::too_many_connections, message), 11), true);
}

template <class Stream>
void HttpSession<Stream>::read_request() {
  parser_.emplace();
  parser_->header_limit(max_header_bytes);
  parser_->body_limit(context_.options.max_upload_bytes);
  const auto header_timeout = seconds_option(context_.options.first_request_timeout_seconds);
  if (requests_ == 0) return read_header(accepted_ + header_timeout);
  if (buffer_.size() > 0) return read_header(std::chrono::steady_clock::now() + header_timeout);
  // Keep-alive: the next request may take --idle-timeout to begin.
  lowest().expires_after(seconds_option(context_.options.idle_timeout_seconds));
  stream_.async_read_some(buffer_.prepare(4096), [self = this->shared_from_this()](
                                                     beast::error_code ec, std::size_t bytes) {
    self->buffer_.commit(bytes);
    if (ec) return self->on_read(ec == net::error::eof ? http::error::end_of_stream : ec);
    self->read_header(std::chrono::steady_clock::now() +
                      seconds_option(self->context_.options.first_request_timeout_seconds));
  });
}

template <class Stream>
void HttpSession<Stream>::read_header(std::chrono::steady_clock::time_point deadline) {
  lowest().expires_at(deadline);
  http::async_read_header(stream_, buffer_, *parser_,
                          [self = this->shared_from_this()](beast::error_code ec, std::size_t) {
                            self->on_header(ec);
                          });
}

template <class Stream>
void HttpSession<Stream>::on_header(beast::error_code ec) {
  if (ec) return on_read(ec);
  ++requests_;
  if (parser_->is_done()) return on_read({});
  // A client that asks (curl does for bodies over 1 MiB) waits for 100 Continue before it sends
  // the body, or for a second if none comes. The header passed its checks (size, a body within
  // --max-upload-bytes when it has a length); the request itself is judged once read.
  const HttpRequest& request = parser_->get();
  if (request.version() >= 11 && beast::iequals(request[http::field::expect], "100-continue")) {
    return send_continue();
  }
  body_started_ = std::chrono::steady_clock::now();
  read_body();
}

template <class Stream>
void HttpSession<Stream>::send_continue() {
  static constexpr std::string_view interim = "HTTP/1.1 100 Continue\r\n\r\n";
  lowest().expires_after(seconds_option(context_.options.first_request_timeout_seconds));
  net::async_write(stream_, net::buffer(interim.data(), interim.size()),
                   [self = this->shared_from_this()](beast::error_code ec, std::size_t) {
                     if (ec) return;  // the connection is gone: nothing to answer
                     self->body_started_ = std::chrono::steady_clock::now();
                     self->read_body();
                   });
}

template <class Stream>
void HttpSession<Stream>::read_body() {
  if (buffer_.capacity() < body_read_bytes) buffer_.reserve(body_read_bytes);
  const std::size_t received = parser_->get().body().size();
  lowest().expires_at(body_started_ + body_grace +
                      std::chrono::milliseconds(received * 1000 / body_min_rate));
  http::async_read_some(stream_, buffer_, *parser_,
                        [self = this->shared_from_this()](beast::error_code ec, std::size_t) {
                          if (ec || self->parser_->is_done()) return self->on_read(ec);
                          self->read_body();
                        });
}

template <class Stream>
void HttpSession<Stream>::on_read(beast::error_code ec) {
  if (ec == http::error::end_of_stream) {
    close_gracefully();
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
        ec != net::error::connection_reset && ec != net::error::eof &&
        ec != net::ssl::error::stream_truncated) {
      send(error_response(protocol::make_error(sc::bad_request, "malformed HTTP: " + ec.message()),
                          11),
           true);
    }
    return;
  }
  HttpRequest request = parser_->release();
  // Back to a header's size; bytes of a next request read ahead stay.
  if (buffer_.capacity() > body_read_bytes / 4) buffer_.shrink_to_fit();
  if (context_.stopping) {
    send(error_response(protocol::make_error(protocol::error_code::busy, "the server is stopping"),
                        request.version()),
         true);
    return;
  }
  if (beast::websocket::is_upgrade(request)) return upgrade(std::move(request));
  const bool keep_alive = request.keep_alive();
  handle_http_request(context_, std::move(request),
                      [self = this->shared_from_this(), keep_alive](HttpResponse response) {
                        net::post(self->stream_.get_executor(),
                                  [self, keep_alive, response = std::move(response)]() mutable {
                                    self->send(std::move(response), !keep_alive);
                                  });
                      });
}

template <class Stream>
void HttpSession<Stream>::upgrade(HttpRequest&& request) {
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
    if (name == "token") {
      return send(error_response(protocol::make_error(
                                     sc::bad_request,
                                     "a token does not go in the URL (URLs end up in logs and "
                                     "history): send Authorization: Bearer TOKEN, or offer the "
                                     "subprotocols deformd and deformd.bearer.TOKEN"),
                                 v),
                  true);
    }
    if (name != "mesh" || !protocol::is_valid_mesh_id(value)) {
      return send(error_response(protocol::make_error(sc::bad_request,
                                                      "/ws takes only ?mesh=ID (a valid mesh id)"),
                                 v),
                  true);
    }
    mesh = value;
  }
  // Browsers cannot set headers on a WebSocket: their token comes as a subprotocol.
  const OfferedSubprotocols offered =
      parse_subprotocols(request[http::field::sec_websocket_protocol]);
  std::optional<std::string> token = offered.token;
  if (const auto header = header_token(request)) token = std::string(*header);
  AccessResult access = check_access(context_, request, Need::read, token, true);
  if (access.refusal) return send(std::move(*access.refusal), true);
  lowest().expires_never();
  WsAccess ws_access{access.role, token.value_or(""), offered.deformd};
  auto session = std::make_shared<WsSessionOn<Stream>>(
      context_, std::move(slot_), std::move(stream_), std::move(mesh), peer_, std::move(ws_access));
  session->start(std::move(request));
}

template <class Stream>
void HttpSession<Stream>::send(HttpResponse response, bool close) {
  context_.metrics.count_http(response.result_int());
  response.keep_alive(!close);
  auto shared = std::make_shared<HttpResponse>(std::move(response));
  if (refusal_ != Refusal::none) {
    lowest().expires_after(refused_linger);
  } else {
    lowest().expires_after(std::chrono::seconds(30));
  }
  http::async_write(stream_, *shared,
                    [self = this->shared_from_this(), shared](beast::error_code ec, std::size_t) {
                      if (ec) return;
                      if (shared->need_eof()) return self->close_gracefully();
                      self->read_request();
                    });
}

// Ends the connection after its last answer: TCP: shuts down sending and drains (below); TLS:
// sends close_notify and waits (5 s at most) for the client's.
template <class Stream>
void HttpSession<Stream>::close_gracefully() {
  if constexpr (tls) {
    lowest().expires_after(std::chrono::seconds(5));
    stream_.async_shutdown([self = this->shared_from_this()](beast::error_code) {
      beast::error_code ignored;
      self->lowest().socket().close(ignored);
    });
  } else {
    beast::error_code ignored;
    lowest().socket().shutdown(tcp::socket::shutdown_send, ignored);
    drain();
  }
}

// After an answer that ends the connection, read and discard what the client still sends (an
// over-limit body, or the request of a refused connection) until it closes, so that closing
// does not reset the connection before the client has read the answer. A refused connection
// lingers at most refused_linger from its answer on, in all.
template <class Stream>
void HttpSession<Stream>::drain() {
  const bool refused = refusal_ != Refusal::none;
  if (!refused) lowest().expires_after(std::chrono::seconds(5));
  stream_.async_read_some(net::buffer(drain_buffer_), [self = this->shared_from_this(), refused](
                                                          beast::error_code ec, std::size_t bytes) {
    self->drained_ += bytes;
    if (!ec && self->drained_ < (refused ? refused_drain_bytes : max_drain_bytes)) {
      self->drain();
    }
  });
}

Listener::Listener(ServerContext& context, const tcp::endpoint& endpoint)
    : context_(context),
      acceptor_(net::make_strand(context.io)),
      retry_timer_(acceptor_.get_executor()) {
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
    self->retry_timer_.cancel();
  });
}

void Listener::accept_next() {
  acceptor_.async_accept(net::make_strand(context_.io),
                         [self = shared_from_this()](beast::error_code ec, tcp::socket socket) {
                           if (ec == net::error::operation_aborted) return;
                           if (ec) return self->back_off(ec);
                           if (self->accept_errors_ > 0) {
                             log_line("accept: resumed after " +
                                      std::to_string(self->accept_errors_) +
                                      (self->accept_errors_ == 1 ? " error" : " errors"));
                             self->accept_errors_ = 0;
                             self->backoff_ = std::chrono::milliseconds(0);
                           }
                           beast::error_code ignored;
                           socket.set_option(tcp::no_delay(true), ignored);
                           self->start_session(std::move(socket));
                           if (self->acceptor_.is_open()) self->accept_next();
                         });
}

void Listener::start_session(tcp::socket socket) {
  auto [slot, refusal] = admit(context_, socket);
  if (context_.tls) {
    std::make_shared<HttpSession<TlsStream>>(context_, TlsStream(std::move(socket), *context_.tls),
                                             std::move(slot), refusal)
        ->start();
  } else {
    std::make_shared<HttpSession<PlainStream>>(context_, PlainStream(std::move(socket)),
                                               std::move(slot), refusal)
        ->start();
  }
}

// EMFILE and the like persist until connections close: accepting again at once would spin and
// flood the log.
void Listener::back_off(beast::error_code ec) {
  backoff_ =
      backoff_.count() == 0 ? first_accept_backoff : std::min(2 * backoff_, max_accept_backoff);
  ++accept_errors_;
  log_line("error: accept: " + ec.message() + "; retrying in " + std::to_string(backoff_.count()) +
           " ms");
  retry_timer_.expires_after(backoff_);
  retry_timer_.async_wait([self = shared_from_this()](beast::error_code wait_ec) {
    if (wait_ec || !self->acceptor_.is_open()) return;
    self->accept_next();
  });
}

template class HttpSession<PlainStream>;
template class HttpSession<TlsStream>;

}  // namespace deformd::server
