#include "protocol/server_messages.hpp"

#include "protocol/messages.hpp"

namespace deformd::protocol {

using nlohmann::json;

json reply_json(json fields, const json& request_id) {
  fields["type"] = "reply";
  if (!request_id.is_null()) fields["id"] = request_id;
  return fields;
}

json hello_reply_json(const HelloReply& hello, const json& request_id) {
  json reply = reply_json({{"op", "hello"},
                           {"version", hello.version},
                           {"versions", {oldest_protocol_version, newest_protocol_version}},
                           {"server", hello.server},
                           {"session", hello.session},
                           {"role", hello.role},
                           {"limits", hello.limits}},
                          request_id);
  if (hello.version == 1) {
    reply["deprecated"] = "protocol version 1 is accepted until " +
                          std::string(version_1_accepted_until) +
                          "; send {\"op\":\"hello\",\"version\":2}";
  }
  return reply;
}

json list_reply_json(json meshes, const json& request_id) {
  return reply_json({{"op", "list"}, {"meshes", std::move(meshes)}}, request_id);
}

json open_reply_json(std::string_view mesh, std::string_view state, const json& request_id) {
  return reply_json({{"op", "open"}, {"ok", true}, {"mesh", mesh}, {"state", state}}, request_id);
}

json close_reply_json(const json& mesh, const json& request_id) {
  return reply_json({{"op", "close"}, {"ok", true}, {"mesh", mesh}}, request_id);
}

json presence_json(std::string_view mesh, const std::vector<PresenceSession>& sessions) {
  json list = json::array();
  for (const PresenceSession& s : sessions) {
    list.push_back({{"session", s.session},
                    {"name", s.name ? json(*s.name) : json(nullptr)},
                    {"role", s.role}});
  }
  return {{"type", "presence"}, {"mesh", mesh}, {"sessions", std::move(list)}};
}

json history_entry_json(const HistoryEntryInfo& entry) {
  return {{"revision", entry.revision ? json(*entry.revision) : json(nullptr)},
          {"op", entry.op.empty() ? json(nullptr) : json(entry.op)},
          {"commands", entry.commands == 0 ? json(nullptr) : json(entry.commands)},
          {"by", entry.author ? json(*entry.author) : json(nullptr)}};
}

json edit_reply_json(std::string_view op, std::string_view mesh, std::uint64_t revision,
                     std::size_t changed, json points, const json& request_id,
                     const std::optional<HistoryEntryInfo>& undone,
                     const std::optional<HistoryEntryInfo>& redone) {
  json reply = reply_json({{"ok", true},
                           {"op", op},
                           {"mesh", mesh},
                           {"revision", revision},
                           {"changed", changed},
                           {"points", std::move(points)}},
                          request_id);
  if (undone) reply["undone"] = history_entry_json(*undone);
  if (redone) reply["redone"] = history_entry_json(*redone);
  return reply;
}

json history_entries_json(std::string_view mesh, std::uint64_t revision,
                          const std::vector<HistoryEntryInfo>& undo,
                          const std::vector<HistoryEntryInfo>& redo) {
  json u = json::array(), r = json::array();
  for (const HistoryEntryInfo& entry : undo) u.push_back(history_entry_json(entry));
  for (const HistoryEntryInfo& entry : redo) r.push_back(history_entry_json(entry));
  return {{"mesh", mesh}, {"revision", revision}, {"undo", std::move(u)}, {"redo", std::move(r)}};
}

json state_message_json(std::string_view mesh, std::uint64_t revision, json points) {
  return {{"type", "state"}, {"mesh", mesh}, {"revision", revision}, {"points", std::move(points)}};
}

json update_json(const UpdateMessage& u) {
  json j{{"type", "update"},
         {"mesh", u.mesh},
         {"revision", u.revision},
         {"base_revision", u.base_revision},
         {"by", u.by},
         {"commands", u.commands},
         {"changed", u.changed},
         {"points", u.points}};
  if (u.undone.is_array() && !u.undone.empty()) j["undone"] = u.undone;
  if (u.redone.is_array() && !u.redone.empty()) j["redone"] = u.redone;
  return j;
}

namespace {

/// The fields a summary and a mesh_state push share beyond state and progress.
void add_progress_fields(const MeshSummary& m, json& out) {
  if (m.stage) {
    out["stage"] = *m.stage;
    out["stage_progress"] = m.stage_progress;
    if (m.queue_position) out["queue_position"] = *m.queue_position;
  }
  if (m.error) out["error"] = {{"code", m.error->code}, {"message", m.error->message}};
}

}  // namespace

json mesh_summary_json(const MeshSummary& m) {
  json j{{"id", m.id},
         {"state", m.state},
         {"progress", m.progress},
         {"vertices", m.vertices},
         {"faces", m.faces},
         {"control_points", m.control_points},
         {"revision", m.revision},
         {"clients", m.clients},
         {"source", m.source},
         {"stored", m.stored}};
  add_progress_fields(m, j);
  if (m.recovered_at_revision) j["recovered_at_revision"] = *m.recovered_at_revision;
  return j;
}

json mesh_state_json(const MeshSummary& m) {
  json j{{"type", "mesh_state"}, {"mesh", m.id}, {"state", m.state}, {"progress", m.progress}};
  add_progress_fields(m, j);
  return j;
}

json mesh_deleted_json(std::string_view mesh) {
  return {{"type", "mesh_state"}, {"mesh", mesh}, {"state", "deleted"}};
}

}  // namespace deformd::protocol
