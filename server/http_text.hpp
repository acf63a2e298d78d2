#pragma once
// Small rules for the text of HTTP header values and token files: ASCII case, blanks, media
// types. Header-only, no allocation beyond the returned string.

#include <algorithm>
#include <string>
#include <string_view>

namespace deformd::server {

/// `text` with A-Z as a-z (ASCII only: header names, schemes, hosts, media types).
inline std::string lower_ascii(std::string_view text) {
  std::string out(text);
  std::transform(out.begin(), out.end(), out.begin(),
                 [](char c) { return c >= 'A' && c <= 'Z' ? static_cast<char>(c - 'A' + 'a') : c; });
  return out;
}

/// `text` without spaces, tabs and carriage returns at either end.
inline std::string_view trim_blanks(std::string_view text) {
  const auto blank = [](char c) { return c == ' ' || c == '\t' || c == '\r'; };
  while (!text.empty() && blank(text.front())) text.remove_prefix(1);
  while (!text.empty() && blank(text.back())) text.remove_suffix(1);
  return text;
}

/// The media type of a Content-Type value: lower case, without parameters and blanks
/// ("Application/JSON; charset=utf-8" -> "application/json").
inline std::string media_type(std::string_view content_type) {
  return lower_ascii(trim_blanks(content_type.substr(0, content_type.find(';'))));
}

}  // namespace deformd::server
