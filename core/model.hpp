#pragma once
// The precompute pipeline: mesh -> control points -> weights, with timings.

#include <cstddef>

#include "control_points.hpp"
#include "mesh.hpp"
#include "weights.hpp"

namespace deformd {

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

/// Places control points and computes weights for `mesh` (normals computed if missing).
/// Throws std::invalid_argument for an empty mesh or bad options.
DeformationModel precompute_model(Mesh mesh, const ModelOptions& options = {});

}  // namespace deformd
