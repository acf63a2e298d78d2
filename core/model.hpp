#pragma once
// The precompute pipeline: mesh -> control points -> weights, with timings.

#include <cstddef>
#include <functional>
#include <stdexcept>

#include "control_points.hpp"
#include "mesh.hpp"
#include "weights.hpp"

namespace deformd {

/// The largest |coordinate| a mesh may have for a precompute: beyond it squared distances in
/// float (influence radii, weights) stop meaning anything.
inline constexpr double max_model_coordinate = 1e15;

struct ModelOptions {
  ControlPointOptions control_points;
  WeightOptions weights;
};

/// Milliseconds per precompute stage (load is timed by whoever reads the file).
struct PrecomputeTimings {
  double voronoi_ms = 0, inside_ms = 0, prune_ms = 0, weights_ms = 0;
  std::size_t voronoi_vertices = 0, inside_vertices = 0;
  double total_ms() const { return voronoi_ms + inside_ms + prune_ms + weights_ms; }
};

/// A mesh with its control points and weights: everything a MeshEditor needs.
struct DeformationModel {
  Mesh mesh;
  ControlPoints points;
  Weights weights;
  PrecomputeTimings timings;
};

/// What a precompute will need, estimated before it runs from the mesh's size and the options,
/// so that a server can refuse work that would not fit its memory. The estimate is meant to
/// be generous for ordinary meshes (docs/BENCHMARKS.md compares it with measured peaks);
/// `weights` is also the bound that precompute_model keeps to (see its `max_weights`).
struct PrecomputeEstimate {
  std::size_t control_points = 0;  ///< at most: inner and outer (each <= vertices) + master
  /// Nonzeros of W allowed: vertices x (1 + min(local points, k)), k = max(4, 16 (r / 1.5)^3)
  /// with r the radius factor (a vertex lies in 4.5-7.7 local regions at r = 1.5 on the meshes
  /// measured, and the count grows with the regions' volume).
  std::size_t weights = 0;
  std::size_t peak_bytes = 0;   ///< the most held at once while precomputing, mesh included
  std::size_t model_bytes = 0;  ///< held afterwards by a MeshEditor of the model
};

PrecomputeEstimate estimate_precompute(std::size_t vertices, std::size_t faces,
                                       const ModelOptions& options);

/// The stages of a precompute, in the order they run (the Voronoi and inside stages only when
/// inner control points are wanted: ControlPointOptions::inner_count > 0).
/// - voronoi: the Voronoi vertices of the mesh vertices (Delaunay triangulation);
/// - inside: which of them lie inside the mesh;
/// - prune: pruning the inner and outer points to their counts, radii, the master point;
/// - weights: the weights of every vertex.
enum class PrecomputeStage { voronoi, inside, prune, weights };

/// "voronoi", "inside", "prune", "weights".
const char* stage_name(PrecomputeStage stage);

/// Thrown by precompute_model when its progress callback returned false.
class PrecomputeCancelled : public std::runtime_error {
 public:
  using std::runtime_error::runtime_error;
};

/// How a precompute reports on itself (beside what it computes: ModelOptions).
struct PrecomputeControl {
  /// Called with the running stage and the fraction of it done (0..1, non-decreasing within a
  /// stage): once at the start (0) and end (1) of every stage that runs, and between them at
  /// least every ~100 ms of work (more often is fine: the caller throttles). Never two calls at
  /// once (calls may come from different threads: TBB workers, which do no work meanwhile, so
  /// keep it short). Returns false to cancel: precompute_model then throws PrecomputeCancelled
  /// within ~200 ms, and the callback is not called again. Empty: no reports, no cost. An
  /// exception thrown by the callback propagates out of precompute_model.
  std::function<bool(PrecomputeStage stage, double fraction)> progress;
};

/// Places control points and computes weights for `mesh` (normals computed if missing).
/// max_weights: the most nonzeros W may have (0: no bound but the format's); over it the
/// weights stage stops with std::length_error. Throws std::invalid_argument for an empty mesh,
/// a coordinate beyond +-max_model_coordinate, or bad options.
/// `control` only observes: the model is the same, bit for bit, with or without it, and the
/// same inside any tbb::task_arena (core never runs on more threads than the arena it is
/// called in allows: tbb::this_task_arena::max_concurrency()).
DeformationModel precompute_model(Mesh mesh, const ModelOptions& options, std::size_t max_weights,
                                  const PrecomputeControl& control);

/// precompute_model(mesh, options, max_weights, PrecomputeControl{}): no reports.
DeformationModel precompute_model(Mesh mesh, const ModelOptions& options = {},
                                  std::size_t max_weights = 0);

}  // namespace deformd
