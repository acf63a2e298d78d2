#pragma once
// PB-FFD deformation (paper eq. 3), applied by incremental updates (eq. 4).

#include <array>
#include <cstddef>
#include <cstdint>
#include <span>
#include <vector>

#include "control_points.hpp"
#include "weights.hpp"

namespace deformd {

/// Row-major 3x3 matrix.
using Mat3f = std::array<float, 9>;
inline constexpr Mat3f identity3f{1, 0, 0, 0, 1, 0, 0, 0, 1};

/// A control point's current pose: its position p'_j and its frame map M_j = F'_j F_j^-1 (the
/// current frame (a', b', c') of eq. 3 relative to the rest frame c*I). At rest: p'_j = p_j and
/// M_j = identity.
struct PointPose {
  Vec3f position{0, 0, 0};
  Mat3f frame = identity3f;

  /// The same pose: every component equal (exactly).
  bool operator==(const PointPose&) const = default;
};

/// One control point's new pose.
struct PoseChange {
  std::uint32_t point = 0;
  PointPose pose;
};

/// Holds eq. (3)'s data, the rest positions, the control points, W and the current poses,
///   v'_i = sum_j w_ij (p'_j + M_j (v_i - p_j)),
/// which with identity frames is v_i + sum_j w_ij (p'_j - p_j), and applies pose changes to a
/// positions array incrementally (eq. 4). A positions array kept by update() from the rest
/// positions equals eq. (3) for the current poses up to rounding. A per-vertex marker lets
/// updates allocate nothing once `touched` has grown.
///
/// update() assumes the rows of W sum to 1 (partition of unity): it adds the weighted change
/// to v_i rather than weighting v_i itself, so that nothing moved gives v_i bit for bit. (No
/// full evaluation of eq. (3) is kept: every production path applies changes, and positions
/// after twists are not a function of the poses.)
/// Const members may be called from several threads at once; non-const ones need exclusive use.
class ControlPointDeformer {
 public:
  /// rest_positions: 3*weights.vertex_count floats. Keeps W's columns as given and drops its
  /// rows (checked, then freed). Throws std::invalid_argument when the sizes of positions,
  /// points and weights disagree, or a weight index is out of range.
  ControlPointDeformer(std::vector<float> rest_positions, ControlPoints points, Weights weights);

  std::size_t vertex_count() const { return rest_.size() / 3; }
  std::size_t point_count() const { return points_.size(); }
  const std::vector<float>& rest_positions() const { return rest_; }
  const ControlPoints& rest_points() const { return points_; }
  /// W by control point, as in Weights (CSC): the vertices of point j are
  /// vertices[offsets[j] .. offsets[j + 1]) (ascending) with weights weights[...]. W by vertex
  /// (CSR) is not kept.
  struct Columns {
    std::span<const std::uint32_t> offsets;
    std::span<const std::uint32_t> vertices;
    std::span<const float> weights;
  };
  Columns columns() const;
  /// Nonzeros of W.
  std::size_t weight_count() const { return weights_.column_weights.size(); }
  /// Bytes held for W: its columns.
  std::size_t weight_bytes() const;
  /// Bytes held in all: W, the rest positions, the points and their poses, the markers.
  std::size_t memory_bytes() const;
  const PointPose& pose(std::uint32_t point) const { return poses_[point]; }
  /// True when any pose differs from rest.
  bool moved() const;

  /// Sets the poses in `changes` (later entries win) and adds the resulting change of eq. (3)
  /// to `positions` (3*vertex_count floats) for the vertices in those points' columns only
  /// (eq. 4: cost in proportion to the vertices touched):
  ///   positions_i += w_ij ((M''_j - M'_j)(v_i - p_j) + (p''_j - p'_j)).
  /// Appends every touched vertex once to `touched` (a change equal to the current pose
  /// touches nothing). Throws std::out_of_range for a point id >= point_count() before
  /// changing anything.
  void update(std::span<const PoseChange> changes, float* positions,
              std::vector<std::uint32_t>& touched);

  /// Sets every pose back to rest (does not touch any positions array).
  void reset_poses();
  /// Sets all poses at once (e.g. restoring history); does not touch positions.
  /// Throws std::invalid_argument unless poses.size() == point_count().
  void set_poses(std::vector<PointPose> poses);
  const std::vector<PointPose>& poses() const { return poses_; }

 private:
  void add_point_change(std::uint32_t point, const PointPose& from, const PointPose& to,
                        float* positions, std::uint32_t* touched_out, bool use_marks,
                        std::size_t& touched_count);

  std::vector<float> rest_;
  ControlPoints points_;
  Weights weights_;  // the CSC arrays only: the rows are dropped at construction
  std::vector<PointPose> poses_;
  std::vector<std::uint32_t> mark_;  // per vertex: the epoch that last touched it
  std::uint32_t epoch_ = 0;
};

}  // namespace deformd
