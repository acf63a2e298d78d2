#include "server/run_command.hpp"

#include <exception>
#include <iterator>
#include <new>
#include <string>

#include "protocol/messages.hpp"
#include "protocol/server_messages.hpp"

namespace deformd::server {
namespace {

using nlohmann::json;

CommandOutcome failed(const protocol::ParsedCommand& command, std::string_view code,
                      std::string message) {
  CommandOutcome outcome;
  outcome.reply =
      protocol::error_json(protocol::make_error(code, std::move(message)), command.request_id);
  return outcome;
}

}  // namespace

const char* op_name(const CommandBody& body) {
  static constexpr const char* names[] = {"move", "rotate", "scale", "twist",
                                          "undo", "redo",   "reset"};
  static_assert(std::variant_size_v<CommandBody> == std::size(names));
  return names[body.index()];
}

CommandOutcome run_command(MeshEditor& editor, const protocol::ParsedCommand& command,
                           std::string_view mesh_id, std::vector<PointPose>& last_poses,
                           std::optional<std::string_view> author) {
  try {
    CommandOutcome outcome;
    try {
      outcome.result = editor.apply(command.command, author);
    } catch (const CommandError& e) {
      return failed(command, e.code(), e.what());
    } catch (const std::bad_alloc&) {
      return failed(command, protocol::error_code::too_large, "out of memory applying the command");
    }
    outcome.ok = true;
    outcome.points = json::array();
    for (std::uint32_t j = 0; j < last_poses.size(); ++j) {
      const PointPose& pose = editor.pose(j);
      if (pose != last_poses[j]) {
        last_poses[j] = pose;
        outcome.points.push_back(protocol::pose_json(j, pose));
      }
    }
    outcome.changed =
        outcome.result.all_changed ? editor.positions().size() / 3 : outcome.result.changed.size();
    outcome.reply =
        protocol::edit_reply_json(op_name(command.command.body), mesh_id, editor.revision(),
                                  outcome.changed, outcome.points, command.request_id,
                                  outcome.result.undone, outcome.result.redone);
    return outcome;
  } catch (const std::exception& e) {
    return failed(command, protocol::error_code::internal,
                  std::string("the command failed: ") + e.what());
  } catch (...) {
    return failed(command, protocol::error_code::internal, "the command failed");
  }
}

}  // namespace deformd::server
