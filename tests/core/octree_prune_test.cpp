#include "core/octree_prune.hpp"

#include <gtest/gtest.h>

#include <cmath>
#include <limits>
#include <random>
#include <stdexcept>
#include <vector>

#include "core/generate.hpp"

namespace deformd {
namespace {

std::vector<double> random_cube_points(std::size_t n, unsigned seed) {
  std::mt19937 rng(seed);
  std::uniform_real_distribution<double> coordinate(0.0, 1.0);
  std::vector<double> points(3 * n);
  for (double& c : points) c = coordinate(rng);
  return points;
}

/// Largest distance from an input point to its nearest output point.
double coverage_radius(const std::vector<double>& input, const std::vector<double>& output) {
  double worst = 0;
  for (std::size_t i = 0; i < input.size(); i += 3) {
    double best = std::numeric_limits<double>::infinity();
    for (std::size_t k = 0; k < output.size(); k += 3) {
      const double dx = input[i] - output[k], dy = input[i + 1] - output[k + 1],
                   dz = input[i + 2] - output[k + 2];
      best = std::min(best, dx * dx + dy * dy + dz * dz);
    }
    worst = std::max(worst, best);
  }
  return std::sqrt(worst);
}

TEST(OctreePrune, GivesExactlyTheTargetCount) {
  const std::vector<double> points = random_cube_points(20000, 1);
  for (std::size_t target : {1u, 2u, 7u, 8u, 9u, 63u, 64u, 65u, 100u, 1000u, 19999u}) {
    EXPECT_EQ(prune_points_octree(points, target).size(), 3 * target) << "target " << target;
  }
}

TEST(OctreePrune, IsDeterministic) {
  const std::vector<double> points = random_cube_points(50000, 2);
  EXPECT_EQ(prune_points_octree(points, 100), prune_points_octree(points, 100));
}

TEST(OctreePrune, FewerPointsThanTheTargetAreReturnedUnchanged) {
  const std::vector<double> points = random_cube_points(50, 3);
  EXPECT_EQ(prune_points_octree(points, 50), points);
  EXPECT_EQ(prune_points_octree(points, 64), points);
  EXPECT_TRUE(prune_points_octree(points, 0).empty());
  EXPECT_TRUE(prune_points_octree({}, 10).empty());
}

TEST(OctreePrune, OnePointIsTheCentroid) {
  const std::vector<double> points = random_cube_points(1000, 4);
  double sum[3] = {0, 0, 0};
  for (std::size_t i = 0; i < points.size(); ++i) sum[i % 3] += points[i];
  const std::vector<double> one = prune_points_octree(points, 1);
  ASSERT_EQ(one.size(), 3u);
  for (int k = 0; k < 3; ++k) EXPECT_NEAR(one[k], sum[k] / 1000, 1e-12);
}

TEST(OctreePrune, OutputCoversTheInputInAVolume) {
  // Within the diagonal of a level-(L-1) cell, where 8^(L-1) < target: at most
  // 2 sqrt(3) (volume / target)^(1/3) for points filling a cube.
  const std::vector<double> points = random_cube_points(30000, 5);
  for (std::size_t target : {10u, 64u, 100u, 300u}) {
    const std::vector<double> pruned = prune_points_octree(points, target);
    const double spacing = std::cbrt(1.0 / static_cast<double>(target));
    EXPECT_LT(coverage_radius(points, pruned), 2 * std::sqrt(3.0) * spacing) << target;
  }
}

TEST(OctreePrune, OutputCoversTheInputOnASurface) {
  const Mesh sphere = make_sphere({.radius = 1.0, .subdivisions = 5});
  const std::vector<double> points(sphere.positions.begin(), sphere.positions.end());
  for (std::size_t target : {32u, 128u}) {
    const std::vector<double> pruned = prune_points_octree(points, target);
    ASSERT_EQ(pruned.size(), 3 * target);
    // Spacing of `target` points spread evenly over the sphere's area 4 pi.
    const double spacing = std::sqrt(4 * M_PI / static_cast<double>(target));
    EXPECT_LT(coverage_radius(points, pruned), 1.5 * spacing) << target;
  }
}

TEST(OctreePrune, DuplicatePointsMergeIntoCopies) {
  // 200 copies of 10 distinct points: 64 outputs, each one of the 10 points exactly.
  const std::vector<double> distinct = random_cube_points(10, 6);
  std::vector<double> points;
  for (int copy = 0; copy < 200; ++copy)
    points.insert(points.end(), distinct.begin(), distinct.end());
  const std::vector<double> pruned = prune_points_octree(points, 64);
  ASSERT_EQ(pruned.size(), 3u * 64);
  std::vector<int> used(10, 0);
  for (std::size_t k = 0; k < pruned.size(); k += 3) {
    int match = -1;
    for (int d = 0; d < 10; ++d) {
      if (pruned[k] == distinct[3 * d] && pruned[k + 1] == distinct[3 * d + 1] &&
          pruned[k + 2] == distinct[3 * d + 2]) {
        match = d;
      }
    }
    ASSERT_GE(match, 0) << "output " << k / 3 << " is no input point";
    ++used[match];
  }
  for (int d = 0; d < 10; ++d) EXPECT_GT(used[d], 0);
}

TEST(OctreePrune, RejectsBadInput) {
  std::vector<double> points = random_cube_points(10, 7);
  points[4] = std::numeric_limits<double>::quiet_NaN();
  EXPECT_THROW(prune_points_octree(points, 3), std::invalid_argument);
  EXPECT_THROW(prune_points_octree(random_cube_points(10, 7), 3, {.max_depth = 0}),
               std::invalid_argument);
}

}  // namespace
}  // namespace deformd
