#pragma once
// JSON text from the wire (WebSocket messages, HTTP bodies, `deformd apply` lines) into a
// nlohmann::json value: the one complete defence every entry point shares.

#include <cstddef>
#include <initializer_list>
#include <optional>
#include <string>
#include <string_view>

#include <nlohmann/json.hpp>

#include "protocol/error.hpp"

namespace deformd::protocol {

/// Bounds on one JSON text.
struct WireJsonLimits {
  std::size_t max_bytes = std::size_t{4} << 20;  ///< length of the text
  int max_depth = 64;                            ///< arrays/objects nested at most this deep
};

/// Parses one JSON text. Never throws (std::bad_alloc only when the process is out of memory
/// for a value no larger than the text). Errors:
/// - too_large: more than max_bytes;
/// - bad_json: not JSON (nlohmann's message with line and column), or nested deeper than
///   max_depth (checked while parsing, so no parser, destructor or dump() recurses deeply);
/// - bad_argument: a number outside the range of a double (1e400, a 400-digit integer), naming
///   where it is: "points[0].to[1]: number out of range" ("(top level)" for a bare number).
/// Duplicate keys: the last one wins (as nlohmann's own parser does).
Result<nlohmann::json> parse_wire_json(std::string_view text, const WireJsonLimits& limits = {});

/// Wire text to quote in an error message: printable ASCII only (other bytes become '?'), at
/// most 64 bytes (then "..."), so the message is valid UTF-8 whatever the input. The one
/// sanitiser of protocol/: every name or value from the wire quoted in a message goes through it.
std::string shown(std::string_view text);

/// The one field checker of protocol/: bad_argument "PATH: unknown field \"NAME\"" (no
/// "PATH: " when `path` is empty; NAME through shown()) for the first member of `object` whose
/// name is not in `allowed`, else nullopt. `object` must be an object. Never throws.
std::optional<Error> check_fields(const nlohmann::json& object, std::string_view path,
                                  std::initializer_list<std::string_view> allowed);

/// The longest request id, in bytes of its JSON text (PROTOCOL.md 1.1).
inline constexpr std::size_t max_request_id_bytes = 128;

/// The one rule for a request id, of commands and session requests alike (PROTOCOL.md 1.1):
/// any JSON scalar (string, number, boolean or null; null is the same as no id) of at most
/// `max_bytes` bytes as JSON text. Returns the id, or bad_argument "id: expected a string,
/// number, boolean or null" for an array or object, too_large "id: longer than N bytes of JSON"
/// for a longer one. Never throws.
Result<nlohmann::json> read_request_id(const nlohmann::json& id,
                                       std::size_t max_bytes = max_request_id_bytes);

}  // namespace deformd::protocol
