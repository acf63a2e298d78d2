#pragma once
// A guard run before parsing JSON from the wire: nesting deeper than a small bound is refused,
// so that no parser, destructor or dump() ever recurses deeply on client input.

#include <optional>
#include <string_view>

#include "protocol/error.hpp"

namespace deformd::server {

inline constexpr int max_json_nesting = 64;

/// bad_json when arrays/objects nest deeper than max_json_nesting (strings are skipped).
inline std::optional<protocol::Error> check_json_nesting(std::string_view text) {
  int depth = 0;
  bool in_string = false, escaped = false;
  for (const char c : text) {
    if (in_string) {
      if (escaped) {
        escaped = false;
      } else if (c == '\\') {
        escaped = true;
      } else if (c == '"') {
        in_string = false;
      }
    } else if (c == '"') {
      in_string = true;
    } else if (c == '[' || c == '{') {
      if (++depth > max_json_nesting) {
        return protocol::make_error(protocol::error_code::bad_json,
                                    "JSON nested deeper than 64 levels");
      }
    } else if (c == ']' || c == '}') {
      --depth;
    }
  }
  return std::nullopt;
}

}  // namespace deformd::server
