#include "protocol/command_json.hpp"

#include <algorithm>
#include <cmath>
#include <cstdint>
#include <exception>
#include <initializer_list>
#include <limits>
#include <optional>
#include <type_traits>
#include <utility>
#include <vector>

#include "protocol/wire_json.hpp"

namespace deformd::protocol {
namespace {

using nlohmann::json;

/// nullopt when a step succeeded, else the error that ends the parse.
using Status = std::optional<Error>;

Status bad_argument(const std::string& path, std::string_view what) {
  return make_error(error_code::bad_argument, path + ": " + std::string(what));
}

std::string join(const std::string& path, std::string_view key) {
  return path.empty() ? std::string(key) : path + "." + std::string(key);
}

std::string indexed(const std::string& path, std::size_t index) {
  return path + "[" + std::to_string(index) + "]";
}

const json* find(const json& object, std::string_view key) {
  const auto it = object.find(std::string(key));
  return it == object.end() ? nullptr : &*it;
}

Status expect_object(const json& value, const std::string& path) {
  if (!value.is_object()) return bad_argument(path, "expected an object");
  return std::nullopt;
}

/// Every number of a command lies within the range of a float (positions are float32).
bool in_float_range(double value) {
  return std::isfinite(value) && std::abs(value) <= std::numeric_limits<float>::max();
}

Status read_number(const json& value, const std::string& path, double& out) {
  if (!value.is_number()) return bad_argument(path, "expected a number");
  out = value.get<double>();
  if (!in_float_range(out)) {
    return bad_argument(path, "expected a finite number within the float range (|x| <= 3.4e38)");
  }
  return std::nullopt;
}

Status read_positive(const json& value, const std::string& path, double& out) {
  if (auto error = read_number(value, path, out)) return error;
  if (!(out > 0)) return bad_argument(path, "expected a number > 0");
  return std::nullopt;
}

Status read_vec3(const json& value, const std::string& path, Vec3d& out) {
  if (!value.is_array() || value.size() != 3) {
    return bad_argument(path, "expected an array of 3 numbers");
  }
  for (std::size_t k = 0; k < 3; ++k) {
    if (!value[k].is_number()) return bad_argument(path, "expected an array of 3 numbers");
    out[k] = value[k].get<double>();
    if (!in_float_range(out[k])) {
      return bad_argument(path, "expected finite numbers within the float range (|x| <= 3.4e38)");
    }
  }
  return std::nullopt;
}

Status read_id(const json& value, const std::string& path, std::uint32_t& out) {
  if (!value.is_number_integer()) return bad_argument(path, "expected an integer id");
  // A json built in code holds small non-negative ids as signed integers.
  if (!value.is_number_unsigned() && value.get<std::int64_t>() < 0) {
    return bad_argument(path, "expected an id >= 0");
  }
  const auto id = value.get<std::uint64_t>();
  if (id > std::numeric_limits<std::uint32_t>::max()) {
    return bad_argument(path, "id out of range (at most 4294967295)");
  }
  out = static_cast<std::uint32_t>(id);
  return std::nullopt;
}

/// The required field `key` of `object`, or an error naming it.
Status require(const json& object, const std::string& path, std::string_view key,
               const json*& out) {
  out = find(object, key);
  if (out == nullptr) return bad_argument(join(path, key), "missing");
  return std::nullopt;
}

bool is_scalar(const json& value) {
  return value.is_null() || value.is_boolean() || value.is_number() || value.is_string();
}

/// The control point named by `object` (a command or a move's point): its "point", or with
/// PointField::point_or_id and no "point", its "id" (the version 1 form).
Status read_point(const json& object, const std::string& path, PointField form,
                  std::uint32_t& out) {
  const json* point = find(object, "point");
  if (point != nullptr) return read_id(*point, join(path, "point"), out);
  const json* id = form == PointField::point_or_id ? find(object, "id") : nullptr;
  if (id == nullptr) return bad_argument(join(path, "point"), "missing");
  return read_id(*id, join(path, "id"), out);
}

Status read_move(const json& message, const CommandLimits& limits, PointField form,
                 MoveCommand& move) {
  if (auto error = check_fields(message, "", {"op", "gesture", "id", "points"})) return error;
  const json* points = nullptr;
  if (auto error = require(message, "", "points", points)) return error;
  if (!points->is_array()) return bad_argument("points", "expected an array");
  if (points->empty()) return bad_argument("points", "expected at least one point");
  if (points->size() > limits.max_points) {
    return make_error(error_code::too_large,
                      "points: more than " + std::to_string(limits.max_points) + " points");
  }
  move.points.resize(points->size());
  for (std::size_t i = 0; i < points->size(); ++i) {
    const json& point = (*points)[i];
    const std::string path = indexed("points", i);
    if (auto error = expect_object(point, path)) return error;
    if (form == PointField::point) {
      if (auto error = check_fields(point, path, {"point", "to", "by"})) return error;
    } else {
      if (auto error = check_fields(point, path, {"point", "id", "to", "by"})) return error;
      if (find(point, "point") != nullptr && find(point, "id") != nullptr) {
        return bad_argument(path, "expected one of \"point\" and \"id\", not both");
      }
    }
    if (auto error = read_point(point, path, form, move.points[i].id)) return error;
    const json* to = find(point, "to");
    const json* by = find(point, "by");
    if ((to == nullptr) == (by == nullptr)) {
      return bad_argument(path, "expected exactly one of \"to\" and \"by\"");
    }
    move.points[i].relative = by != nullptr;
    if (auto error = read_vec3(by != nullptr ? *by : *to, join(path, by != nullptr ? "by" : "to"),
                               move.points[i].value)) {
      return error;
    }
  }
  return std::nullopt;
}

/// The control points of a rotate or scale: "points", an array of 1 to limits.max_points ids,
/// each once; or one named as read_point names it (not both "point" and "points").
Status read_points(const json& message, const CommandLimits& limits, PointField form,
                   std::vector<std::uint32_t>& out) {
  const json* points = find(message, "points");
  if (points == nullptr) {
    out.resize(1);
    return read_point(message, "", form, out[0]);
  }
  if (find(message, "point") != nullptr) {
    return bad_argument("points", "not together with \"point\"");
  }
  if (!points->is_array()) return bad_argument("points", "expected an array of control point ids");
  if (points->empty()) return bad_argument("points", "expected at least one id");
  if (points->size() > limits.max_points) {
    return make_error(error_code::too_large,
                      "points: more than " + std::to_string(limits.max_points) + " points");
  }
  out.resize(points->size());
  for (std::size_t i = 0; i < points->size(); ++i) {
    if (auto error = read_id((*points)[i], indexed("points", i), out[i])) return error;
  }
  // Each once: the first entry (in order) that repeats an earlier one is named.
  std::vector<std::pair<std::uint32_t, std::size_t>> sorted(out.size());
  for (std::size_t i = 0; i < out.size(); ++i) sorted[i] = {out[i], i};
  std::sort(sorted.begin(), sorted.end());
  std::optional<std::size_t> repeat;
  for (std::size_t k = 1; k < sorted.size(); ++k) {
    if (sorted[k].first == sorted[k - 1].first && (!repeat || sorted[k].second < *repeat)) {
      repeat = sorted[k].second;
    }
  }
  if (repeat) {
    return bad_argument(
        indexed("points", *repeat),
        "control point " + std::to_string(out[*repeat]) + " named twice (each point once)");
  }
  return std::nullopt;
}

/// The optional "pivot" of a rotate or scale.
Status read_pivot(const json& message, std::optional<Vec3d>& pivot) {
  const json* value = find(message, "pivot");
  if (value == nullptr) return std::nullopt;
  Vec3d centre{0, 0, 0};
  if (auto error = read_vec3(*value, "pivot", centre)) return error;
  pivot = centre;
  return std::nullopt;
}

Status read_rotate(const json& message, const CommandLimits& limits, PointField form,
                   RotateCommand& rotate) {
  if (auto error = check_fields(
          message, "", {"op", "gesture", "id", "point", "points", "pivot", "axis", "angle"})) {
    return error;
  }
  const json *axis = nullptr, *angle = nullptr;
  if (auto error = read_points(message, limits, form, rotate.points)) return error;
  if (auto error = require(message, "", "axis", axis)) return error;
  if (auto error = read_vec3(*axis, "axis", rotate.axis)) return error;
  if (rotate.axis[0] == 0 && rotate.axis[1] == 0 && rotate.axis[2] == 0) {
    return bad_argument("axis", "must not be zero");
  }
  if (auto error = require(message, "", "angle", angle)) return error;
  if (auto error = read_number(*angle, "angle", rotate.angle)) return error;
  return read_pivot(message, rotate.pivot);
}

Status read_scale(const json& message, const CommandLimits& limits, PointField form,
                  ScaleCommand& scale) {
  if (auto error = check_fields(message, "",
                                {"op", "gesture", "id", "point", "points", "pivot", "factor"})) {
    return error;
  }
  const json* factor = nullptr;
  if (auto error = read_points(message, limits, form, scale.points)) return error;
  if (auto error = require(message, "", "factor", factor)) return error;
  if (factor->is_number()) {
    double uniform = 1;
    if (auto error = read_positive(*factor, "factor", uniform)) return error;
    scale.factors = {uniform, uniform, uniform};
  } else {
    if (!factor->is_array()) return bad_argument("factor", "expected a number or 3 numbers");
    if (auto error = read_vec3(*factor, "factor", scale.factors)) return error;
    for (const double f : scale.factors) {
      if (!(f > 0)) return bad_argument("factor", "expected numbers > 0");
    }
  }
  return read_pivot(message, scale.pivot);
}

Status read_mask(const json& mask, const CommandLimits& limits, TwistOptions& options) {
  if (auto error = expect_object(mask, "mask")) return error;
  if (auto error = check_fields(mask, "mask", {"vertices", "sphere"})) return error;
  const json* vertices = find(mask, "vertices");
  const json* sphere = find(mask, "sphere");
  if (vertices == nullptr && sphere == nullptr) {
    return bad_argument("mask", "expected \"vertices\" or \"sphere\"");
  }
  if (vertices != nullptr) {
    if (!vertices->is_array()) return bad_argument("mask.vertices", "expected an array of ids");
    if (vertices->empty()) return bad_argument("mask.vertices", "expected at least one id");
    if (vertices->size() > limits.max_mask_vertices) {
      return make_error(
          error_code::too_large,
          "mask.vertices: more than " + std::to_string(limits.max_mask_vertices) + " ids");
    }
    options.region.mask_vertices.resize(vertices->size());
    for (std::size_t i = 0; i < vertices->size(); ++i) {
      if (auto error = read_id((*vertices)[i], indexed("mask.vertices", i),
                               options.region.mask_vertices[i])) {
        return error;
      }
    }
  }
  if (sphere != nullptr) {
    if (auto error = expect_object(*sphere, "mask.sphere")) return error;
    if (auto error = check_fields(*sphere, "mask.sphere", {"centre", "radius"})) return error;
    const json *centre = nullptr, *radius = nullptr;
    TwistSphereMask value;
    if (auto error = require(*sphere, "mask.sphere", "centre", centre)) return error;
    if (auto error = read_vec3(*centre, "mask.sphere.centre", value.centre)) return error;
    if (auto error = require(*sphere, "mask.sphere", "radius", radius)) return error;
    if (auto error = read_positive(*radius, "mask.sphere.radius", value.radius)) return error;
    options.region.mask_sphere = value;
  }
  return std::nullopt;
}

Status read_region(const json& region, TwistOptions& options) {
  if (auto error = expect_object(region, "region")) return error;
  if (auto error = check_fields(region, "region", {"mode", "distance"})) return error;
  const json* mode = nullptr;
  if (auto error = require(region, "region", "mode", mode)) return error;
  const json* distance = find(region, "distance");
  if (mode->is_string() && mode->get_ref<const std::string&>() == "auto") {
    options.region.mode = TwistRegionMode::automatic;
    if (distance != nullptr) return bad_argument("region.distance", "only in paper mode");
    return std::nullopt;
  }
  if (mode->is_string() && mode->get_ref<const std::string&>() == "paper") {
    options.region.mode = TwistRegionMode::paper;
    if (distance == nullptr) return bad_argument("region.distance", "missing (paper mode)");
    return read_positive(*distance, "region.distance", options.region.paper_distance);
  }
  return bad_argument("region.mode", "expected \"auto\" or \"paper\"");
}

Status read_twist(const json& message, const CommandLimits& limits, TwistCommand& twist) {
  if (auto error = check_fields(message, "",
                                {"op", "gesture", "id", "from", "to", "angle", "start_angle",
                                 "end_angle", "limits", "ramp", "falloff", "mask", "region"})) {
    return error;
  }
  const json *from = nullptr, *to = nullptr;
  if (auto error = require(message, "", "from", from)) return error;
  if (auto error = read_vec3(*from, "from", twist.axis.from)) return error;
  if (auto error = require(message, "", "to", to)) return error;
  if (auto error = read_vec3(*to, "to", twist.axis.to)) return error;
  if (twist.axis.from == twist.axis.to) return bad_argument("to", "must differ from \"from\"");

  TwistOptions& options = twist.options;
  const json* angle = find(message, "angle");
  const json* start_angle = find(message, "start_angle");
  const json* end_angle = find(message, "end_angle");
  if (angle != nullptr) {
    if (start_angle != nullptr || end_angle != nullptr) {
      return bad_argument("angle", "not together with \"start_angle\" or \"end_angle\"");
    }
    if (auto error = read_number(*angle, "angle", options.end_angle)) return error;
  } else if (start_angle == nullptr && end_angle == nullptr) {
    return bad_argument("angle", "missing (or \"start_angle\" / \"end_angle\")");
  }
  if (start_angle != nullptr) {
    if (auto error = read_number(*start_angle, "start_angle", options.start_angle)) return error;
  }
  if (end_angle != nullptr) {
    if (auto error = read_number(*end_angle, "end_angle", options.end_angle)) return error;
  }

  if (const json* region = find(message, "region")) {
    if (auto error = read_region(*region, options)) return error;
  }
  const bool paper = options.region.mode == TwistRegionMode::paper;
  if (const json* range = find(message, "limits")) {
    if (paper) return bad_argument("limits", "only in auto region mode");
    if (!range->is_array() || range->size() != 2) {
      return bad_argument("limits", "expected an array of 2 numbers");
    }
    if (auto error = read_number((*range)[0], "limits[0]", options.region.lower_limit))
      return error;
    if (auto error = read_number((*range)[1], "limits[1]", options.region.upper_limit))
      return error;
    if (!(options.region.lower_limit < options.region.upper_limit)) {
      return bad_argument("limits", "expected lo < hi");
    }
  }
  if (const json* ramp = find(message, "ramp")) {
    if (paper) return bad_argument("ramp", "only in auto region mode");
    const bool linear = ramp->is_string() && ramp->get_ref<const std::string&>() == "linear";
    const bool smooth = ramp->is_string() && ramp->get_ref<const std::string&>() == "smooth";
    if (!linear && !smooth) return bad_argument("ramp", "expected \"linear\" or \"smooth\"");
    options.region.smooth_ramp = smooth;
  }
  if (const json* falloff = find(message, "falloff")) {
    if (paper) return bad_argument("falloff", "only in auto region mode");
    if (auto error = read_number(*falloff, "falloff", options.region.falloff)) return error;
    if (options.region.falloff < 0) return bad_argument("falloff", "expected a number >= 0");
  }
  if (const json* mask = find(message, "mask")) {
    if (auto error = read_mask(*mask, limits, options)) return error;
  }
  return std::nullopt;
}

/// In the version 1 form a rotate or scale without "point" or "points" names its control point
/// with "id", which is then not a request id.
bool id_is_request_id(const json& message, PointField form) {
  if (form == PointField::point || find(message, "point") != nullptr ||
      find(message, "points") != nullptr) {
    return true;
  }
  const json* op = find(message, "op");
  return op == nullptr || !op->is_string() ||
         (op->get_ref<const std::string&>() != "rotate" &&
          op->get_ref<const std::string&>() != "scale");
}

Status read_body(const json& message, const CommandLimits& limits, PointField form,
                 CommandBody& body) {
  const json* op = find(message, "op");
  if (op == nullptr) return make_error(error_code::unknown_op, "op: missing");
  if (!op->is_string()) return make_error(error_code::unknown_op, "op: expected a string");
  const auto& name = op->get_ref<const std::string&>();
  if (name == "move") return read_move(message, limits, form, body.emplace<MoveCommand>());
  if (name == "rotate") return read_rotate(message, limits, form, body.emplace<RotateCommand>());
  if (name == "scale") return read_scale(message, limits, form, body.emplace<ScaleCommand>());
  if (name == "twist") return read_twist(message, limits, body.emplace<TwistCommand>());
  if (name == "undo") {
    body.emplace<UndoCommand>();
  } else if (name == "redo") {
    body.emplace<RedoCommand>();
  } else if (name == "reset") {
    body.emplace<ResetCommand>();
  } else {
    return make_error(error_code::unknown_op,
                      "op: unknown \"" + shown(name) + "\"" +
                          " (expected move, rotate, scale, twist, undo, redo or reset)");
  }
  return check_fields(message, "", {"op", "gesture", "id"});
}

Status read_command(const json& message, const CommandLimits& limits, PointField form,
                    ParsedCommand& parsed) {
  if (!message.is_object()) return make_error(error_code::bad_json, "expected a JSON object");
  if (auto error = read_body(message, limits, form, parsed.command.body)) return error;

  if (const json* id = find(message, "id"); id != nullptr && id_is_request_id(message, form)) {
    auto request_id = read_request_id(*id, limits.max_request_id_bytes);
    if (!request_id.ok()) return request_id.error();
    parsed.request_id = std::move(request_id).value();
  }
  if (const json* gesture = find(message, "gesture"); gesture != nullptr && !gesture->is_null()) {
    if (!gesture->is_string()) return bad_argument("gesture", "expected a string");
    const auto& text = gesture->get_ref<const std::string&>();
    if (text.empty()) return bad_argument("gesture", "expected a non-empty string");
    if (text.size() > limits.max_gesture_bytes) {
      return make_error(
          error_code::too_large,
          "gesture: longer than " + std::to_string(limits.max_gesture_bytes) + " bytes");
    }
    parsed.command.gesture = text;
  }
  return std::nullopt;
}

Error internal_error(const std::exception& error) {
  return make_error(error_code::internal,
                    std::string("parsing the command failed: ") + error.what());
}

}  // namespace

json command_json(const Command& command) {
  const auto vec = [](const Vec3d& v) { return json::array({v[0], v[1], v[2]}); };
  json out = json::object();
  // A rotate's or scale's points: one without a pivot as "point" (the shape logs have always
  // had), else "points" and the pivot when there is one.
  const auto points_json = [&](const std::vector<std::uint32_t>& points,
                               const std::optional<Vec3d>& pivot) {
    if (points.size() == 1 && !pivot) {
      out["point"] = points.front();
      return;
    }
    out["points"] = points;
    if (pivot) out["pivot"] = vec(*pivot);
  };
  std::visit(
      [&](const auto& body) {
        using T = std::decay_t<decltype(body)>;
        if constexpr (std::is_same_v<T, MoveCommand>) {
          out["op"] = "move";
          json points = json::array();
          for (const PointMove& p : body.points) {
            points.push_back({{"point", p.id}, {p.relative ? "by" : "to", vec(p.value)}});
          }
          out["points"] = std::move(points);
        } else if constexpr (std::is_same_v<T, RotateCommand>) {
          out = {{"op", "rotate"}, {"axis", vec(body.axis)}, {"angle", body.angle}};
          points_json(body.points, body.pivot);
        } else if constexpr (std::is_same_v<T, ScaleCommand>) {
          out = {{"op", "scale"}, {"factor", vec(body.factors)}};
          points_json(body.points, body.pivot);
        } else if constexpr (std::is_same_v<T, TwistCommand>) {
          const TwistOptions& o = body.options;
          out = {{"op", "twist"},
                 {"from", vec(body.axis.from)},
                 {"to", vec(body.axis.to)},
                 {"start_angle", o.start_angle},
                 {"end_angle", o.end_angle}};
          if (o.region.mode == TwistRegionMode::paper) {
            out["region"] = {{"mode", "paper"}, {"distance", o.region.paper_distance}};
          } else {
            out["region"] = {{"mode", "auto"}};
            out["limits"] = json::array({o.region.lower_limit, o.region.upper_limit});
            out["ramp"] = o.region.smooth_ramp ? "smooth" : "linear";
            if (o.region.falloff >= 0) out["falloff"] = o.region.falloff;
          }
          if (!o.region.mask_vertices.empty() || o.region.mask_sphere) {
            json mask = json::object();
            if (!o.region.mask_vertices.empty()) mask["vertices"] = o.region.mask_vertices;
            if (o.region.mask_sphere) {
              mask["sphere"] = {{"centre", vec(o.region.mask_sphere->centre)},
                                {"radius", o.region.mask_sphere->radius}};
            }
            out["mask"] = std::move(mask);
          }
        } else if constexpr (std::is_same_v<T, UndoCommand>) {
          out["op"] = "undo";
        } else if constexpr (std::is_same_v<T, RedoCommand>) {
          out["op"] = "redo";
        } else {
          out["op"] = "reset";
        }
      },
      command.body);
  if (command.gesture) out["gesture"] = *command.gesture;
  return out;
}

Result<ParsedCommand> parse_command(const nlohmann::json& message, const CommandLimits& limits,
                                    PointField form) {
  try {
    ParsedCommand parsed;
    if (Status error = read_command(message, limits, form, parsed)) return std::move(*error);
    return parsed;
  } catch (const std::exception& error) {
    return internal_error(error);
  } catch (...) {
    return make_error(error_code::internal, "parsing the command failed");
  }
}

Result<ParsedCommand> parse_command(std::string_view text, const CommandLimits& limits,
                                    PointField form) {
  try {
    if (text.size() > limits.max_text_bytes) {
      return make_error(error_code::too_large, "command of " + std::to_string(text.size()) +
                                                   " bytes (at most " +
                                                   std::to_string(limits.max_text_bytes) + ")");
    }
    WireJsonLimits json_limits;
    json_limits.max_bytes = limits.max_text_bytes;
    auto message = parse_wire_json(text, json_limits);
    if (!message.ok()) return message.error();
    return parse_command(message.value(), limits, form);
  } catch (const std::exception& error) {
    return internal_error(error);
  } catch (...) {
    return make_error(error_code::internal, "parsing the command failed");
  }
}

nlohmann::json request_id_of(const nlohmann::json& message, PointField form) {
  if (!message.is_object() || !id_is_request_id(message, form)) return nullptr;
  const json* id = find(message, "id");
  if (id == nullptr || !is_scalar(*id)) return nullptr;
  return *id;
}

nlohmann::json error_json(const Error& error, const nlohmann::json& request_id) {
  return {{"type", "error"},
          {"id", request_id},
          {"error", {{"code", error.code}, {"message", error.message}}}};
}

}  // namespace deformd::protocol
