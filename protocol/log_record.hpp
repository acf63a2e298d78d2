#pragma once
// The command log's records: one applied command a line, as `deformd apply` reads it, with its
// revision and a checksum so that a torn or damaged line is told from a good one.
//
//   {"revision":R,"by":"s3","kept_region":true,<the command's fields, command_json>,
//    "crc32c":"hhhhhhhh"}\n
//
// R is the mesh's revision after the command (the first command of a mesh is revision 1).
// "by", when the command had an author (MeshEditor::apply's: a session id, "http"), names it;
// it is absent otherwise. "kept_region" (only ever true) says that the twist took a kept region
// (EditResult::kept_region) instead of finding one: a replay applies a record without it with
// KeptRegions::ignored, so that logs written before the rule existed replay as they were made.
// hhhhhhhh: 8 lower-case hex digits, the CRC-32C of the line's bytes before `,"crc32c":` (from
// the `{` on). A record counts only with its newline: a line cut anywhere, even just before
// the newline, is torn. Every line of a log is also plain JSON, and its command fields are
// exactly a command of PROTOCOL.md 1.2 (parse_command after removing "revision", "by" and
// "crc32c").

#include <cstdint>
#include <optional>
#include <string>
#include <string_view>

#include "core/commands.hpp"
#include "protocol/command_json.hpp"
#include "protocol/error.hpp"

namespace deformd::protocol {

/// The suffix after the checksummed part: `,"crc32c":"` + 8 hex + `"}` + newline.
inline constexpr std::size_t log_record_suffix_bytes = 22;

/// The record of `command` applied as revision `revision` by `author` (none: no "by"), newline
/// included; "kept_region":true when `kept_region`. Text that is not UTF-8 in the author is
/// replaced. Throws only std::bad_alloc.
std::string encode_log_record(std::uint64_t revision, const Command& command,
                              std::optional<std::string_view> author = std::nullopt,
                              bool kept_region = false);

/// True when `line` (without its newline) ends in a well-formed `"crc32c"` field: a line in log
/// form, as opposed to a plain command.
bool looks_like_log_record(std::string_view line);

struct LogRecord {
  std::uint64_t revision = 0;
  Command command;
  std::optional<std::string> author;  ///< its "by"
  bool kept_region = false;           ///< its "kept_region"
};

/// Checks and parses one record; `line` without its newline. Errors: bad_json "checksum ..."
/// when the line is not in log form or its CRC does not match; bad_argument for a bad
/// "revision", a "by" that is not a string, a "kept_region" that is not true or is not on a
/// twist; the errors of parse_command for the command. Never throws.
Result<LogRecord> decode_log_record(std::string_view line, const CommandLimits& limits = {});

}  // namespace deformd::protocol
