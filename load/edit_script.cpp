#include "load/edit_script.hpp"

#include <cmath>
#include <numbers>
#include <stdexcept>

namespace deformd::load {
namespace {

using nlohmann::json;

Vec3d vec3_field(const json& object, const char* name, const std::string& where) {
  const auto it = object.find(name);
  if (it == object.end() || !it->is_array() || it->size() != 3) {
    throw std::runtime_error(where + "." + name + ": expected an array of 3 numbers");
  }
  Vec3d out{};
  for (std::size_t k = 0; k < 3; ++k) {
    if (!(*it)[k].is_number()) {
      throw std::runtime_error(where + "." + name + ": expected an array of 3 numbers");
    }
    out[k] = (*it)[k].get<double>();
    if (!std::isfinite(out[k])) throw std::runtime_error(where + "." + name + ": not finite");
  }
  return out;
}

json vec3_json(const Vec3d& v) {
  return json::array({v[0], v[1], v[2]});
}

}  // namespace

MeshGeometry geometry_from_metadata(const json& metadata) {
  if (!metadata.is_object()) throw std::runtime_error("metadata: not an object");
  MeshGeometry geometry;
  const auto bbox = metadata.find("bbox");
  if (bbox == metadata.end() || !bbox->is_object()) {
    throw std::runtime_error("metadata.bbox: expected an object");
  }
  geometry.bbox_min = vec3_field(*bbox, "min", "metadata.bbox");
  geometry.bbox_max = vec3_field(*bbox, "max", "metadata.bbox");
  const auto points = metadata.find("control_points");
  if (points == metadata.end() || !points->is_array()) {
    throw std::runtime_error("metadata.control_points: expected an array");
  }
  geometry.rest_positions.reserve(points->size());
  for (std::size_t j = 0; j < points->size(); ++j) {
    const json& point = (*points)[j];
    const std::string where = "metadata.control_points[" + std::to_string(j) + "]";
    if (!point.is_object()) throw std::runtime_error(where + ": expected an object");
    const auto id = point.find("point");
    const bool whole = id != point.end() && id->is_number_integer() &&
                       (id->is_number_unsigned() || id->get<std::int64_t>() >= 0);
    if (!whole || id->get<std::uint64_t>() != j) {
      throw std::runtime_error(where + ".point: expected " + std::to_string(j));
    }
    geometry.rest_positions.push_back(vec3_field(point, "rest_position", where));
  }
  return geometry;
}

EditScript::EditScript(EditKind kind, std::size_t client_index, const MeshGeometry& geometry)
    : kind_(kind) {
  // The golden angle: phases of consecutive clients spread evenly round the period.
  constexpr double golden_angle = 2.399963229728653;
  phase_ = std::fmod(static_cast<double>(client_index) * golden_angle, 2 * std::numbers::pi);
  Vec3d extent{};
  double diagonal_squared = 0;
  for (std::size_t k = 0; k < 3; ++k) {
    extent[k] = geometry.bbox_max[k] - geometry.bbox_min[k];
    diagonal_squared += extent[k] * extent[k];
  }
  if (kind == EditKind::drag) {
    gesture_ = "load-drag-" + std::to_string(client_index);
    const std::size_t count = geometry.rest_positions.size();
    if (count < 2) {
      throw std::runtime_error("the mesh has " + std::to_string(count) +
                               " control points: none to drag but the master");
    }
    point_ = static_cast<std::uint32_t>(client_index % (count - 1));
    rest_ = geometry.rest_positions[point_];
    radius_ = drag_radius_fraction * std::sqrt(diagonal_squared);
  } else {
    gesture_ = "load-twist-" + std::to_string(client_index);
    std::size_t axis = 0;
    for (std::size_t k = 1; k < 3; ++k) {
      if (extent[k] > extent[axis]) axis = k;
    }
    for (std::size_t k = 0; k < 3; ++k) {
      from_[k] = to_[k] = 0.5 * (geometry.bbox_min[k] + geometry.bbox_max[k]);
    }
    from_[axis] = geometry.bbox_min[axis];
    to_[axis] = geometry.bbox_max[axis];
  }
}

json EditScript::command_at(double seconds, std::uint64_t request_id) const {
  const double angle = phase_ + 2 * std::numbers::pi * seconds / edit_period_seconds;
  if (kind_ == EditKind::drag) {
    const Vec3d to{rest_[0] + radius_ * std::cos(angle), rest_[1] + radius_ * std::sin(angle),
                   rest_[2]};
    return json{{"op", "move"},
                {"points", json::array({json{{"point", point_}, {"to", vec3_json(to)}}})},
                {"gesture", gesture_},
                {"id", request_id}};
  }
  return json{{"op", "twist"},        {"from", vec3_json(from_)},
              {"to", vec3_json(to_)}, {"angle", twist_amplitude * std::sin(angle)},
              {"gesture", gesture_},  {"id", request_id}};
}

}  // namespace deformd::load
