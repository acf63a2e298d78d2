#include "core/voronoi.hpp"

#include <gtest/gtest.h>

#include <algorithm>
#include <cmath>
#include <random>
#include <vector>

#include "core/generate.hpp"
#include "core/inside_test.hpp"

namespace deformd {
namespace {

std::vector<float> random_points(std::size_t n, unsigned seed) {
  std::mt19937 rng(seed);
  std::uniform_real_distribution<float> coordinate(-1.0f, 1.0f);
  std::vector<float> points(3 * n);
  for (float& c : points) c = coordinate(rng);
  return points;
}

double distance(const double* a, const float* b) {
  const double dx = a[0] - b[0], dy = a[1] - b[1], dz = a[2] - b[2];
  return std::sqrt(dx * dx + dy * dy + dz * dz);
}

TEST(Voronoi, VerticesAreEquidistantToFourPointsWithNoneCloser) {
  const std::size_t n = 300;
  const std::vector<float> points = random_points(n, 7);
  const std::vector<double> vertices = voronoi_vertices(points.data(), n);
  const std::size_t count = vertices.size() / 3;
  // A 3D Delaunay triangulation of n random points has about 6.5 n cells.
  ASSERT_GT(count, 4 * n);
  for (std::size_t k = 0; k < count; ++k) {
    std::vector<double> distances(n);
    for (std::size_t i = 0; i < n; ++i) distances[i] = distance(&vertices[3 * k], &points[3 * i]);
    std::partial_sort(distances.begin(), distances.begin() + 4, distances.end());
    // The empty-sphere property: the four points of the cell are the nearest, and at one distance.
    EXPECT_NEAR(distances[3], distances[0], 1e-9 * (1 + distances[0])) << "vertex " << k;
  }
}

TEST(Voronoi, ParallelSequentialAndPermutedInputsGiveTheSameBits) {
  const std::size_t n = 2000;
  std::vector<float> points = random_points(n, 11);
  const std::vector<double> parallel = voronoi_vertices(points.data(), n, {.parallel = true});
  const std::vector<double> again = voronoi_vertices(points.data(), n, {.parallel = true});
  const std::vector<double> sequential = voronoi_vertices(points.data(), n, {.parallel = false});
  EXPECT_EQ(parallel, again);
  EXPECT_EQ(parallel, sequential);

  // Reversed point order, and every point twice: the same Voronoi vertices in the same order.
  std::vector<float> shuffled;
  for (std::size_t i = n; i-- > 0;) {
    for (int copy = 0; copy < 2; ++copy) {
      shuffled.insert(shuffled.end(), &points[3 * i], &points[3 * i + 3]);
    }
  }
  EXPECT_EQ(voronoi_vertices(shuffled.data(), 2 * n), parallel);
}

TEST(Voronoi, DegenerateInputsGiveNone) {
  EXPECT_TRUE(voronoi_vertices(nullptr, 0).empty());
  const std::vector<float> three = random_points(3, 1);
  EXPECT_TRUE(voronoi_vertices(three.data(), 3).empty());
  // Many points on the plane z = 0, and four copies of one point.
  std::vector<float> planar = random_points(100, 2);
  for (std::size_t i = 0; i < 100; ++i) planar[3 * i + 2] = 0.0f;
  EXPECT_TRUE(voronoi_vertices(planar.data(), 100).empty());
  const std::vector<float> same = {1, 2, 3, 1, 2, 3, 1, 2, 3, 1, 2, 3};
  EXPECT_TRUE(voronoi_vertices(same.data(), 4).empty());
}

TEST(Voronoi, VerticesOfASphereThatTestInsideLieInsideTheSphere) {
  const Mesh sphere = make_sphere({.radius = 1.0, .subdivisions = 3});
  const std::vector<double> vertices =
      voronoi_vertices(sphere.positions.data(), sphere.vertex_count());
  const std::size_t count = vertices.size() / 3;
  const std::vector<std::uint8_t> inside =
      points_inside_mesh(sphere, vertices.data(), count, InsideTest::robust);
  std::size_t inside_count = 0;
  for (std::size_t k = 0; k < count; ++k) {
    if (!inside[k]) continue;
    ++inside_count;
    const double* p = &vertices[3 * k];
    EXPECT_LT(std::sqrt(p[0] * p[0] + p[1] * p[1] + p[2] * p[2]), 1.0);
  }
  EXPECT_GT(inside_count, sphere.vertex_count());
}

TEST(Voronoi, VerticesOfACubeThatTestInsideLieInsideTheCube) {
  const Mesh cube = make_square_pillar({.width = 1.0, .height = 1.0, .across = 6, .along = 6});
  const std::vector<double> vertices = voronoi_vertices(cube.positions.data(), cube.vertex_count());
  const std::size_t count = vertices.size() / 3;
  const std::vector<std::uint8_t> inside =
      points_inside_mesh(cube, vertices.data(), count, InsideTest::robust);
  std::size_t inside_count = 0;
  for (std::size_t k = 0; k < count; ++k) {
    if (!inside[k]) continue;
    ++inside_count;
    const double* p = &vertices[3 * k];
    EXPECT_LE(std::abs(p[0]), 0.5);
    EXPECT_LE(std::abs(p[1]), 0.5);
    EXPECT_GE(p[2], 0.0);
    EXPECT_LE(p[2], 1.0);
  }
  EXPECT_GT(inside_count, 0u);
}

}  // namespace
}  // namespace deformd
