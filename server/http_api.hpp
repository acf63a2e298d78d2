#pragma once
// The HTTP API and static files (PROTOCOL.md section 3): routing of one request to its answer.

#include <functional>
#include <optional>
#include <string>
#include <string_view>
#include <utility>
#include <vector>

#include <boost/beast/http.hpp>

#include "protocol/error.hpp"
#include "server/context.hpp"

namespace deformd::server {

using HttpRequest = boost::beast::http::request<boost::beast::http::string_body>;
using HttpResponse = boost::beast::http::response<boost::beast::http::string_body>;
/// Sends the answer; may be called from any thread, exactly once.
using Respond = std::function<void(HttpResponse)>;

/// protocol/schema/openapi.json, the OpenAPI 3.1 document of this API (embedded at build time by
/// embed_text.cmake), served at GET /api/openapi.json.
std::string_view openapi_json();

/// The status of an error code (PROTOCOL.md 1.4).
unsigned http_status_of(std::string_view code);

/// A JSON error response {"error":{"code","message"}}.
HttpResponse error_response(const protocol::Error& error, unsigned version);

/// Splits "a=1&b=x%20y" into decoded pairs; nullopt for a malformed escape.
std::optional<std::vector<std::pair<std::string, std::string>>> parse_query(std::string_view query);

/// Decodes %XX escapes (and '+' as space when `plus_is_space`); nullopt when malformed.
std::optional<std::string> percent_decode(std::string_view text, bool plus_is_space);

/// What the access rules (PROTOCOL.md 5) say of one request: the caller's role, or the answer
/// that refuses it.
struct AccessResult {
  Role role = Role::none;
  std::optional<HttpResponse> refusal;
};

/// The token of the request's Authorization header: nullopt when it has none, "" when it is not
/// `Bearer TOKEN` (which no configured token matches).
std::optional<std::string_view> header_token(const HttpRequest& request);

/// Applies the access rules to `request`, in this order: its Host must name this server (403
/// forbidden; an HTTP/1.1 request without Host is 400); when `check_origin`, its Origin, if it
/// has one, must be allowed (403 forbidden); when `need` is read or edit and tokens are
/// configured, `token` must be a configured one (401 unauthorized, with WWW-Authenticate:
/// Bearer); when `need` is edit, its role must be edit (403 forbidden).
AccessResult check_access(ServerContext& context, const HttpRequest& request, Need need,
                          std::optional<std::string_view> token, bool check_origin);

/// Answers `request` (never an upgrade). Work that may take long (reading an upload, commands,
/// writing a mesh) runs on the compute pool; `respond` is called when it is done.
void handle_http_request(ServerContext& context, HttpRequest&& request, Respond respond);

}  // namespace deformd::server
