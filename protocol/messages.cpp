#include "protocol/messages.hpp"

#include <cstdio>

#include <charconv>
#include <cmath>

#include "protocol/frames.hpp"

namespace deformd::protocol {
namespace {

using nlohmann::json;

Error bad_argument(std::string message) {
  return make_error("bad_argument", std::move(message));
}

json vec3(const float* v) {
  return json::array({v[0], v[1], v[2]});
}
json vec3(const Vec3d& v) {
  return json::array({v[0], v[1], v[2]});
}

}  // namespace

bool is_session_op(std::string_view op) {
  return op == "hello" || op == "list" || op == "open" || op == "close" || op == "ack";
}

Result<SessionRequest> parse_session_request(const json& message) {
  SessionRequest request;
  if (const auto it = message.find("id"); it != message.end()) {
    auto request_id = read_request_id(*it);
    if (!request_id.ok()) return request_id.error();
    request.request_id = std::move(request_id).value();
  }
  const std::string op = message.at("op").get<std::string>();
  if (op == "hello") {
    if (auto error =
            check_fields(message, "", {"op", "id", "version", "name", "presence", "compact"}))
      return *error;
    std::optional<std::string> name;
    if (const auto n = message.find("name"); n != message.end()) {
      if (!n->is_string()) return bad_argument("name: expected a string");
      const std::string& text = n->get_ref<const std::string&>();
      if (text.empty() || text.size() > max_session_name_bytes) {
        return bad_argument("name: expected 1 to " + std::to_string(max_session_name_bytes) +
                            " bytes");
      }
      // JSON text is UTF-8 (the parser refuses anything else): C0, DEL and C1 controls only.
      for (std::size_t i = 0; i < text.size(); ++i) {
        const auto c = static_cast<unsigned char>(text[i]);
        const bool c1 =
            c == 0xC2 && i + 1 < text.size() && static_cast<unsigned char>(text[i + 1]) <= 0x9F;
        if (c < 0x20 || c == 0x7F || c1) {
          return bad_argument("name: control characters are not allowed");
        }
      }
      name = text;
    }
    std::optional<bool> presence;
    if (const auto p = message.find("presence"); p != message.end()) {
      if (!p->is_boolean()) return bad_argument("presence: expected true or false");
      presence = p->get<bool>();
    }
    std::optional<bool> compact;
    if (const auto c = message.find("compact"); c != message.end()) {
      if (!c->is_boolean()) return bad_argument("compact: expected true or false");
      compact = c->get<bool>();
    }
    const auto it = message.find("version");
    if (it != message.end()) {
      if (!it->is_number_integer()) return bad_argument("version: expected an integer");
      const bool unsigned_value = it->is_number_unsigned();
      const std::int64_t version =
          unsigned_value && it->get<std::uint64_t>() > 1000 ? -1 : it->get<std::int64_t>();
      if (version < oldest_protocol_version || version > newest_protocol_version) {
        return make_error(session_error_code::unsupported_version,
                          "version " + it->dump() + " not supported (this server speaks " +
                              std::to_string(oldest_protocol_version) + " to " +
                              std::to_string(newest_protocol_version) + ")");
      }
      request.body = HelloRequest{static_cast<int>(version), std::move(name), presence, compact};
    } else {
      request.body = HelloRequest{std::nullopt, std::move(name), presence, compact};
    }
  } else if (op == "list") {
    if (auto error = check_fields(message, "", {"op", "id"})) return *error;
    request.body = ListRequest{};
  } else if (op == "open") {
    if (auto error = check_fields(message, "", {"op", "id", "mesh"})) return *error;
    OpenRequest open;
    if (const auto it = message.find("mesh"); it != message.end()) {
      if (!it->is_string() || !is_valid_mesh_id(it->get_ref<const std::string&>())) {
        return bad_argument("mesh: expected a mesh id (1-64 of A-Z a-z 0-9 . _ -)");
      }
      open.mesh = it->get<std::string>();
    }
    request.body = std::move(open);
  } else if (op == "ack") {
    // No id: an ack is never answered (but when it is refused).
    if (auto error = check_fields(message, "", {"op", "mesh", "revision"})) return *error;
    const auto mesh = message.find("mesh");
    if (mesh == message.end() || !mesh->is_string() ||
        !is_valid_mesh_id(mesh->get_ref<const std::string&>())) {
      return bad_argument("mesh: expected a mesh id (1-64 of A-Z a-z 0-9 . _ -)");
    }
    const auto revision = message.find("revision");
    // A json built in code holds small non-negative integers as signed ones.
    if (revision == message.end() || !revision->is_number_integer() ||
        (!revision->is_number_unsigned() && revision->get<std::int64_t>() < 0)) {
      return bad_argument("revision: expected an unsigned integer");
    }
    request.body.emplace<AckRequest>(
        AckRequest{mesh->get<std::string>(), revision->get<std::uint64_t>()});
  } else {
    if (auto error = check_fields(message, "", {"op", "id"})) return *error;
    request.body = CloseRequest{};
  }
  return request;
}

json pose_json(std::uint32_t point, const PointPose& pose) {
  json frame = json::array();
  for (float v : pose.frame) frame.push_back(v);
  return json{
      {"point", point}, {"position", vec3(pose.position.data())}, {"frame", std::move(frame)}};
}

json mesh_metadata_json(const Mesh& rest_mesh, const ControlPoints& points,
                        const std::vector<PointPose>& poses, const PrecomputeTimings& timings,
                        double load_ms, std::uint64_t revision) {
  const Box3 box = bounding_box(rest_mesh);
  json list = json::array();
  for (std::uint32_t j = 0; j < points.size(); ++j) {
    json entry = pose_json(j, poses[j]);
    entry["kind"] = control_point_kind_name(points.kinds[j]);
    entry["rest_position"] = vec3(points.positions.data() + 3 * std::size_t{j});
    entry["radius"] = points.radii[j];
    list.push_back(std::move(entry));
  }
  return json{{"revision", revision},
              {"vertices", rest_mesh.vertex_count()},
              {"faces", rest_mesh.face_count()},
              {"bbox", {{"min", vec3(box.min)}, {"max", vec3(box.max)}}},
              {"control_point_counts",
               {{"inner", points.count(ControlPointKind::inner)},
                {"outer", points.count(ControlPointKind::outer)},
                {"master", points.count(ControlPointKind::master)}}},
              {"control_points", std::move(list)},
              {"timings_ms",
               {{"load", load_ms},
                {"voronoi", timings.voronoi_ms},
                {"inside", timings.inside_ms},
                {"prune", timings.prune_ms},
                {"weights", timings.weights_ms},
                {"total", load_ms + timings.total_ms()}}}};
}

Result<ModelOptions> parse_model_query(
    const std::vector<std::pair<std::string, std::string>>& parameters,
    const std::vector<std::string_view>& ignored) {
  ModelOptions options;
  for (const auto& [name, value] : parameters) {
    bool skip = false;
    for (std::string_view i : ignored) skip = skip || name == i;
    if (skip) continue;
    if (auto problem = set_model_option(options, name, value)) {
      return bad_argument("query parameter " + *problem);
    }
  }
  if (auto problem = check_model_options(options)) {
    return bad_argument("query parameters " + *problem);
  }
  return options;
}

}  // namespace deformd::protocol
