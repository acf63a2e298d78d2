#pragma once
// What a client sends, classified: one WebSocket text message (a session request or a command)
// and one HTTP command body (a command or a batch). The server's only way in for both; never
// throws on wire data.

#include <cstddef>
#include <optional>
#include <string>
#include <string_view>
#include <variant>
#include <vector>

#include <nlohmann/json.hpp>

#include "protocol/command_json.hpp"
#include "protocol/error.hpp"
#include "protocol/messages.hpp"

namespace deformd::protocol {

/// A command sent over WebSocket, with the mesh it names ("mesh", optional: else the
/// connection's open mesh).
struct CommandMessage {
  std::optional<std::string> mesh;
  ParsedCommand command;
};

/// One WebSocket text message, classified. When `error` is set the message is refused with it
/// (and `request_id` is the client's id where it could be read, for the reply); otherwise
/// `body` holds the request.
struct ClientMessage {
  std::variant<std::monostate, SessionRequest, CommandMessage> body;
  std::optional<Error> error;
  nlohmann::json request_id;
};

/// Parses one WebSocket text message (PROTOCOL.md section 1): JSON by parse_wire_json (at most
/// `limits.max_text_bytes`), an object with a string "op"; hello/list/open/close by
/// parse_session_request, anything else by parse_command after taking out "mesh" (a valid mesh
/// id). `form`: the connection's version's (PointField::point in version 2). Errors: those of
/// parse_wire_json, parse_session_request and parse_command, and unknown_op for a missing or
/// non-string op. Never throws (std::bad_alloc only).
ClientMessage parse_client_message(std::string_view text, const CommandLimits& limits,
                                   PointField form = PointField::point_or_id);

/// At most this many commands in one HTTP batch.
inline constexpr std::size_t max_batch_commands = 1000;

/// An HTTP command body (POST /api/meshes/{id}/commands): one command object, or an array of
/// at most max_batch_commands of them. When `error` is set the body is refused (nothing is to
/// be applied); `error_index` is the failing command's index in a batch, `request_id` its id.
struct CommandBatch {
  bool batch = false;
  std::vector<ParsedCommand> commands;
  std::optional<Error> error;
  std::optional<std::size_t> error_index;
  nlohmann::json request_id;
};

/// Parses an HTTP command body (at most `limits.max_text_bytes`). Errors: those of
/// parse_wire_json and parse_command; too_large for more than max_batch_commands. An empty
/// batch is valid (no commands). Never throws (std::bad_alloc only).
CommandBatch parse_command_body(std::string_view text, const CommandLimits& limits);

}  // namespace deformd::protocol
