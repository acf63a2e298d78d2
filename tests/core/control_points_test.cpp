#include "core/control_points.hpp"

#include <gtest/gtest.h>

#include <cmath>
#include <limits>
#include <stdexcept>
#include <vector>

#include "core/generate.hpp"
#include "core/inside_test.hpp"
#include "test_meshes.hpp"

namespace deformd {
namespace {

void check_invariants(const Mesh& mesh, const ControlPointOptions& options) {
  PlacementStats stats;
  const ControlPoints points = place_control_points(mesh, options, &stats);
  const std::size_t n = points.size();
  ASSERT_EQ(points.positions.size(), 3 * n);
  ASSERT_EQ(points.kinds.size(), n);

  // Counts and the order of kinds: inner, outer, master last.
  EXPECT_GE(stats.voronoi_vertices, stats.inside_vertices);
  EXPECT_GT(stats.inside_vertices, 0u);
  EXPECT_EQ(points.count(ControlPointKind::inner),
            std::min(options.inner_count, stats.inside_vertices));
  EXPECT_EQ(points.count(ControlPointKind::outer),
            std::min(options.outer_count, mesh.vertex_count()));
  EXPECT_EQ(points.count(ControlPointKind::master), 1u);
  for (std::size_t j = 1; j < n; ++j) EXPECT_LE(points.kinds[j - 1], points.kinds[j]);
  ASSERT_EQ(points.kinds.back(), ControlPointKind::master);

  // The master region holds every vertex.
  const float* master = &points.positions[3 * (n - 1)];
  for (std::size_t i = 0; i < mesh.vertex_count(); ++i) {
    ASSERT_LE(test::distance(master, &mesh.positions[3 * i]), points.radii.back())
        << "vertex " << i;
  }

  // radius_j = radius_factor x distance to the nearest other local point.
  for (std::size_t j = 0; j + 1 < n; ++j) {
    double nearest = std::numeric_limits<double>::infinity();
    for (std::size_t k = 0; k + 1 < n; ++k) {
      const double d = test::distance(&points.positions[3 * j], &points.positions[3 * k]);
      if (k != j && d > 0) nearest = std::min(nearest, d);
    }
    EXPECT_FLOAT_EQ(points.radii[j], static_cast<float>(options.radius_factor * nearest));
  }

  // Outer points lie outside the mesh.
  std::vector<double> outer;
  for (std::size_t j = 0; j < n; ++j) {
    if (points.kinds[j] != ControlPointKind::outer) continue;
    for (int k = 0; k < 3; ++k) outer.push_back(points.positions[3 * j + k]);
  }
  const auto inside = points_inside_mesh(mesh, outer.data(), outer.size() / 3, InsideTest::robust);
  for (std::size_t k = 0; k < inside.size(); ++k) EXPECT_EQ(inside[k], 0) << "outer point " << k;

  // Bit for bit the same on a second run, and without threads.
  ControlPointOptions sequential = options;
  sequential.parallel = false;
  for (const ControlPoints& again :
       {place_control_points(mesh, options), place_control_points(mesh, sequential)}) {
    EXPECT_EQ(again.positions, points.positions);
    EXPECT_EQ(again.radii, points.radii);
    EXPECT_EQ(again.kinds, points.kinds);
  }
}

TEST(ControlPoints, InvariantsOnTheBunny) {
  check_invariants(test::bunny(), {});
}

TEST(ControlPoints, InvariantsOnASphere) {
  check_invariants(make_sphere({.radius = 2.0, .subdivisions = 4}), {});
}

TEST(ControlPoints, InvariantsOnAPillarWithOtherCounts) {
  check_invariants(make_square_pillar({}), {.inner_count = 20, .outer_count = 300});
}

TEST(ControlPoints, InnerPointsOfConvexMeshesLieInside) {
  for (const Mesh& mesh :
       {make_sphere({.radius = 1.0, .subdivisions = 3}), make_square_pillar({})}) {
    const ControlPoints points = place_control_points(mesh);
    std::vector<double> inner;
    for (std::size_t j = 0; j < points.size(); ++j) {
      if (points.kinds[j] != ControlPointKind::inner) continue;
      for (int k = 0; k < 3; ++k) inner.push_back(points.positions[3 * j + k]);
    }
    ASSERT_FALSE(inner.empty());
    const auto inside =
        points_inside_mesh(mesh, inner.data(), inner.size() / 3, InsideTest::robust);
    for (std::size_t k = 0; k < inside.size(); ++k) EXPECT_EQ(inside[k], 1) << "inner point " << k;
  }
}

TEST(ControlPoints, NoInnerPointsSkipsTheVoronoiStage) {
  const Mesh sphere = make_sphere({});
  PlacementStats stats;
  const ControlPoints points =
      place_control_points(sphere, {.inner_count = 0, .outer_count = 50}, &stats);
  EXPECT_EQ(stats.voronoi_vertices, 0u);
  EXPECT_EQ(points.count(ControlPointKind::inner), 0u);
  EXPECT_EQ(points.count(ControlPointKind::outer), 50u);
  EXPECT_EQ(points.size(), 51u);
}

TEST(ControlPoints, RejectsBadOptions) {
  const Mesh sphere = make_sphere({});
  EXPECT_THROW(place_control_points(sphere, {.radius_factor = 0}), std::invalid_argument);
  EXPECT_THROW(place_control_points(sphere, {.outer_offset = -0.1}), std::invalid_argument);
  EXPECT_THROW(place_control_points(sphere, {.inner_count = 0, .outer_count = 0}),
               std::invalid_argument);
  Mesh no_normals = sphere;
  no_normals.normals.clear();
  EXPECT_THROW(place_control_points(no_normals), std::invalid_argument);
}

}  // namespace
}  // namespace deformd
