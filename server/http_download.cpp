#include "server/http_download.hpp"

#include "server/http_text.hpp"

#include <zlib.h>

#include <algorithm>
#include <cctype>
#include <charconv>
#include <climits>
#include <cstdio>
#include <cstdlib>
#include <stdexcept>

namespace deformd::server {
namespace {

/// Calls `member` with each comma-separated member of a header list, blanks trimmed.
template <class Member>
void for_each_member(std::string_view field, Member member) {
  while (!field.empty()) {
    const std::size_t comma = field.find(',');
    member(trim_blanks(field.substr(0, comma)));
    field = comma == std::string_view::npos ? std::string_view() : field.substr(comma + 1);
  }
}

/// The q-value of one Accept-Encoding member's parameters (`;q=0.5`), 1 when absent, -1 when
/// malformed (RFC 9110 12.4.2: 0 to 1, at most three decimals).
double q_value(std::string_view params) {
  double q = 1.0;
  while (!params.empty()) {
    const std::size_t semi = params.find(';');
    const std::string_view param = trim_blanks(params.substr(0, semi));
    params = semi == std::string_view::npos ? std::string_view() : params.substr(semi + 1);
    if (param.size() < 2 || lower_ascii(param.substr(0, 2)) != "q=") continue;
    const std::string_view value = param.substr(2);
    if (value.empty() || value.size() > 5 || (value[0] != '0' && value[0] != '1')) return -1;
    for (std::size_t i = 1; i < value.size(); ++i) {
      if (!(i == 1 ? value[i] == '.' : std::isdigit(static_cast<unsigned char>(value[i])))) {
        return -1;
      }
    }
    q = std::strtod(std::string(value).c_str(), nullptr);
    if (q > 1.0) return -1;
  }
  return q;
}

}  // namespace

std::string download_etag(std::string_view mesh, std::uint64_t revision, std::string_view format,
                          std::uint32_t crc, bool gzip) {
  char hex[9];
  std::snprintf(hex, sizeof hex, "%08x", crc);
  std::string tag(1, '"');
  tag.append(mesh).append(".r").append(std::to_string(revision)).append(".").append(format);
  tag.append(".").append(hex).append(gzip ? "+gzip\"" : "\"");
  return tag;
}

bool if_none_match_matches(std::string_view field, std::string_view etag) {
  if (trim_blanks(field) == "*") return true;
  bool matched = false;
  for_each_member(field, [&](std::string_view member) {
    if (member.size() >= 2 && member.substr(0, 2) == "W/") member.remove_prefix(2);
    // Ours is always strong and quoted: an unquoted member never equals it.
    matched = matched || (member.size() >= 2 && member.front() == '"' && member == etag);
  });
  return matched;
}

bool accepts_gzip(std::string_view field) {
  double gzip_q = -1, star_q = -1;
  for_each_member(field, [&](std::string_view member) {
    const std::size_t semi = member.find(';');
    const std::string coding = lower_ascii(trim_blanks(member.substr(0, semi)));
    const double q =
        q_value(semi == std::string_view::npos ? std::string_view() : member.substr(semi + 1));
    if (coding == "gzip" || coding == "x-gzip") {
      gzip_q = std::max(gzip_q, q);
    } else if (coding == "*") {
      star_q = std::max(star_q, q);
    }
  });
  if (gzip_q >= 0) return gzip_q > 0;
  return star_q > 0;
}

std::string gzip_compress(std::string_view bytes) {
  // zlib counts in 32 bits; a download is far below (--max-vertices bounds it).
  if (bytes.size() > UINT_MAX / 2) throw std::runtime_error("gzip: over 2 GiB");
  z_stream z{};
  // 15 window bits + 16: a gzip header and trailer instead of zlib's; memory level 8 (default).
  if (deflateInit2(&z, Z_BEST_SPEED, Z_DEFLATED, 15 + 16, 8, Z_DEFAULT_STRATEGY) != Z_OK) {
    throw std::runtime_error("gzip: deflateInit2 failed");
  }
  std::string out(deflateBound(&z, static_cast<uLong>(bytes.size())), '\0');
  z.next_in = reinterpret_cast<Bytef*>(const_cast<char*>(bytes.data()));
  z.avail_in = static_cast<uInt>(bytes.size());
  z.next_out = reinterpret_cast<Bytef*>(out.data());
  z.avail_out = static_cast<uInt>(out.size());
  const int status = deflate(&z, Z_FINISH);
  const std::size_t written = out.size() - z.avail_out;
  deflateEnd(&z);
  if (status != Z_STREAM_END) throw std::runtime_error("gzip: deflate did not finish");
  out.resize(written);
  return out;
}

std::optional<std::uint64_t> parse_download_revision(std::string_view text) {
  if (text.empty() ||
      !std::all_of(text.begin(), text.end(), [](char c) { return c >= '0' && c <= '9'; })) {
    return std::nullopt;
  }
  std::uint64_t value = 0;
  const auto [end, error] = std::from_chars(text.data(), text.data() + text.size(), value);
  if (error != std::errc() || end != text.data() + text.size()) return std::nullopt;
  return value;
}

std::string download_disposition(std::string_view mesh, std::uint64_t revision,
                                 std::string_view format) {
  std::string value = "attachment; filename=\"";
  value.append(mesh).append("-r").append(std::to_string(revision)).append(".").append(format);
  return value.append("\"");
}

}  // namespace deformd::server
