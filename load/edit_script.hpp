#pragma once
// The edit commands a sending client of `deformd load` makes: a drag of one control point on a
// circle, or a twist scrub, as functions of time (PROTOCOL.md 1.2).

#include <array>
#include <cstddef>
#include <cstdint>
#include <string>
#include <vector>

#include <nlohmann/json.hpp>

namespace deformd::load {

using Vec3d = std::array<double, 3>;

/// What a client needs of a mesh's METADATA (PROTOCOL.md 1.1).
struct MeshGeometry {
  Vec3d bbox_min{};
  Vec3d bbox_max{};
  std::vector<Vec3d> rest_positions;  ///< of control points 0..N-1 (the last is the master)
};

/// Reads bbox and control_points[*].rest_position of a METADATA message (ids 0..N-1 in order).
/// Throws std::runtime_error naming the field that is missing or not as documented.
MeshGeometry geometry_from_metadata(const nlohmann::json& metadata);

enum class EditKind { drag, twist };

// The motion: a drag goes round its circle, a twist's angle round its sine, in this period.
inline constexpr double edit_period_seconds = 2;
/// A drag's circle radius: this fraction of the bounding box's diagonal.
inline constexpr double drag_radius_fraction = 0.05;
/// A twist's angle amplitude in radians.
inline constexpr double twist_amplitude = 1;

/// The commands of one client. Client i drags control point i mod (N-1) (never the master,
/// the last id) on a circle of radius drag_radius_fraction x the box's diagonal around its rest
/// position, in the plane z = rest z; or twists about the box's longest axis through its centre
/// (from and to at the box's faces) by twist_amplitude x sin(phase). Each client starts at its
/// own phase (i x the golden angle) and sends gesture "load-drag-i" / "load-twist-i", so a
/// client's commands form one history entry while no other client's come between.
class EditScript {
 public:
  /// Throws std::runtime_error for a drag on a mesh with no control point but the master.
  EditScript(EditKind kind, std::size_t client_index, const MeshGeometry& geometry);

  /// The command at `seconds` after the start, with request id `request_id`.
  nlohmann::json command_at(double seconds, std::uint64_t request_id) const;

  EditKind kind() const { return kind_; }
  std::uint32_t control_point() const { return point_; }  ///< drag: the point it moves

 private:
  EditKind kind_;
  double phase_ = 0;
  std::string gesture_;
  // drag
  std::uint32_t point_ = 0;
  Vec3d rest_{};
  double radius_ = 0;
  // twist
  Vec3d from_{};
  Vec3d to_{};
};

}  // namespace deformd::load
