#include "core/mesh_metrics.hpp"

#include <gtest/gtest.h>

#include <cmath>
#include <limits>
#include <numbers>
#include <stdexcept>
#include <vector>

#include "core/generate.hpp"

namespace deformd {
namespace {

std::vector<float> mapped(const std::vector<float>& p, float scale, float angle) {
  std::vector<float> out(p.size());
  const double c = std::cos(angle), s = std::sin(angle);
  for (std::size_t i = 0; i < p.size(); i += 3) {
    out[i] = static_cast<float>(scale * (c * p[i] - s * p[i + 1]) + 0.5);
    out[i + 1] = static_cast<float>(scale * (s * p[i] + c * p[i + 1]) - 2);
    out[i + 2] = static_cast<float>(scale * p[i + 2] + 1);
  }
  return out;
}

TEST(MeshMetrics, IdentityAndRigidMotionChangeNothing) {
  const Mesh sphere = make_sphere();
  EXPECT_EQ(max_edge_stretch(sphere.positions, sphere.positions, sphere.triangles), 1);
  EXPECT_EQ(max_dihedral_change(sphere.positions, sphere.positions, sphere.triangles), 0);
  const std::vector<float> moved = mapped(sphere.positions, 1, 0.7f);
  EXPECT_NEAR(max_edge_stretch(sphere.positions, moved, sphere.triangles), 1, 1e-5);
  EXPECT_NEAR(max_dihedral_change(sphere.positions, moved, sphere.triangles), 0, 1e-4);
}

TEST(MeshMetrics, UniformScaleStretchesEveryEdgeAndKeepsAngles) {
  const Mesh pillar = make_square_pillar();
  const std::vector<float> grown = mapped(pillar.positions, 2, 0);
  EXPECT_NEAR(max_edge_stretch(pillar.positions, grown, pillar.triangles), 2, 1e-5);
  EXPECT_NEAR(max_edge_stretch(grown, pillar.positions, pillar.triangles), 2, 1e-5);
  EXPECT_NEAR(max_dihedral_change(pillar.positions, grown, pillar.triangles), 0, 1e-4);
}

TEST(MeshMetrics, HingeFoldMeasuresItsAngle) {
  // Two triangles sharing edge 0-1 along x, flat; fold the second about the edge by 60 degrees.
  const std::vector<std::uint32_t> triangles{0, 1, 2, 1, 0, 3};
  const std::vector<float> flat{0, 0, 0, 1, 0, 0, 0.5f, 1, 0, 0.5f, -1, 0};
  const float c = static_cast<float>(std::cos(std::numbers::pi / 3)),
              s = static_cast<float>(std::sin(std::numbers::pi / 3));
  const std::vector<float> folded{0, 0, 0, 1, 0, 0, 0.5f, 1, 0, 0.5f, -c, s};
  EXPECT_NEAR(max_dihedral_change(flat, folded, triangles), std::numbers::pi / 3, 1e-6);
  EXPECT_NEAR(max_edge_stretch(flat, folded, triangles), 1, 1e-6);
  // A boundary-only mesh (one triangle) has no interior edge.
  EXPECT_EQ(max_dihedral_change(flat, folded, {0, 1, 2}), 0);
}

TEST(MeshMetrics, StretchTakesTheWorseOfLongerAndShorter) {
  const std::vector<std::uint32_t> triangles{0, 1, 2};
  const std::vector<float> rest{0, 0, 0, 1, 0, 0, 0, 1, 0};
  std::vector<float> squeezed = rest;
  squeezed[3] = 0.25f;  // edge 0-1 a quarter as long; edge 1-2 from sqrt(2) to sqrt(1.0625)
  EXPECT_NEAR(max_edge_stretch(rest, squeezed, triangles), 4, 1e-6);
  std::vector<float> collapsed = rest;
  collapsed[3] = 0;
  EXPECT_EQ(max_edge_stretch(rest, collapsed, triangles), std::numeric_limits<double>::infinity());
}

TEST(MeshMetrics, MismatchedInputThrows) {
  const std::vector<float> rest{0, 0, 0, 1, 0, 0, 0, 1, 0};
  const std::vector<float> shorter{0, 0, 0, 1, 0, 0};
  EXPECT_THROW(max_edge_stretch(rest, shorter, {0, 1, 2}), std::invalid_argument);
  EXPECT_THROW(max_dihedral_change(rest, rest, {0, 1, 3}), std::invalid_argument);
  EXPECT_THROW(max_edge_stretch(rest, rest, {0, 1}), std::invalid_argument);
}

}  // namespace
}  // namespace deformd
