#pragma once
// One command applied to a mesh's editor, with its reply: the step of the command path between
// parsing (protocol/client_message.hpp) and broadcasting (MeshEntry). Catches everything.

#include <optional>
#include <string_view>
#include <vector>

#include <nlohmann/json.hpp>

#include "core/editor.hpp"
#include "protocol/command_json.hpp"

namespace deformd::server {

/// What one command did.
struct CommandOutcome {
  bool ok = false;
  /// ok: {"ok":true,"op","mesh","revision","changed","points"[,"id"]} (PROTOCOL.md 1.2);
  /// else the error reply {"id","error":{"code","message"}}.
  nlohmann::json reply;
  EditResult result;              ///< ok only
  nlohmann::json points;          ///< ok only: the poses that changed (as in the reply)
  std::size_t changed = 0;        ///< ok only: vertices changed
};

/// Applies `command` to `editor` and builds its reply. `last_poses` (one per control point) are
/// the poses the clients know; the changed ones are updated and listed in the reply. Never
/// throws: CommandError gives its code; std::bad_alloc too_large; anything else internal (and
/// nothing changed, as MeshEditor::apply promises). `author` (a session id, "http", or none for
/// a replayed command) goes with the history entry the command starts; an undo's or redo's
/// reply names the entry it moved ("undone", "redone").
CommandOutcome run_command(MeshEditor& editor, const protocol::ParsedCommand& command,
                           std::string_view mesh_id, std::vector<PointPose>& last_poses,
                           std::optional<std::string_view> author = std::nullopt);

/// "move", "rotate", ... : the op of a command body.
const char* op_name(const CommandBody& body);

}  // namespace deformd::server
