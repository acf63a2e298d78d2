#include "core/model.hpp"

#include <gtest/gtest.h>

#include <stdexcept>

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

}  // namespace
}  // namespace deformd
