#include "core/mesh.hpp"

#include <gtest/gtest.h>

#include <algorithm>
#include <cmath>

#include "core/generate.hpp"

namespace deformd {
namespace {

TEST(Mesh, BoundingBoxOfPillar) {
  const Mesh pillar = make_square_pillar({.width = 2.0, .height = 3.0});
  const Box3 box = bounding_box(pillar);
  EXPECT_FLOAT_EQ(box.min[0], -1.0f);
  EXPECT_FLOAT_EQ(box.max[1], 1.0f);
  EXPECT_FLOAT_EQ(box.min[2], 0.0f);
  EXPECT_FLOAT_EQ(box.max[2], 3.0f);
  EXPECT_NEAR(box.diagonal(), std::sqrt(4.0 + 4.0 + 9.0), 1e-6);
}

TEST(Mesh, EmptyBoxHasZeroDiagonal) {
  EXPECT_EQ(bounding_box(nullptr, 0).diagonal(), 0.0);
}

TEST(Mesh, NormalsAreUnitAndOutwardOnSphere) {
  const Mesh sphere = make_sphere({.radius = 2.0, .subdivisions = 2});
  ASSERT_EQ(sphere.normals.size(), sphere.positions.size());
  for (std::size_t i = 0; i < sphere.vertex_count(); ++i) {
    const float* p = &sphere.positions[3 * i];
    const float* n = &sphere.normals[3 * i];
    EXPECT_NEAR(std::sqrt(n[0] * n[0] + n[1] * n[1] + n[2] * n[2]), 1.0, 1e-5);
    EXPECT_GT((p[0] * n[0] + p[1] * n[1] + p[2] * n[2]) / 2.0, 0.95);
  }
}

TEST(Mesh, UnreferencedVertexGetsZeroNormal) {
  Mesh mesh;
  mesh.positions = {0, 0, 0, 1, 0, 0, 0, 1, 0, 5, 5, 5};
  mesh.triangles = {0, 1, 2};
  compute_vertex_normals(mesh);
  EXPECT_FLOAT_EQ(mesh.normals[2], 1.0f);
  EXPECT_EQ(mesh.normals[9], 0.0f);
  EXPECT_EQ(mesh.normals[10], 0.0f);
  EXPECT_EQ(mesh.normals[11], 0.0f);
}

TEST(Mesh, AdjacencyIsSymmetricSortedAndMatchesEdges) {
  const Mesh torus = make_torus({.major_segments = 8, .minor_segments = 6});
  const auto edges = mesh_edges(torus.triangles);
  const VertexAdjacency adj = vertex_adjacency(torus.triangles, torus.vertex_count());
  ASSERT_EQ(adj.neighbours.size(), 2 * edges.size());
  for (std::size_t v = 0; v < torus.vertex_count(); ++v) {
    for (std::uint32_t k = adj.offsets[v]; k < adj.offsets[v + 1]; ++k) {
      if (k + 1 < adj.offsets[v + 1]) {
        EXPECT_LT(adj.neighbours[k], adj.neighbours[k + 1]);
      }
      const std::uint32_t u = adj.neighbours[k];
      const auto* begin = adj.neighbours.data() + adj.offsets[u];
      const auto* end = adj.neighbours.data() + adj.offsets[u + 1];
      EXPECT_NE(std::find(begin, end, static_cast<std::uint32_t>(v)), end);
    }
  }
  // A closed torus has V - E + F = 0.
  EXPECT_EQ(static_cast<long>(torus.vertex_count()) - static_cast<long>(edges.size()) +
                static_cast<long>(torus.face_count()),
            0);
}

}  // namespace
}  // namespace deformd
