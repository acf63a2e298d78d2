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

/// The status of an error code (PROTOCOL.md 1.4).
unsigned http_status_of(std::string_view code);

/// A JSON error response {"error":{"code","message"}}.
HttpResponse error_response(const protocol::Error& error, unsigned version);

/// Splits "a=1&b=x%20y" into decoded pairs; nullopt for a malformed escape.
std::optional<std::vector<std::pair<std::string, std::string>>> parse_query(std::string_view query);

/// Decodes %XX escapes (and '+' as space when `plus_is_space`); nullopt when malformed.
std::optional<std::string> percent_decode(std::string_view text, bool plus_is_space);

/// Answers `request` (never an upgrade). Work that may take long (reading an upload, commands,
/// writing a mesh) runs on the compute pool; `respond` is called when it is done.
void handle_http_request(ServerContext& context, HttpRequest&& request, Respond respond);

}  // namespace deformd::server
