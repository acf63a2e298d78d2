#pragma once
// The shapes of the server's replies and pushes (PROTOCOL.md sections 1 and 3), built in the
// version 2 form: every message has "type"; protocol/wire_form.hpp derives the version 1 and
// HTTP forms. The server fills these structs and sends what they give; no message is assembled
// in server/. Errors are error_json (messages.hpp), control points pose_json.

#include <cstdint>
#include <optional>
#include <string>
#include <string_view>
#include <vector>

#include <nlohmann/json.hpp>

#include "core/editor.hpp"
#include "protocol/error.hpp"

namespace deformd::protocol {

/// `fields` as a reply to the request with id `request_id` (null: the request had none):
/// "type":"reply" and, when there is one, "id" are added.
nlohmann::json reply_json(nlohmann::json fields, const nlohmann::json& request_id);

/// What a hello reply tells (section 1.1).
struct HelloReply {
  int version = 1;      ///< the connection's protocol version from now on
  std::string server;   ///< "deformd 0.1.0"
  std::string session;  ///< the connection's id
  std::string role;     ///< "read" or "edit"
  nlohmann::json limits = nlohmann::json::object();  ///< name -> the server's limit
};
/// {"type":"reply","op":"hello","version","versions","server","session","role","limits"};
/// version 1 adds "deprecated" (until version_1_accepted_until).
nlohmann::json hello_reply_json(const HelloReply& hello, const nlohmann::json& request_id);

/// {"type":"reply","op":"list","meshes":[summary...]}.
nlohmann::json list_reply_json(nlohmann::json meshes, const nlohmann::json& request_id);

/// {"type":"reply","op":"open","ok":true,"mesh","state"}.
nlohmann::json open_reply_json(std::string_view mesh, std::string_view state,
                               const nlohmann::json& request_id);

/// {"type":"reply","op":"close","ok":true,"mesh"}: `mesh` the id closed, or null for none.
nlohmann::json close_reply_json(const nlohmann::json& mesh, const nlohmann::json& request_id);

/// One session of a "presence" push: its id, the name its hello gave (none: null) and its role
/// ("read" or "edit").
struct PresenceSession {
  std::string session;
  std::optional<std::string> name;
  std::string role;
};
/// The "presence" push of section 1.3: {"type":"presence","mesh","sessions":[{"session","name",
/// "role"}...]}, every session that has `mesh` open (the receiver included), in the order given.
nlohmann::json presence_json(std::string_view mesh, const std::vector<PresenceSession>& sessions);

/// A history entry (section 1.2, History entries): {"revision","op","commands","by"}, each
/// null when unknown (`by`: the author; null for an entry replayed from the log).
nlohmann::json history_entry_json(const HistoryEntryInfo& entry);

/// The reply to an edit command (section 1.2): {"type":"reply","ok":true,"op","mesh",
/// "revision","changed","points"}; `points` the poses the command changed (pose_json each);
/// an undo adds "undone" and a redo "redone": the entry it moved (history_entry_json).
nlohmann::json edit_reply_json(std::string_view op, std::string_view mesh, std::uint64_t revision,
                               std::size_t changed, nlohmann::json points,
                               const nlohmann::json& request_id,
                               const std::optional<HistoryEntryInfo>& undone = std::nullopt,
                               const std::optional<HistoryEntryInfo>& redone = std::nullopt);

/// GET /api/meshes/{id}/entries (section 3): {"mesh","revision","undo":[...],"redo":[...]},
/// undo oldest first, redo the next redo first (history_entry_json each).
nlohmann::json history_entries_json(std::string_view mesh, std::uint64_t revision,
                                    const std::vector<HistoryEntryInfo>& undo,
                                    const std::vector<HistoryEntryInfo>& redo);

/// A "state" push: every control point's pose at `revision`, before a full positions frame.
nlohmann::json state_message_json(std::string_view mesh, std::uint64_t revision,
                                  nlohmann::json points);

/// What an "update" push tells: the batch of commands that took `mesh` from base_revision to
/// revision.
struct UpdateMessage {
  std::string mesh;
  std::uint64_t revision = 0;
  std::uint64_t base_revision = 0;
  nlohmann::json by;                                  ///< the session of the last command
  nlohmann::json commands = nlohmann::json::array();  ///< command_json of each
  std::size_t changed = 0;                            ///< vertices changed
  nlohmann::json points = nlohmann::json::array();    ///< pose_json of each changed point
  /// history_entry_json of the entries the batch's undo (redo) commands moved, in order of
  /// application; each field only written when not empty.
  nlohmann::json undone = nlohmann::json::array();
  nlohmann::json redone = nlohmann::json::array();
};
nlohmann::json update_json(const UpdateMessage& update);

/// A mesh as GET /api/meshes and the "list" reply give it (section 3).
struct MeshSummary {
  std::string id;
  std::string state;    ///< precomputing, ready, failed
  double progress = 1;  ///< 0..1 while precomputing, else 1
  std::size_t vertices = 0, faces = 0, control_points = 0;
  std::uint64_t revision = 0;
  std::size_t clients = 0;
  std::string source;  ///< demo, file, upload
  bool stored = false;
  /// While precomputing: the stage, its fraction done and, while queued, the queue position
  /// (1 is next; none in the instant a lane thread has taken the job).
  std::optional<std::string> stage;
  double stage_progress = 0;
  std::optional<std::size_t> queue_position;
  std::optional<std::uint64_t> recovered_at_revision;
  std::optional<Error> error;  ///< a failed mesh's reason
};
nlohmann::json mesh_summary_json(const MeshSummary& mesh);

/// The "mesh_state" push of section 1.3 for `mesh`: state, progress and, as in the summary,
/// stage, stage_progress, queue_position, error.
nlohmann::json mesh_state_json(const MeshSummary& mesh);

/// The "mesh_state" push telling that `mesh` was deleted.
nlohmann::json mesh_deleted_json(std::string_view mesh);

}  // namespace deformd::protocol
