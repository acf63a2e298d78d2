#include "protocol/log_record.hpp"

#include <cstdio>
#include <exception>
#include <variant>

#include "protocol/crc32c.hpp"
#include "protocol/wire_json.hpp"

namespace deformd::protocol {
namespace {

using nlohmann::json;

constexpr std::string_view crc_key = R"(,"crc32c":")";

bool is_lower_hex(char c) {
  return (c >= '0' && c <= '9') || (c >= 'a' && c <= 'f');
}

}  // namespace

std::string encode_log_record(std::uint64_t revision, const Command& command,
                              std::optional<std::string_view> author, bool kept_region) {
  // command_json's dump starts with '{' and ends with '}': splice the revision (and author) in
  // front.
  const std::string fields =
      command_json(command).dump(-1, ' ', false, json::error_handler_t::replace);
  std::string line = "{\"revision\":" + std::to_string(revision) + ",";
  if (author) {
    line += "\"by\":";
    line += json(std::string(*author)).dump(-1, ' ', false, json::error_handler_t::replace);
    line += ',';
  }
  if (kept_region) line += "\"kept_region\":true,";
  line.append(fields, 1, fields.size() - 2);
  char crc[16];
  std::snprintf(crc, sizeof crc, "%08x", static_cast<unsigned>(crc32c(line)));
  line += crc_key;
  line += crc;
  line += "\"}\n";
  return line;
}

bool looks_like_log_record(std::string_view line) {
  constexpr std::size_t tail = log_record_suffix_bytes - 1;  // no newline here
  if (line.size() < tail + 1) return false;
  const std::string_view end = line.substr(line.size() - tail);
  if (end.substr(0, crc_key.size()) != crc_key || end.substr(tail - 2) != "\"}") return false;
  for (char c : end.substr(crc_key.size(), 8)) {
    if (!is_lower_hex(c)) return false;
  }
  return true;
}

Result<LogRecord> decode_log_record(std::string_view line, const CommandLimits& limits) {
  try {
    if (!looks_like_log_record(line)) {
      return make_error(error_code::bad_json,
                        "checksum: the line does not end in a \"crc32c\" field");
    }
    const std::size_t body = line.size() - (log_record_suffix_bytes - 1);
    const std::string_view hex = line.substr(body + crc_key.size(), 8);
    std::uint32_t stored = 0;
    for (char c : hex)
      stored = stored * 16 + static_cast<std::uint32_t>(c <= '9' ? c - '0' : c - 'a' + 10);
    if (crc32c(line.substr(0, body)) != stored) {
      return make_error(error_code::bad_json, "checksum: the line's CRC-32C does not match");
    }
    WireJsonLimits json_limits;
    json_limits.max_bytes = limits.max_text_bytes + 64;
    auto message = parse_wire_json(line, json_limits);
    if (!message.ok()) return message.error();
    json object = std::move(message).value();
    if (!object.is_object()) return make_error(error_code::bad_json, "expected a JSON object");
    const auto revision = object.find("revision");
    if (revision == object.end() || !revision->is_number_unsigned() ||
        revision->get<std::uint64_t>() == 0) {
      return make_error(error_code::bad_argument, "revision: expected an integer > 0");
    }
    LogRecord record;
    record.revision = revision->get<std::uint64_t>();
    object.erase("revision");
    object.erase("crc32c");
    if (const auto by = object.find("by"); by != object.end()) {
      if (!by->is_string()) return make_error(error_code::bad_argument, "by: expected a string");
      record.author = by->get<std::string>();
      object.erase(by);
    }
    if (const auto kept = object.find("kept_region"); kept != object.end()) {
      if (!kept->is_boolean() || !kept->get<bool>()) {
        return make_error(error_code::bad_argument, "kept_region: expected true (or no field)");
      }
      record.kept_region = true;
      object.erase(kept);
    }
    if (object.contains("id")) {
      // Only the version 1 form's id of a rotate or scale naming its one point.
      const auto op = object.find("op");
      if (op == object.end() || !op->is_string() || object.contains("points") ||
          (op->get<std::string>() != "rotate" && op->get<std::string>() != "scale")) {
        return make_error(error_code::bad_argument, "id: a log record has no request id");
      }
    }
    auto parsed = parse_command(object, limits);
    if (!parsed.ok()) return parsed.error();
    record.command = std::move(parsed.value().command);
    if (record.kept_region && !std::holds_alternative<TwistCommand>(record.command.body)) {
      return make_error(error_code::bad_argument, "kept_region: only a twist takes a region");
    }
    return record;
  } catch (const std::exception& e) {
    return make_error(error_code::internal,
                      std::string("reading a log record failed: ") + e.what());
  } catch (...) {
    return make_error(error_code::internal, "reading a log record failed");
  }
}

}  // namespace deformd::protocol
