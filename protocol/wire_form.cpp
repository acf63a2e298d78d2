#include "protocol/wire_form.hpp"

#include <string>

namespace deformd::protocol {
namespace {

using nlohmann::json;

bool is_push(std::string_view type) {
  return type == "metadata" || type == "update" || type == "state" || type == "mesh_state" ||
         type == "presence";
}

/// In every element of message[key] (an array of objects): "point" renamed to "id" (v1) or
/// copied to "id" (http).
void name_points(json& message, std::string_view key, bool keep_point) {
  const auto it = message.find(key);
  if (it == message.end() || !it->is_array()) return;
  for (json& entry : *it) {
    if (!entry.is_object()) continue;
    const auto point = entry.find("point");
    if (point == entry.end()) continue;
    json value = *point;
    if (!keep_point) entry.erase(point);
    entry["id"] = std::move(value);
  }
}

}  // namespace

WireForm wire_form_of(int version) {
  return version == 2 ? WireForm::v2 : WireForm::v1;
}

json wire_message(json message, WireForm form) {
  if (form == WireForm::v2 || !message.is_object()) return message;
  if (form == WireForm::http) return http_body(std::move(message));
  std::string type;
  if (const auto it = message.find("type"); it != message.end()) {
    if (it->is_string()) type = it->get<std::string>();
    message.erase(it);
  }
  if (is_push(type)) message["op"] = type;
  name_points(message, "points", false);
  name_points(message, "control_points", false);
  if (type == "update") {
    const auto commands = message.find("commands");
    if (commands != message.end() && commands->is_array()) {
      json last_op = nullptr;
      if (!commands->empty() && commands->back().is_object()) {
        last_op = commands->back().value("op", json(nullptr));
      }
      const std::size_t count = commands->size();
      message["command"] = std::move(last_op);
      message["commands"] = count;
    }
  }
  return message;
}

json http_body(json body) {
  if (!body.is_object()) return body;
  name_points(body, "points", true);
  name_points(body, "control_points", true);
  return body;
}

}  // namespace deformd::protocol
