#pragma once
// The HTTP side of `deformd load`: one request a connection to the server of --url, with a
// deadline (PROTOCOL.md 3).

#include <chrono>
#include <cstddef>
#include <string>
#include <string_view>

#include "load/load_options.hpp"

namespace deformd::load {

/// The largest answer body read (a PLY of the largest mesh the server takes is ~100 MB).
inline constexpr std::size_t max_http_body_bytes = std::size_t{1} << 30;

struct HttpAnswer {
  unsigned status = 0;
  std::string body;
  std::string content_type;
};

/// "HTTP 409 mesh_exists: ..." from an answer's status and its {"error":{code,message}} body
/// (or the start of a body that is not one).
std::string describe_http_error(const HttpAnswer& answer);

/// Requests to one server: `Host` from the URL, `Authorization: Bearer TOKEN` when a token is
/// given, paths under the URL's API prefix.
class HttpClient {
 public:
  HttpClient(ServerUrl url, std::string token);

  /// One request on a new connection; `target` starts with "/api/..." (the prefix is added).
  /// content_type "" sends none. Throws std::runtime_error when the server cannot be reached,
  /// the exchange is not done within `timeout`, or the answer is malformed or over
  /// max_http_body_bytes. Any HTTP status is an answer, not an exception.
  HttpAnswer request(std::string_view method, const std::string& target, std::string body = {},
                     std::string_view content_type = {},
                     std::chrono::milliseconds timeout = std::chrono::seconds(60)) const;

  HttpAnswer get(const std::string& target,
                 std::chrono::milliseconds timeout = std::chrono::seconds(60)) const {
    return request("GET", target, {}, {}, timeout);
  }

 private:
  ServerUrl url_;
  std::string token_;
};

}  // namespace deformd::load
