#pragma once
// The precompute pipeline: mesh -> control points -> weights, with timings.

#include <cstddef>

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

/// Places control points and computes weights for `mesh` (normals computed if missing).
/// max_weights: the most nonzeros W may have (0: no bound but the format's); over it the
/// weights stage stops with std::length_error. Throws std::invalid_argument for an empty mesh,
/// a coordinate beyond +-max_model_coordinate, or bad options.
DeformationModel precompute_model(Mesh mesh, const ModelOptions& options = {},
                                  std::size_t max_weights = 0);

}  // namespace deformd
