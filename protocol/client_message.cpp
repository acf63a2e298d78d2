#include "protocol/client_message.hpp"

#include <exception>
#include <utility>

#include "protocol/frames.hpp"
#include "protocol/wire_json.hpp"

namespace deformd::protocol {
namespace {

using nlohmann::json;

WireJsonLimits json_limits_of(const CommandLimits& limits) {
  WireJsonLimits json_limits;
  json_limits.max_bytes = limits.max_text_bytes;
  return json_limits;
}

ClientMessage refused(Error error, json request_id = nullptr) {
  ClientMessage message;
  message.error = std::move(error);
  message.request_id = std::move(request_id);
  return message;
}

ClientMessage classify(std::string_view text, const CommandLimits& limits, PointField form) {
  auto parsed = parse_wire_json(text, json_limits_of(limits));
  if (!parsed.ok()) return refused(parsed.error());
  json& message = parsed.value();
  if (!message.is_object())
    return refused(make_error(error_code::bad_json, "expected a JSON object"));
  json request_id = request_id_of(message, form);
  const auto op = message.find("op");
  if (op == message.end() || !op->is_string()) {
    return refused(make_error(error_code::unknown_op, "op: expected a string"),
                   std::move(request_id));
  }
  ClientMessage out;
  out.request_id = request_id;
  if (is_session_op(op->get_ref<const std::string&>())) {
    auto session = parse_session_request(message);
    if (!session.ok()) return refused(session.error(), std::move(request_id));
    out.body = std::move(session).value();
    return out;
  }
  CommandMessage command;
  if (const auto it = message.find("mesh"); it != message.end()) {
    if (!it->is_string() || !is_valid_mesh_id(it->get_ref<const std::string&>())) {
      return refused(make_error(error_code::bad_argument,
                                "mesh: expected a mesh id (1-64 of A-Z a-z 0-9 . _ -)"),
                     std::move(request_id));
    }
    command.mesh = it->get<std::string>();
    message.erase(it);
  }
  auto parsed_command = parse_command(message, limits, form);
  if (!parsed_command.ok()) return refused(parsed_command.error(), std::move(request_id));
  command.command = std::move(parsed_command).value();
  out.body = std::move(command);
  return out;
}

CommandBatch refused_body(Error error) {
  CommandBatch body;
  body.error = std::move(error);
  return body;
}

CommandBatch read_body(std::string_view text, const CommandLimits& limits) {
  auto parsed = parse_wire_json(text, json_limits_of(limits));
  if (!parsed.ok()) return refused_body(parsed.error());
  const json& value = parsed.value();
  CommandBatch body;
  body.batch = value.is_array();
  if (body.batch && value.size() > max_batch_commands) {
    return refused_body(
        make_error(error_code::too_large,
                   "more than " + std::to_string(max_batch_commands) + " commands in one request"));
  }
  const std::size_t count = body.batch ? value.size() : 1;
  body.commands.reserve(count);
  for (std::size_t k = 0; k < count; ++k) {
    const json& element = body.batch ? value[k] : value;
    auto command = parse_command(element, limits);
    if (!command.ok()) {
      CommandBatch failed = refused_body(command.error());
      failed.batch = body.batch;
      failed.request_id = request_id_of(element);
      if (body.batch) failed.error_index = k;
      return failed;
    }
    body.commands.push_back(std::move(command).value());
  }
  return body;
}

}  // namespace

ClientMessage parse_client_message(std::string_view text, const CommandLimits& limits,
                                   PointField form) {
  try {
    return classify(text, limits, form);
  } catch (const std::bad_alloc&) {
    throw;
  } catch (const std::exception& error) {
    return refused(make_error(error_code::internal,
                              std::string("reading the message failed: ") + error.what()));
  }
}

CommandBatch parse_command_body(std::string_view text, const CommandLimits& limits) {
  try {
    return read_body(text, limits);
  } catch (const std::bad_alloc&) {
    throw;
  } catch (const std::exception& error) {
    return refused_body(make_error(error_code::internal,
                                   std::string("reading the commands failed: ") + error.what()));
  }
}

}  // namespace deformd::protocol
