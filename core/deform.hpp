#pragma once
// PB-FFD deformation (paper eq. 3 and 4): full evaluation and incremental updates.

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

/// The loops ControlPointDeformer::evaluate() runs: "avx2+fma" on x86-64 CPUs that have both
/// (fused multiply-adds, so the last bit of a result can differ from the other build's), else
/// "portable". DEFORMD_SIMD=portable in the environment chooses "portable" everywhere.
const char* evaluation_kernel();

/// Evaluates eq. (3) over the rest positions for the current poses:
///   v'_i = sum_j w_ij (p'_j + M_j (v_i - p_j)),
/// which with identity frames is v_i + sum_j w_ij (p'_j - p_j). Holds the poses and a scratch
/// marker per vertex so that updates allocate nothing once `touched` has grown.
///
/// Both paths assume the rows of W sum to 1 (partition of unity): they add the weighted change
/// to v_i rather than weighting v_i itself, so that nothing moved gives v_i bit for bit.
/// Const members may be called from several threads at once; non-const ones need exclusive use.
class ControlPointDeformer {
 public:
  /// rest_positions: 3*weights.vertex_count floats. Keeps W's columns as given and its rows
  /// only in the evaluation layout. Throws std::invalid_argument when the sizes of positions,
  /// points and weights disagree, or a weight index is out of range.
  ControlPointDeformer(std::vector<float> rest_positions, ControlPoints points, Weights weights);

  std::size_t vertex_count() const { return rest_.size() / 3; }
  std::size_t point_count() const { return points_.size(); }
  const std::vector<float>& rest_positions() const { return rest_; }
  const ControlPoints& rest_points() const { return points_; }
  /// W by control point, as in Weights (CSC): the vertices of point j are
  /// vertices[offsets[j] .. offsets[j + 1]) (ascending) with weights weights[...]. W by vertex
  /// is held only in the layout evaluate() reads.
  struct Columns {
    std::span<const std::uint32_t> offsets;
    std::span<const std::uint32_t> vertices;
    std::span<const float> weights;
  };
  Columns columns() const;
  /// Nonzeros of W.
  std::size_t weight_count() const { return weights_.column_weights.size(); }
  /// Bytes held for W: its columns and its rows in the evaluation layout.
  std::size_t weight_bytes() const;
  /// Bytes held in all: W, the rest positions, the points and their poses, the markers.
  std::size_t memory_bytes() const;
  const PointPose& pose(std::uint32_t point) const { return poses_[point]; }
  /// True when any pose differs from rest.
  bool moved() const;

  /// Writes eq. (3) for every vertex to out (3*vertex_count floats), on up to `threads` threads
  /// (0 counts as 1; small meshes use fewer, so that each thread has enough rows to pay for
  /// its part). The result does not depend on the thread count, bit for bit; it may differ in
  /// the last bit between machines (see evaluation_kernel()). When every
  /// frame is the identity this is v_i + sum_j w_ij d_j with d_j = p'_j - p_j; otherwise
  /// v_i + (sum_j w_ij A_j) v_i + sum_j w_ij (d_j - A_j p_j) with A_j = M_j - I.
  void evaluate(float* out, unsigned threads = 2) const;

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
  /// Four floats, the fourth padding, so that a point's data loads as one vector.
  struct alignas(16) Lane4 {
    float v[4];
  };
  /// A pose as v -> v + A v + b (A = M - I in columns, b = d - A p): what evaluate() blends.
  struct PointAffine {
    Lane4 a_columns[3];
    Lane4 offset;
  };

  /// W's rows in slices of four consecutive vertices (the SELL-4 layout), what evaluate()
  /// reads: entry 4t + c of slice s, in [offsets[s], offsets[s + 1]), is the t-th weight of
  /// vertex 4s + c; rows shorter than the slice's longest are padded with weight 0 on point 0.
  /// Each slice is one loop with four independent sums, where a row-by-row loop runs a short
  /// loop of unpredictable length per vertex. Point ids take 16 bits when point_count() <=
  /// 65536 (points16, else points32), which spares a quarter of the bytes read per weight.
  struct RowSlices {
    std::vector<std::uint32_t> offsets;
    std::vector<float> weights;
    std::vector<std::uint16_t> points16;
    std::vector<std::uint32_t> points32;

    std::size_t bytes() const;
  };

  void build_slices();
  void refresh_point(std::uint32_t point);
  void evaluate_slices(float* out, std::size_t begin, std::size_t end) const;
  void add_point_change(std::uint32_t point, const PointPose& from, const PointPose& to,
                        float* positions, std::uint32_t* touched_out, bool use_marks,
                        std::size_t& touched_count);

  std::vector<float> rest_;
  ControlPoints points_;
  Weights weights_;  // the CSC arrays only: the rows move into slices_ at construction
  RowSlices slices_;
  std::vector<PointPose> poses_;
  std::vector<Lane4> displacements_;  // per point: p'_j - p_j
  std::vector<PointAffine> affines_;  // per point: the pose for the general path
  std::size_t framed_points_ = 0;     // points whose frame is not the identity
  std::vector<std::uint32_t> mark_;   // per vertex: the epoch that last touched it
  std::uint32_t epoch_ = 0;
};

}  // namespace deformd
