#include "model.hpp"

#include <algorithm>
#include <chrono>
#include <cmath>
#include <cstdint>
#include <stdexcept>
#include <string>
#include <utility>

namespace deformd {

namespace {

// Bytes per item, from the data structures each stage holds (a CGAL Delaunay vertex and its
// ~6.5 cells, an AABB tree node per triangle, a column entry and the CSR/CSC copies per weight).
constexpr std::size_t fixed_bytes = std::size_t{8} << 20;  // arenas and thread stacks of a run
constexpr std::size_t mesh_bytes_per_vertex = 24;          // positions + normals
constexpr std::size_t mesh_bytes_per_face = 12;            // three indices
constexpr std::size_t delaunay_bytes_per_vertex = 900;
constexpr std::size_t voronoi_list_bytes_per_vertex = 200;  // ~7 Voronoi vertices x 3 doubles
constexpr std::size_t inside_bytes_per_vertex = 240;  // ~6.2 points x (32 B slot, index, parity)
constexpr std::size_t search_bytes_per_vertex = 64;   // k-d tree, row sums
constexpr std::size_t build_bytes_per_weight = 40;    // column entries + CSC + CSR at once
constexpr std::size_t held_bytes_per_vertex = 100;    // rest, current positions, marks, frames
constexpr std::size_t held_bytes_per_face = 24;       // triangles and their frame
constexpr std::size_t held_bytes_per_weight = 8;      // CSC: vertex id and weight

std::size_t saturating_multiply(std::size_t a, std::size_t b) {
  if (a != 0 && b > SIZE_MAX / a) return SIZE_MAX;
  return a * b;
}

std::size_t saturating_add(std::size_t a, std::size_t b) {
  return b > SIZE_MAX - a ? SIZE_MAX : a + b;
}

}  // namespace

PrecomputeEstimate estimate_precompute(std::size_t vertices, std::size_t faces,
                                       const ModelOptions& options) {
  const ControlPointOptions& c = options.control_points;
  PrecomputeEstimate e;
  const std::size_t local = std::min(c.inner_count, vertices) + std::min(c.outer_count, vertices);
  e.control_points = local + 1;
  const double ratio = c.radius_factor / 1.5;
  const double per_vertex = std::max(4.0, 16.0 * ratio * ratio * ratio);
  const std::size_t regions =
      1 +
      std::min<std::size_t>(local, static_cast<std::size_t>(std::ceil(std::min(per_vertex, 1e12))));
  e.weights = saturating_multiply(vertices, regions);

  const std::size_t mesh = saturating_add(saturating_multiply(vertices, mesh_bytes_per_vertex),
                                          saturating_multiply(faces, mesh_bytes_per_face));
  std::size_t placement = 0;
  if (c.inner_count > 0) {
    placement = saturating_add(saturating_multiply(vertices, voronoi_list_bytes_per_vertex),
                               std::max(saturating_multiply(vertices, delaunay_bytes_per_vertex),
                                        saturating_multiply(vertices, inside_bytes_per_vertex)));
  }
  const std::size_t weights_stage =
      saturating_add(saturating_multiply(vertices, search_bytes_per_vertex),
                     saturating_multiply(e.weights, build_bytes_per_weight));
  e.peak_bytes =
      saturating_add(saturating_add(mesh, std::max(placement, weights_stage)), fixed_bytes);
  e.model_bytes =
      saturating_add(saturating_add(saturating_multiply(vertices, held_bytes_per_vertex),
                                    saturating_multiply(faces, held_bytes_per_face)),
                     saturating_multiply(e.weights, held_bytes_per_weight));
  e.model_bytes = saturating_add(e.model_bytes, mesh);
  return e;
}

const char* stage_name(PrecomputeStage stage) {
  switch (stage) {
    case PrecomputeStage::voronoi:
      return "voronoi";
    case PrecomputeStage::inside:
      return "inside";
    case PrecomputeStage::prune:
      return "prune";
    case PrecomputeStage::weights:
      return "weights";
  }
  return "unknown";
}

DeformationModel precompute_model(Mesh mesh, const ModelOptions& options, std::size_t max_weights) {
  return precompute_model(std::move(mesh), options, max_weights, PrecomputeControl{});
}

DeformationModel precompute_model(Mesh mesh, const ModelOptions& options, std::size_t max_weights,
                                  const PrecomputeControl& control) {
  if (mesh.vertex_count() == 0 || mesh.face_count() == 0) {
    throw std::invalid_argument("precompute_model: the mesh has no vertices or no triangles");
  }
  for (std::size_t i = 0; i < mesh.positions.size(); ++i) {
    if (!(std::abs(mesh.positions[i]) <= max_model_coordinate)) {
      throw std::invalid_argument("precompute_model: vertex " + std::to_string(i / 3) +
                                  " has a coordinate beyond +-1e15 (or not finite); scale the "
                                  "mesh down");
    }
  }
  if (mesh.normals.size() != mesh.positions.size()) compute_vertex_normals(mesh);

  detail::ProgressReporter reporter(control);
  DeformationModel model;
  PlacementStats stats;
  model.points = place_control_points(mesh, options.control_points, &stats, &reporter);
  reporter.begin_stage(PrecomputeStage::weights);
  const auto start = std::chrono::steady_clock::now();
  WeightOptions weight_options = options.weights;
  if (max_weights != 0) {
    weight_options.max_nonzeros = weight_options.max_nonzeros == 0
                                      ? max_weights
                                      : std::min(weight_options.max_nonzeros, max_weights);
  }
  model.weights = compute_weights(mesh.positions.data(), mesh.vertex_count(), model.points,
                                  weight_options, detail::Progress(&reporter));
  model.timings.weights_ms =
      std::chrono::duration<double, std::milli>(std::chrono::steady_clock::now() - start).count();
  reporter.end_stage();
  model.timings.voronoi_ms = stats.voronoi_ms;
  model.timings.inside_ms = stats.inside_ms;
  model.timings.prune_ms = stats.prune_ms;
  model.timings.voronoi_vertices = stats.voronoi_vertices;
  model.timings.inside_vertices = stats.inside_vertices;
  model.mesh = std::move(mesh);
  return model;
}

}  // namespace deformd
