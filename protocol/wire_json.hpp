#pragma once
// JSON text from the wire (WebSocket messages, HTTP bodies, `deformd apply` lines) into a
// nlohmann::json value: the one complete defence every entry point shares.

#include <cstddef>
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

}  // namespace deformd::protocol
