#pragma once
// Session messages of the WebSocket protocol (PROTOCOL.md section 1): hello, list, open, close
// requests, and the JSON the server sends (metadata, poses, mesh state). Edit commands are in
// command_json.hpp.

#include <cstdint>
#include <optional>
#include <string>
#include <string_view>
#include <utility>
#include <variant>
#include <vector>

#include <nlohmann/json.hpp>

#include "core/control_points.hpp"
#include "core/deform.hpp"
#include "core/mesh.hpp"
#include "core/model.hpp"
#include "protocol/error.hpp"
#include "protocol/model_options.hpp"
#include "protocol/wire_json.hpp"

namespace deformd::protocol {

/// The JSON protocol versions a connection may speak (PROTOCOL.md, "Versions"): version 1 until
/// its `hello` asks for 2. The binary frames have their own layout version (frames.hpp).
inline constexpr int oldest_protocol_version = 1;
inline constexpr int newest_protocol_version = 2;
/// The day until which version 1 stays accepted (said in version 1's hello reply).
inline constexpr std::string_view version_1_accepted_until = "2027-12-31";

/// Codes of PROTOCOL.md 1.4 that only the server uses (command_json.hpp's error_code has the
/// others).
namespace session_error_code {
inline constexpr std::string_view unsupported_version = "unsupported_version";
inline constexpr std::string_view binary_not_expected = "binary_not_expected";
inline constexpr std::string_view no_mesh_open = "no_mesh_open";
inline constexpr std::string_view mesh_mismatch = "mesh_mismatch";
inline constexpr std::string_view not_ready = "not_ready";
inline constexpr std::string_view mesh_exists = "mesh_exists";
inline constexpr std::string_view bad_mesh = "bad_mesh";
inline constexpr std::string_view bad_format = "bad_format";
inline constexpr std::string_view too_many_meshes = "too_many_meshes";
inline constexpr std::string_view too_many_connections = "too_many_connections";
inline constexpr std::string_view not_found = "not_found";
inline constexpr std::string_view method_not_allowed = "method_not_allowed";
inline constexpr std::string_view bad_request = "bad_request";
}  // namespace session_error_code

/// The longest `name` a hello may carry, in bytes.
inline constexpr std::size_t max_session_name_bytes = 64;

struct HelloRequest {
  std::optional<int> version;  ///< absent: the connection keeps the version it speaks
  /// Shown to the other sessions of a mesh (presence): 1 to max_session_name_bytes bytes of
  /// UTF-8 without control characters (U+0000-001F, U+007F-009F); absent: keeps the name it has.
  std::optional<std::string> name;
  /// true: the connection is sent a "presence" push whenever the sessions that have its open
  /// mesh open change (section 1.3); false: no more; absent: keeps what it had (off at first).
  std::optional<bool> presence;
  /// true: gestures that move many vertices are streamed to the connection as COMPACT frames
  /// (PROTOCOL.md 1.2), then settled exactly; false: exact frames only; absent: keeps what it
  /// had (off at first).
  std::optional<bool> compact;
};
struct ListRequest {};
struct OpenRequest {
  std::string mesh;  ///< empty (no mesh id is): the mesh named in the connection's URL
};
struct CloseRequest {};
/// `{"op":"ack","mesh":ID,"revision":R}`: the client has applied the frames of `mesh` up to
/// `revision` (PROTOCOL.md 1.2, flow control). Never answered.
struct AckRequest {
  std::string mesh;
  std::uint64_t revision = 0;
};

using SessionRequestBody =
    std::variant<HelloRequest, ListRequest, OpenRequest, CloseRequest, AckRequest>;

struct SessionRequest {
  SessionRequestBody body;
  nlohmann::json request_id;  ///< null when absent
};

/// True when `op` is hello, list, open, close or ack.
bool is_session_op(std::string_view op);

/// Parses a session request (pre-condition: message is an object whose "op" is a session op).
/// Errors: bad_argument (unknown field, wrong type, bad mesh id, id not a scalar or over 128
/// bytes, an ack without a mesh or with a revision that is not an unsigned integer),
/// unsupported_version. Never throws.
Result<SessionRequest> parse_session_request(const nlohmann::json& message);

/// {"point":..,"position":[x,y,z],"frame":[9 numbers]} (the version 2 shape; wire_form.hpp).
nlohmann::json pose_json(std::uint32_t point, const PointPose& pose);

/// Everything about a ready mesh that a client needs before the binary frames: METADATA of
/// PROTOCOL.md 1.1 without "type" and "mesh" (the caller adds them), its control points named
/// by "point" (version 2). poses: one per control point.
nlohmann::json mesh_metadata_json(const Mesh& rest_mesh, const ControlPoints& points,
                                  const std::vector<PointPose>& poses,
                                  const PrecomputeTimings& timings, double load_ms,
                                  std::uint64_t revision);

/// Model options from upload query parameters (PROTOCOL.md section 3), by set_model_option.
/// Parameters named in `ignored` (e.g. "format") are skipped. Errors: bad_argument naming the
/// parameter (also for inner = outer = 0).
Result<ModelOptions> parse_model_query(
    const std::vector<std::pair<std::string, std::string>>& parameters,
    const std::vector<std::string_view>& ignored = {});

}  // namespace deformd::protocol
