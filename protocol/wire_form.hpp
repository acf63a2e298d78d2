#pragma once
// The shapes of the server's JSON messages in each protocol version (PROTOCOL.md, "Versions").
//
// The server builds every message once, in the version 2 shape: a "type" on every message
// ("reply", "error", "metadata", "update", "state", "mesh_state",
// "presence"), "op" only on replies (the
// request's op), control points named by "point" (in "points" and "control_points"), and an
// update's "commands" as the array of the commands it applied. wire_message derives the other
// shapes from it, so each rule has one home:
//   v1:   no "type"; a push has "op" = its type; "point" becomes "id"; an update's "commands" is
//         their count and "command" the op of the last one (PROTOCOL.md version 1, unchanged).
//   http: the version 2 shape with each control point's "id" beside its "point" (the HTTP API
//         is not versioned: it only gains fields).

#include <string_view>

#include <nlohmann/json.hpp>

namespace deformd::protocol {

enum class WireForm { v1, v2, http };

/// The form of WebSocket protocol version `version` (1 or 2; anything else is v1).
WireForm wire_form_of(int version);

/// `message` (an object in the version 2 shape) in `form`. Fields it does not know are kept.
/// Throws only std::bad_alloc.
nlohmann::json wire_message(nlohmann::json message, WireForm form);

/// The same for an HTTP body that is not a message (GET /api/meshes/{id}): its
/// "control_points" and "points" get their version 1 "id" beside "point".
nlohmann::json http_body(nlohmann::json body);

}  // namespace deformd::protocol
