#include "model.hpp"

#include <chrono>
#include <stdexcept>
#include <utility>

namespace deformd {

DeformationModel precompute_model(Mesh mesh, const ModelOptions& options) {
  if (mesh.vertex_count() == 0 || mesh.face_count() == 0) {
    throw std::invalid_argument("precompute_model: the mesh has no vertices or no triangles");
  }
  if (mesh.normals.size() != mesh.positions.size()) compute_vertex_normals(mesh);

  DeformationModel model;
  PlacementStats stats;
  model.points = place_control_points(mesh, options.control_points, &stats);
  const auto start = std::chrono::steady_clock::now();
  model.weights =
      compute_weights(mesh.positions.data(), mesh.vertex_count(), model.points, options.weights);
  model.timings.weights_ms =
      std::chrono::duration<double, std::milli>(std::chrono::steady_clock::now() - start).count();
  model.timings.voronoi_ms = stats.voronoi_ms;
  model.timings.inside_ms = stats.inside_ms;
  model.timings.prune_ms = stats.prune_ms;
  model.timings.voronoi_vertices = stats.voronoi_vertices;
  model.timings.inside_vertices = stats.inside_vertices;
  model.mesh = std::move(mesh);
  return model;
}

}  // namespace deformd
