#pragma once
// Edit commands as JSON: parsing and validation (never throws on wire data), and error replies.
//
// One command is one JSON object with an "op" and, for every op, the optional fields
// "gesture" (a string: consecutive commands with the same gesture form one history entry) and
// "id" (the request id: any JSON scalar, echoed in the reply). A control point is named by
// "point". Vectors are arrays of 3 numbers, angles radians.
//   {"op":"move","points":[{"point":3,"to":[x,y,z]},{"point":5,"by":[dx,dy,dz]}]}
//       each point has exactly one of "to" (absolute) and "by" (relative); applied in order.
//   {"op":"rotate","point":3,"axis":[x,y,z],"angle":a}
//       turns the point's frame about the axis (through the point); axis not zero.
//   {"op":"scale","point":3,"factor":f}   or   "factor":[fx,fy,fz]      factors > 0.
//   rotate and scale may name several points, "points":[3,7,9] instead of "point" (not both;
//       1 to max_points ids, each once), and a "pivot":[x,y,z]: then every point's position
//       turns (scales) about the pivot too, besides its frame.
//   {"op":"twist","from":[x,y,z],"to":[x,y,z],"angle":a, ...}
//       "angle" a = start 0, end a (the paper's theta); or "start_angle"/"end_angle" (a missing
//       one is 0; not together with "angle"). Optional:
//       "region":{"mode":"auto"} (default) or {"mode":"paper","distance":d>0} (section 3.1);
//       auto mode only: "limits":[lo,hi] (lo < hi; default [0,1]), "ramp":"linear"|"smooth",
//       "falloff":f>=0 (mesh units; default: chosen from the region's size);
//       "mask":{"vertices":[ids...]} and/or {"sphere":{"centre":[x,y,z],"radius":r>0}}.
//   {"op":"undo"}   {"op":"redo"}   {"op":"reset"}
// The version 1 form (PointField::point_or_id) also names a control point by "id": a move's
// points[k].id, and the "id" of a rotate or scale that has neither "point" nor "points" (which
// then carries no request id). "gesture": null is the same as no gesture. Control point and vertex
// ids are integers in [0, 2^32). Unknown fields are rejected (bad_argument naming the field), so a
// typo never passes silently.

#include <cstddef>
#include <string>
#include <string_view>

#include <nlohmann/json.hpp>

#include "core/commands.hpp"
#include "protocol/error.hpp"
#include "protocol/wire_json.hpp"

namespace deformd::protocol {

/// Bounds on one command; over a bound is a too_large error.
struct CommandLimits {
  std::size_t max_text_bytes = std::size_t{4} << 20;  ///< length of the JSON text
  std::size_t max_points = 65536;             ///< entries of a move's, rotate's or scale's "points"
  std::size_t max_mask_vertices = 1'000'000;  ///< entries of a twist's mask
  std::size_t max_gesture_bytes = 256;        ///< length of "gesture"
  std::size_t max_request_id_bytes = protocol::max_request_id_bytes;  ///< "id" as JSON text
};

/// Which fields name a control point (PROTOCOL.md 1.2).
enum class PointField {
  point_or_id,  ///< "point", or without it the version 1 "id": WebSocket version 1, HTTP, files
  point,        ///< "point" only, "id" is always the request id: WebSocket version 2
};

struct ParsedCommand {
  Command command;
  nlohmann::json request_id;  ///< the command's "id" (a JSON scalar), null when absent
};

/// Parses and validates one command; text goes through parse_wire_json (wire_json.hpp: size,
/// nesting, numbers beyond a double). Errors: bad_json (syntax, with nlohmann's line and
/// column; nested too deep; or not an object), unknown_op, bad_argument (message names the
/// field, e.g. "points[1].by: expected an array of 3 numbers"; every number must be finite and
/// within the float range, |x| <= 3.4e38), too_large. Never throws.
Result<ParsedCommand> parse_command(std::string_view text, const CommandLimits& limits = {},
                                    PointField form = PointField::point_or_id);
Result<ParsedCommand> parse_command(const nlohmann::json& message, const CommandLimits& limits = {},
                                    PointField form = PointField::point_or_id);
/// Text overloads, so that a string is never taken for a JSON string value.
inline Result<ParsedCommand> parse_command(const std::string& text,
                                           const CommandLimits& limits = {},
                                           PointField form = PointField::point_or_id) {
  return parse_command(std::string_view(text), limits, form);
}
inline Result<ParsedCommand> parse_command(const char* text, const CommandLimits& limits = {},
                                           PointField form = PointField::point_or_id) {
  return parse_command(std::string_view(text), limits, form);
}

/// The command as JSON that parse_command reads back to an equal Command (every double written
/// with enough digits to come back bit for bit; the twist's start and end angle, region and,
/// in auto mode, limits and ramp always written out; control points as "point", a rotate or
/// scale of one point without a pivot as "point", of several or with a pivot as "points" and
/// "pivot"; no "id"). The
/// command must be one that parse_command could have produced (e.g. a move with at least one
/// point). Throws only std::bad_alloc.
nlohmann::json command_json(const Command& command);

/// The request id of a message (its "id" when that is a JSON scalar and, in the version 1 form,
/// does not name a control point), else null: lets a reply to a command that failed validation
/// still carry the client's request id. Never throws.
nlohmann::json request_id_of(const nlohmann::json& message,
                             PointField form = PointField::point_or_id);

/// {"type":"error","id": request_id, "error": {"code": ..., "message": ...}}: an error message
/// in the version 2 shape (wire_form.hpp gives the others). Throws only std::bad_alloc.
nlohmann::json error_json(const Error& error, const nlohmann::json& request_id);

}  // namespace deformd::protocol
