#pragma once
// For the server tests that drive sockets with Beast themselves (raw connections, TLS, reading
// a response by hand): the namespaces and a bounded wait for one asynchronous operation.

#include <boost/asio/connect.hpp>
#include <boost/asio/io_context.hpp>
#include <boost/asio/ip/tcp.hpp>
#include <boost/beast/core.hpp>
#include <boost/beast/http.hpp>
#include <boost/beast/websocket.hpp>
#include <chrono>

#include "server_harness.hpp"

namespace deformd::test {

namespace net = boost::asio;
namespace beast = boost::beast;
namespace websocket = beast::websocket;

/// Runs one asynchronous operation on `io` to completion or `timeout` (then cancels it).
template <class Start>
beast::error_code run_bounded(net::io_context& io, beast::tcp_stream& stream, Start start,
                              std::chrono::milliseconds timeout) {
  bool done = false;
  beast::error_code result;
  start([&](beast::error_code ec, auto&&...) {
    result = ec;
    done = true;
  });
  io.restart();
  io.run_for(timeout);
  if (!done) {
    stream.socket().cancel();
    io.restart();
    io.run_for(std::chrono::seconds(1));
    return beast::error::timeout;
  }
  return result;
}

}  // namespace deformd::test
