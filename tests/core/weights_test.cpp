#include "core/weights.hpp"

#include <gtest/gtest.h>

#include <cmath>
#include <stdexcept>
#include <vector>

#include "core/control_points.hpp"
#include "core/generate.hpp"
#include "test_meshes.hpp"

namespace deformd {
namespace {

/// Checks the invariants of W. `max_master_share` bounds the master's weight at vertices within
/// half the radius of a local point: master_phi / phi(r/2).
void check_invariants(const Mesh& mesh, const WeightOptions& options) {
  const double half = 0.25 / (2 * options.sigma_factor * options.sigma_factor);
  const double phi_at_half = std::exp(-half) * (options.falloff == Falloff::smooth ? 0.5625 : 1.0);
  const double max_master_share = options.master_phi / phi_at_half;
  const ControlPoints points = place_control_points(mesh);
  const Weights w = compute_weights(mesh.positions.data(), mesh.vertex_count(), points, options);
  const std::size_t v_count = mesh.vertex_count(), p_count = points.size();
  ASSERT_EQ(w.vertex_count, v_count);
  ASSERT_EQ(w.point_count, p_count);
  ASSERT_EQ(w.row_offsets.size(), v_count + 1);
  ASSERT_EQ(w.column_offsets.size(), p_count + 1);
  ASSERT_EQ(w.row_offsets.back(), w.nnz());
  ASSERT_EQ(w.column_offsets.back(), w.nnz());
  EXPECT_EQ(w.bytes(), (v_count + p_count + 2 + 4 * w.nnz()) * 4);

  // CSR: rows sum to 1, ascending points, non-negative weights, vertex inside each region.
  std::vector<std::vector<std::pair<std::uint32_t, float>>> from_rows(p_count);
  const std::size_t master = p_count - 1;
  for (std::size_t i = 0; i < v_count; ++i) {
    double sum = 0, master_share = 0;
    bool deep_inside_local = false;
    for (std::uint32_t k = w.row_offsets[i]; k < w.row_offsets[i + 1]; ++k) {
      const std::uint32_t j = w.row_points[k];
      if (k > w.row_offsets[i]) {
        EXPECT_LT(w.row_points[k - 1], j);
      }
      EXPECT_GE(w.row_weights[k], 0.0f);
      const double d = test::distance(&mesh.positions[3 * i], &points.positions[3 * j]);
      EXPECT_LE(d, points.radii[j]);
      if (j == master) master_share = w.row_weights[k];
      if (j != master && d < 0.5 * points.radii[j]) deep_inside_local = true;
      sum += w.row_weights[k];
      from_rows[j].push_back({static_cast<std::uint32_t>(i), w.row_weights[k]});
    }
    ASSERT_NEAR(sum, 1.0, 1e-6) << "vertex " << i;
    EXPECT_GT(master_share, 0.0);
    // The master does not dilute local control.
    if (deep_inside_local) {
      EXPECT_LT(master_share, max_master_share) << "vertex " << i;
    }
  }
  // CSC holds exactly the same entries, ascending by vertex.
  for (std::size_t j = 0; j < p_count; ++j) {
    const std::uint32_t begin = w.column_offsets[j], end = w.column_offsets[j + 1];
    ASSERT_EQ(end - begin, from_rows[j].size()) << "point " << j;
    for (std::uint32_t k = begin; k < end; ++k) {
      EXPECT_EQ(w.column_vertices[k], from_rows[j][k - begin].first);
      EXPECT_EQ(w.column_weights[k], from_rows[j][k - begin].second);
    }
  }
  EXPECT_EQ(w.column_offsets[master + 1] - w.column_offsets[master], v_count);

  // Complete: every vertex strictly inside a region is in that point's column (by brute force).
  for (std::size_t j = 0; j < p_count; ++j) {
    std::vector<bool> listed(v_count, false);
    for (std::uint32_t k = w.column_offsets[j]; k < w.column_offsets[j + 1]; ++k) {
      listed[w.column_vertices[k]] = true;
    }
    for (std::size_t i = 0; i < v_count; ++i) {
      const double d = test::distance(&mesh.positions[3 * i], &points.positions[3 * j]);
      if (d < points.radii[j] * (1 - 1e-9)) {
        ASSERT_TRUE(listed[i]) << "point " << j << " misses vertex " << i;
      }
    }
  }
}

TEST(Weights, DefaultMasterShareIsTinyWhereLocalPointsCover) {
  const WeightOptions defaults;
  const double phi_at_half =
      std::exp(-0.25 / (2 * defaults.sigma_factor * defaults.sigma_factor)) * 0.5625;
  EXPECT_LT(defaults.master_phi / phi_at_half, 1e-3);
}

TEST(Weights, InvariantsOnTheBunny) {
  check_invariants(test::bunny(), {});
  check_invariants(test::bunny(), {.falloff = Falloff::paper});
}

TEST(Weights, InvariantsOnASphere) {
  const Mesh sphere = make_sphere({.radius = 1.0, .subdivisions = 4});
  check_invariants(sphere, {});
  check_invariants(sphere, {.sigma_factor = 0.3, .falloff = Falloff::paper, .master_phi = 1e-3});
}

/// Two local points of radius 1 at x = 0 and x = 1.5 and a master; vertices along the x axis.
struct LineSetup {
  std::vector<float> vertices;
  ControlPoints points;
  LineSetup() {
    for (int k = 0; k <= 3000; ++k) vertices.insert(vertices.end(), {-0.9f + 0.001f * k, 0, 0});
    points.positions = {0, 0, 0, 1.5f, 0, 0, 0.75f, 0, 0};
    points.radii = {1, 1, 10};
    points.kinds = {ControlPointKind::inner, ControlPointKind::inner, ControlPointKind::master};
  }
  /// Weight of point 0 at each vertex (0 where absent).
  std::vector<float> first_point_weights(const WeightOptions& options) const {
    const Weights w = compute_weights(vertices.data(), vertices.size() / 3, points, options);
    std::vector<float> result(w.vertex_count, 0.0f);
    for (std::uint32_t k = w.column_offsets[0]; k < w.column_offsets[1]; ++k) {
      result[w.column_vertices[k]] = w.column_weights[k];
    }
    return result;
  }
};

TEST(Weights, SmoothFalloffFadesToZeroAtTheRadiusThePaperOneSteps) {
  const LineSetup line;
  const std::vector<float> smooth = line.first_point_weights({.falloff = Falloff::smooth});
  const std::vector<float> paper = line.first_point_weights({.falloff = Falloff::paper});
  float smooth_jump = 0, paper_jump = 0;
  for (std::size_t k = 1; k < smooth.size(); ++k) {
    smooth_jump = std::max(smooth_jump, std::abs(smooth[k] - smooth[k - 1]));
    paper_jump = std::max(paper_jump, std::abs(paper[k] - paper[k - 1]));
  }
  EXPECT_LT(smooth_jump, 0.01f);
  EXPECT_GT(paper_jump, 0.1f);
  // Just inside the radius (x = 0.999): almost nothing with smooth, a clear share with paper.
  EXPECT_LT(smooth[1899], 1e-4f);
  EXPECT_GT(paper[1899], 0.1f);
  EXPECT_EQ(smooth[1901], 0.0f);
  // At the point itself (x = 0) it holds almost everything.
  EXPECT_GT(smooth[900], 0.99f);
}

TEST(Weights, AVertexExactlyOnTheRadiusBelongsToTheRegion) {
  // Distances 3, 4 and 5 are exact in float and double: 3-4-5 puts a vertex on the radius.
  const std::vector<float> vertices = {3, 4, 0, 3, 4.0001f, 0, 0, 0, 0};
  ControlPoints points;
  points.positions = {0, 0, 0, 0, 0, 0};
  points.radii = {5, 100};
  points.kinds = {ControlPointKind::inner, ControlPointKind::master};
  const Weights w = compute_weights(vertices.data(), 3, points, {.falloff = Falloff::paper});
  const std::vector<std::uint32_t> first_column(w.column_vertices.begin() + w.column_offsets[0],
                                                w.column_vertices.begin() + w.column_offsets[1]);
  EXPECT_EQ(first_column, (std::vector<std::uint32_t>{0, 2}));
}

TEST(Weights, RejectsBadOptionsAndUncoveredVertices) {
  const LineSetup line;
  const std::size_t n = line.vertices.size() / 3;
  EXPECT_THROW(compute_weights(line.vertices.data(), n, line.points, {.sigma_factor = 0}),
               std::invalid_argument);
  EXPECT_THROW(compute_weights(line.vertices.data(), n, line.points, {.master_phi = 0}),
               std::invalid_argument);
  // A vertex beyond both local regions, with no master to hold it.
  std::vector<float> vertices = line.vertices;
  vertices.insert(vertices.end(), {5, 0, 0});
  ControlPoints no_master = line.points;
  no_master.positions.resize(6);
  no_master.radii.resize(2);
  no_master.kinds.resize(2);
  EXPECT_THROW(compute_weights(vertices.data(), n + 1, no_master), std::invalid_argument);
}


TEST(Weights, TheNonzeroBoundStopsTheWeightsStage) {
  const Mesh mesh = test::bunny();
  const ControlPoints points = place_control_points(mesh);
  const Weights all = compute_weights(mesh.positions.data(), mesh.vertex_count(), points);
  WeightOptions bounded;
  bounded.max_nonzeros = all.nnz();
  EXPECT_EQ(compute_weights(mesh.positions.data(), mesh.vertex_count(), points, bounded).nnz(),
            all.nnz());
  bounded.max_nonzeros = all.nnz() - 1;
  EXPECT_THROW(compute_weights(mesh.positions.data(), mesh.vertex_count(), points, bounded),
               std::length_error);
}

}  // namespace
}  // namespace deformd
