// HTTP download semantics of `GET /api/meshes/{id}/mesh` (PROTOCOL.md 3): the entity tag,
// conditional requests (If-None-Match, RFC 9110 13.1.2), content negotiation of gzip
// (Accept-Encoding, RFC 9110 12.5.3) and the file name (Content-Disposition, RFC 6266).
// Free functions over strings: no Beast, no mesh.
#pragma once

#include <cstdint>
#include <optional>
#include <string>
#include <string_view>

namespace deformd::server {

/// The strong entity tag of one representation, quotes included:
/// `"ID.rREVISION.FORMAT.CRC"` with CRC the CRC-32C of the identity bytes as 8 hex digits, and
/// `+gzip` appended for the gzip-coded bytes (a content coding is another representation).
/// The CRC keeps the tag honest when a mesh is deleted and uploaded again under its id, or its
/// file changes between runs (the revision starts again at 0).
std::string download_etag(std::string_view mesh, std::uint64_t revision, std::string_view format,
                          std::uint32_t crc, bool gzip);

/// Whether an If-None-Match field value matches `etag` (weak comparison, as the RFC asks for
/// If-None-Match): `*`, or a comma-separated list of entity tags with or without `W/`.
/// A malformed member never matches (the request is then answered in full).
bool if_none_match_matches(std::string_view field, std::string_view etag);

/// Whether an Accept-Encoding field value accepts gzip: `gzip` (or `x-gzip`) with a q-value
/// above 0, or `*` above 0 when gzip is not named. An empty field accepts nothing but identity.
bool accepts_gzip(std::string_view field);

/// `bytes` as a gzip member (RFC 1952) made with zlib at its fastest level. Throws
/// std::runtime_error over 2 GiB or when zlib fails (out of memory).
std::string gzip_compress(std::string_view bytes);

/// The value of a download's `revision` query parameter: a decimal unsigned integer, digits
/// only (leading zeros allowed; no sign, blank or other character), at most 2^64 - 1.
/// nullopt when it is not one.
std::optional<std::uint64_t> parse_download_revision(std::string_view text);

/// The Content-Disposition of a download: `attachment; filename="ID-rREVISION.FORMAT"`. Mesh
/// ids are letters, digits, `-`, `_` and `.` (PROTOCOL.md 1), so the name needs no escaping.
std::string download_disposition(std::string_view mesh, std::uint64_t revision,
                                 std::string_view format);

}  // namespace deformd::server
