#include "core/model.hpp"

#include <gtest/gtest.h>

#include <cmath>
#include <cstdint>
#include <stdexcept>
#include <utility>

#include "core/editor.hpp"

#include "core/generate.hpp"
#include "test_meshes.hpp"

namespace deformd {
namespace {

void check_model(Mesh mesh) {
  const std::size_t vertices = mesh.vertex_count();
  mesh.normals.clear();  // precompute_model computes them
  const DeformationModel model = precompute_model(std::move(mesh));
  EXPECT_EQ(model.mesh.vertex_count(), vertices);
  EXPECT_EQ(model.mesh.normals.size(), 3 * vertices);
  EXPECT_EQ(model.weights.vertex_count, vertices);
  EXPECT_EQ(model.weights.point_count, model.points.size());
  EXPECT_GE(model.timings.voronoi_vertices, model.timings.inside_vertices);
  EXPECT_GT(model.timings.inside_vertices, 0u);
  EXPECT_GT(model.timings.voronoi_ms, 0.0);
  EXPECT_GT(model.timings.weights_ms, 0.0);
  EXPECT_GE(model.timings.total_ms(), model.timings.voronoi_ms + model.timings.weights_ms);

  // Partition of unity, and how many local (non-master) points a vertex has.
  const std::size_t master = model.points.size() - 1;
  std::size_t local_entries = 0;
  for (std::size_t i = 0; i < vertices; ++i) {
    double sum = 0;
    for (std::uint32_t k = model.weights.row_offsets[i]; k < model.weights.row_offsets[i + 1];
         ++k) {
      sum += model.weights.row_weights[k];
      local_entries += model.weights.row_points[k] != master;
    }
    EXPECT_NEAR(sum, 1.0, 1e-6);
  }
  // The defaults give every vertex a few local points on average (locality with overlap).
  const double per_vertex = static_cast<double>(local_entries) / static_cast<double>(vertices);
  EXPECT_GT(per_vertex, 3.0);
  EXPECT_LT(per_vertex, 20.0);
}

TEST(Model, PrecomputesTheBunny) {
  check_model(test::bunny());
}

TEST(Model, PrecomputesGeneratedMeshes) {
  check_model(make_sphere({.radius = 1.0, .subdivisions = 4}));
  check_model(make_square_pillar({}));
  check_model(make_torus({}));
}

TEST(Model, RejectsAnEmptyMesh) {
  EXPECT_THROW(precompute_model(Mesh{}), std::invalid_argument);
  ModelOptions bad;
  bad.weights.sigma_factor = -1;
  EXPECT_THROW(precompute_model(make_sphere({}), bad), std::invalid_argument);
}


/// The estimate a server budgets with covers what a precompute really makes and holds.
TEST(PrecomputeEstimate, CoversTheModelOnGeneratedAndScannedMeshes) {
  for (const auto& [name, mesh] : {std::pair{"bunny", test::bunny()},
                                   std::pair{"pillar", make_square_pillar()},
                                   std::pair{"sphere", make_sphere({})}}) {
    for (const double radius_factor : {1.0, 1.5, 3.0}) {
      SCOPED_TRACE(std::string(name) + " radius factor " + std::to_string(radius_factor));
      ModelOptions options;
      options.control_points.radius_factor = radius_factor;
      const PrecomputeEstimate e =
          estimate_precompute(mesh.vertex_count(), mesh.face_count(), options);
      const DeformationModel model = precompute_model(mesh, options, e.weights);
      EXPECT_LE(model.points.size(), e.control_points);
      EXPECT_LE(model.weights.nnz(), e.weights);
      const MeshEditor editor(model);
      EXPECT_LE(editor.memory_bytes(), e.model_bytes);
      EXPECT_LE(e.model_bytes, e.peak_bytes + e.model_bytes);
    }
  }
  // Counts above the vertex count count as the vertex count; the weights grow with the factor.
  ModelOptions huge;
  huge.control_points.inner_count = huge.control_points.outer_count = 10'000'000;
  huge.control_points.radius_factor = 10;
  const PrecomputeEstimate big = estimate_precompute(2900, 5800, huge);
  EXPECT_EQ(big.control_points, 2 * 2900 + 1);
  // 1 + min(local points, 16 (10 / 1.5)^3) per vertex.
  EXPECT_EQ(big.weights, 2900u * (1 + static_cast<std::size_t>(std::ceil(16 * std::pow(10 / 1.5, 3)))));
  EXPECT_GT(big.peak_bytes, std::size_t{256} << 20);
  const PrecomputeEstimate normal = estimate_precompute(2900, 5800, ModelOptions{});
  EXPECT_LT(normal.peak_bytes, std::size_t{16} << 20);
  EXPECT_EQ(estimate_precompute(SIZE_MAX / 2, SIZE_MAX / 2, huge).peak_bytes, SIZE_MAX);
}

TEST(PrecomputeEstimate, InnerCountsAboveTheVertexCountAreBounded) {
  ModelOptions options;
  options.control_points.inner_count = 10'000'000;
  const Mesh mesh = make_square_pillar();
  const DeformationModel model = precompute_model(mesh, options);
  EXPECT_LE(model.points.count(ControlPointKind::inner), mesh.vertex_count());
}

}  // namespace
}  // namespace deformd
