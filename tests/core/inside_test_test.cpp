#include "core/inside_test.hpp"

#include <gtest/gtest.h>

#include <algorithm>
#include <cmath>
#include <functional>
#include <numbers>
#include <random>
#include <set>
#include <stdexcept>
#include <vector>

#include "core/generate.hpp"
#include "test_meshes.hpp"

namespace deformd {
namespace {

/// Signed distance-like membership: < 0 inside, > 0 outside, |value| ~ distance to the surface.
using Shape = std::function<double(const double*)>;

std::vector<double> random_points(std::size_t n, const Box3& box, double margin, unsigned seed) {
  std::mt19937 rng(seed);
  std::vector<double> points(3 * n);
  for (std::size_t i = 0; i < n; ++i) {
    for (int k = 0; k < 3; ++k) {
      std::uniform_real_distribution<double> c(box.min[k] - margin, box.max[k] + margin);
      points[3 * i + k] = c(rng);
    }
  }
  return points;
}

struct Agreement {
  std::size_t compared = 0, agreed = 0;
};

/// Compares points_inside_mesh with the analytic shape for points farther than `tolerance`
/// from the surface (the polygonal approximation error).
Agreement compare(const Mesh& mesh, const std::vector<double>& points, const Shape& shape,
                  double tolerance, InsideTest test) {
  const std::size_t n = points.size() / 3;
  const std::vector<std::uint8_t> inside = points_inside_mesh(mesh, points.data(), n, test);
  Agreement result;
  for (std::size_t i = 0; i < n; ++i) {
    const double value = shape(&points[3 * i]);
    if (std::abs(value) <= tolerance) continue;
    ++result.compared;
    if ((value < 0) == (inside[i] == 1)) ++result.agreed;
  }
  return result;
}

double sphere_shape(const double* p) {
  return std::sqrt(p[0] * p[0] + p[1] * p[1] + p[2] * p[2]) - 1.0;
}

double torus_shape(const double* p) {
  const double ring = std::sqrt(p[0] * p[0] + p[1] * p[1]) - 1.0;
  return std::sqrt(ring * ring + p[2] * p[2]) - 0.3;
}

double pillar_shape(const double* p) {
  // Box [-0.5, 0.5]^2 x [0, 4]: max of the slab distances (< 0 strictly inside).
  return std::max({std::abs(p[0]) - 0.5, std::abs(p[1]) - 0.5, std::abs(p[2] - 2.0) - 2.0});
}

TEST(InsideTest, RobustIsExactAwayFromTheSurfaceOfASphere) {
  const Mesh sphere = make_sphere({.radius = 1.0, .subdivisions = 4});
  const auto points = random_points(20000, bounding_box(sphere), 0.3, 1);
  const Agreement a = compare(sphere, points, sphere_shape, 0.01, InsideTest::robust);
  EXPECT_GT(a.compared, 15000u);
  EXPECT_EQ(a.agreed, a.compared);
}

TEST(InsideTest, RobustIsExactAwayFromTheSurfaceOfATorus) {
  const Mesh torus = make_torus({});
  const auto points = random_points(20000, bounding_box(torus), 0.2, 2);
  const Agreement a = compare(torus, points, torus_shape, 0.01, InsideTest::robust);
  EXPECT_GT(a.compared, 15000u);
  EXPECT_EQ(a.agreed, a.compared);
}

TEST(InsideTest, RobustCountsRaysThroughVerticesAndEdgesOnce) {
  const Mesh pillar = make_square_pillar({});
  // Every ray along +x from these points runs through pillar vertices and edges: (y, z) are the
  // mesh's own vertex coordinates (and midpoints between them, on the diagonal edges' lines).
  std::set<float> ys, zs;
  for (std::size_t i = 0; i < pillar.vertex_count(); ++i) {
    ys.insert(pillar.positions[3 * i + 1]);
    zs.insert(pillar.positions[3 * i + 2]);
  }
  std::vector<double> grid_y(ys.begin(), ys.end()), grid_z(zs.begin(), zs.end());
  for (std::size_t k = 0; k + 1 < ys.size(); ++k)
    grid_y.push_back((*std::next(ys.begin(), k) + *std::next(ys.begin(), k + 1)) / 2);
  for (std::size_t k = 0; k + 1 < zs.size(); ++k)
    grid_z.push_back((*std::next(zs.begin(), k) + *std::next(zs.begin(), k + 1)) / 2);
  std::mt19937 rng(3);
  std::uniform_real_distribution<double> x(-1.0, 1.0);
  std::vector<double> points;
  for (double y : grid_y) {
    for (double z : grid_z) {
      for (int k = 0; k < 4; ++k) points.insert(points.end(), {x(rng), y, z});
    }
  }
  // And at x = 0: inside exactly when (y, z) is inside the cross-section.
  for (double y : grid_y) {
    for (double z : grid_z) points.insert(points.end(), {0.0, y, z});
  }
  const Agreement a = compare(pillar, points, pillar_shape, 1e-12, InsideTest::robust);
  EXPECT_GT(a.compared, points.size() / 3 / 2);
  EXPECT_EQ(a.agreed, a.compared);
}

TEST(InsideTest, RobustAgreesWithTheWindingNumberOnTheBunny) {
  const Mesh bunny = test::bunny();
  const auto points = random_points(3000, bounding_box(bunny), 0.5, 4);
  const std::size_t n = points.size() / 3;
  const std::vector<std::uint8_t> inside =
      points_inside_mesh(bunny, points.data(), n, InsideTest::robust);
  std::size_t compared = 0, inside_count = 0;
  for (std::size_t i = 0; i < n; ++i) {
    // Generalised winding number: the solid angles of all triangles seen from the point / 4 pi.
    double winding = 0;
    const double* q = &points[3 * i];
    for (std::size_t f = 0; f < bunny.face_count(); ++f) {
      double v[3][3];
      for (int c = 0; c < 3; ++c) {
        for (int k = 0; k < 3; ++k)
          v[c][k] = bunny.positions[3 * bunny.triangles[3 * f + c] + k] - q[k];
      }
      const double la = std::hypot(v[0][0], v[0][1], v[0][2]),
                   lb = std::hypot(v[1][0], v[1][1], v[1][2]),
                   lc = std::hypot(v[2][0], v[2][1], v[2][2]);
      const double det = v[0][0] * (v[1][1] * v[2][2] - v[1][2] * v[2][1]) -
                         v[0][1] * (v[1][0] * v[2][2] - v[1][2] * v[2][0]) +
                         v[0][2] * (v[1][0] * v[2][1] - v[1][1] * v[2][0]);
      auto dot = [](const double* a, const double* b) {
        return a[0] * b[0] + a[1] * b[1] + a[2] * b[2];
      };
      const double denominator =
          la * lb * lc + dot(v[0], v[1]) * lc + dot(v[1], v[2]) * la + dot(v[2], v[0]) * lb;
      winding += 2 * std::atan2(det, denominator);
    }
    winding /= 4 * std::numbers::pi;
    if (std::abs(winding - std::round(winding)) > 0.1) continue;  // too close to the surface
    ++compared;
    const bool expected = std::round(winding) >= 1;
    inside_count += expected;
    EXPECT_EQ(inside[i] == 1, expected) << "point " << i << " winding " << winding;
  }
  EXPECT_GT(compared, n * 9 / 10);
  EXPECT_GT(inside_count, n / 20);
}

TEST(InsideTest, RobustGivesTheSameAnswersOnASubdividedSurface) {
  // Midpoint subdivision leaves the surface where it is (vertices on the old edges), so every
  // point keeps its answer: the Voronoi vertices the precompute tests, and random points.
  const Mesh bunny = test::bunny();
  std::vector<double> points = random_points(20000, bounding_box(bunny), 0.2, 7);
  for (std::size_t v = 0; v < bunny.vertex_count(); v += 7) {
    for (int k = 0; k < 3; ++k) points.push_back(bunny.positions[3 * v + k] * 0.97);
  }
  const std::size_t n = points.size() / 3;
  const std::vector<std::uint8_t> coarse =
      points_inside_mesh(bunny, points.data(), n, InsideTest::robust);
  const std::size_t inside = static_cast<std::size_t>(std::count(coarse.begin(), coarse.end(), 1));
  EXPECT_GT(inside, n / 20);
  EXPECT_LT(inside, n - n / 20);
  for (int levels = 1; levels <= 2; ++levels) {
    const Mesh fine = subdivide_midpoint(bunny, levels);
    EXPECT_EQ(points_inside_mesh(fine, points.data(), n, InsideTest::robust), coarse) << levels;
  }
}

TEST(InsideTest, RobustIgnoresDegenerateTriangles) {
  // Zero-area triangles (a point, a segment parallel to the ray, a segment across it) added to
  // a closed mesh change no answer: a ray never crosses a triangle of zero projected area.
  const Mesh sphere = make_sphere({.radius = 1.0, .subdivisions = 3});
  auto points = random_points(5000, bounding_box(sphere), 0.3, 8);
  // Points whose rays meet the degenerate triangles' projections exactly.
  for (const double x : {-1.2, -0.6, -0.1, 0.0, 0.2}) {
    for (const double yz : {0.0, 0.125, 0.25, 0.5}) {
      for (const double c : {x, yz, yz}) points.push_back(c);
    }
    for (const double c : {x, 0.0, 0.0}) points.push_back(c);
  }
  const std::size_t n = points.size() / 3;
  const std::vector<std::uint8_t> expected =
      points_inside_mesh(sphere, points.data(), n, InsideTest::robust);
  Mesh degenerate = sphere;
  const std::uint32_t base = static_cast<std::uint32_t>(degenerate.vertex_count());
  for (const float c : {0.0f, 0.0f, 0.0f, 0.5f, 0.0f, 0.0f, 0.0f, 0.5f, 0.5f}) {
    degenerate.positions.push_back(c);
  }
  degenerate.normals.clear();
  for (const std::uint32_t t : {base, base, base, base, base + 1, base, base, base + 2, base + 2}) {
    degenerate.triangles.push_back(t);
  }
  EXPECT_EQ(points_inside_mesh(degenerate, points.data(), n, InsideTest::robust), expected);
}

TEST(InsideTest, PaperHeuristicAgreesOnMostPoints) {
  const Mesh sphere = make_sphere({.radius = 1.0, .subdivisions = 4});
  const auto sphere_points = random_points(20000, bounding_box(sphere), 0.3, 5);
  const Agreement s = compare(sphere, sphere_points, sphere_shape, 0.01, InsideTest::paper);
  EXPECT_GT(s.agreed, s.compared * 95 / 100);

  const Mesh pillar = make_square_pillar({});
  const auto pillar_points = random_points(20000, bounding_box(pillar), 0.3, 6);
  const Agreement p = compare(pillar, pillar_points, pillar_shape, 0.01, InsideTest::paper);
  EXPECT_GT(p.agreed, p.compared * 95 / 100);
}

TEST(InsideTest, NoPointsGiveAnEmptyResult) {
  const Mesh sphere = make_sphere({});
  EXPECT_TRUE(points_inside_mesh(sphere, nullptr, 0, InsideTest::robust).empty());
  EXPECT_TRUE(points_inside_mesh(sphere, nullptr, 0, InsideTest::paper).empty());
}

TEST(InsideTest, PaperHeuristicRefusesAMeshWithoutNormals) {
  Mesh sphere = make_sphere({});
  ASSERT_EQ(sphere.normals.size(), sphere.positions.size());
  const double centre[3] = {0, 0, 0};
  EXPECT_EQ(points_inside_mesh(sphere, centre, 1, InsideTest::paper), std::vector<std::uint8_t>{1});
  sphere.normals.clear();
  EXPECT_THROW(points_inside_mesh(sphere, centre, 1, InsideTest::paper), std::invalid_argument);
  sphere.normals.resize(sphere.positions.size() - 3);
  EXPECT_THROW(points_inside_mesh(sphere, centre, 1, InsideTest::paper), std::invalid_argument);
  // The robust test does not read normals.
  EXPECT_EQ(points_inside_mesh(sphere, centre, 1, InsideTest::robust),
            std::vector<std::uint8_t>{1});
}

}  // namespace
}  // namespace deformd
