#include "core/generate.hpp"

#include <gtest/gtest.h>

#include <cmath>
#include <map>

namespace deformd {
namespace {

// Every edge of a closed, consistently oriented manifold is used once in each direction.
void expect_closed_oriented(const Mesh& mesh) {
  std::map<std::pair<std::uint32_t, std::uint32_t>, int> directed;
  for (std::size_t f = 0; f < mesh.face_count(); ++f) {
    for (int k = 0; k < 3; ++k) {
      ++directed[{mesh.triangles[3 * f + k], mesh.triangles[3 * f + (k + 1) % 3]}];
    }
  }
  for (const auto& [edge, count] : directed) {
    EXPECT_EQ(count, 1);
    EXPECT_EQ(directed.count({edge.second, edge.first}), 1u);
  }
}

double signed_volume(const Mesh& mesh) {
  double volume = 0;
  for (std::size_t f = 0; f < mesh.face_count(); ++f) {
    const float* a = &mesh.positions[3 * mesh.triangles[3 * f]];
    const float* b = &mesh.positions[3 * mesh.triangles[3 * f + 1]];
    const float* c = &mesh.positions[3 * mesh.triangles[3 * f + 2]];
    volume += (double(a[0]) * (double(b[1]) * c[2] - double(b[2]) * c[1]) -
               double(a[1]) * (double(b[0]) * c[2] - double(b[2]) * c[0]) +
               double(a[2]) * (double(b[0]) * c[1] - double(b[1]) * c[0])) / 6.0;
  }
  return volume;
}

TEST(Generate, PillarIsClosedWithTheRightVolumeAndCounts) {
  const Mesh pillar = make_square_pillar({.width = 1.0, .height = 4.0, .across = 8, .along = 32});
  expect_closed_oriented(pillar);
  EXPECT_NEAR(signed_volume(pillar), 4.0, 1e-4);
  // Four sides of 9 x 33 lattice points share their vertical edges; caps add 7 x 7 each.
  EXPECT_EQ(pillar.vertex_count(), 4u * 8 * 33 + 2 * 49);
  EXPECT_EQ(pillar.face_count(), 2u * (4 * 8 * 32 + 2 * 64));
}

TEST(Generate, SphereIsClosedOutwardAndOnTheRadius) {
  const Mesh sphere = make_sphere({.radius = 1.5, .subdivisions = 3});
  expect_closed_oriented(sphere);
  EXPECT_EQ(sphere.vertex_count(), 10u * 64 + 2);
  EXPECT_GT(signed_volume(sphere), 0.9 * 4.0 / 3.0 * M_PI * 1.5 * 1.5 * 1.5);
  for (std::size_t i = 0; i < sphere.vertex_count(); ++i) {
    const float* p = &sphere.positions[3 * i];
    EXPECT_NEAR(std::sqrt(p[0] * p[0] + p[1] * p[1] + p[2] * p[2]), 1.5, 1e-5);
  }
}

TEST(Generate, CylinderAndTorusAreClosedAndOutward) {
  const Mesh cylinder = make_cylinder({.radius = 0.5, .height = 2.0, .segments = 24, .rings = 6});
  expect_closed_oriented(cylinder);
  EXPECT_GT(signed_volume(cylinder), 0.95 * M_PI * 0.25 * 2.0);
  const Mesh torus = make_torus({.major_radius = 1.0, .minor_radius = 0.25});
  expect_closed_oriented(torus);
  EXPECT_GT(signed_volume(torus), 0.95 * 2 * M_PI * M_PI * 1.0 * 0.25 * 0.25);
}

TEST(Generate, SubdivisionKeepsTheSurfaceClosedAndQuadruplesFaces) {
  const Mesh pillar = make_square_pillar({.across = 2, .along = 4});
  const Mesh finer = subdivide_midpoint(pillar, 2);
  expect_closed_oriented(finer);
  EXPECT_EQ(finer.face_count(), pillar.face_count() * 16);
  // V - E + F = 2 is kept: each level adds one vertex per edge.
  EXPECT_NEAR(signed_volume(finer), signed_volume(pillar), 1e-4);
  const Mesh big = subdivide_to(pillar, 5000);
  EXPECT_GE(big.vertex_count(), 5000u);
}

TEST(Generate, RejectsBadSizes) {
  EXPECT_THROW(make_square_pillar({.across = 0}), std::invalid_argument);
  EXPECT_THROW(make_sphere({.radius = -1}), std::invalid_argument);
  EXPECT_THROW(make_torus({.major_radius = 0.2, .minor_radius = 0.3}), std::invalid_argument);
  EXPECT_THROW(make_cylinder({.segments = 2}), std::invalid_argument);
}

}  // namespace
}  // namespace deformd
