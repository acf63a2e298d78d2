#include "core/deform.hpp"

#include <gtest/gtest.h>

#include <algorithm>
#include <cmath>
#include <cstdlib>
#include <cstring>
#include <map>
#include <random>
#include <set>
#include <stdexcept>
#include <string>
#include <vector>

#include "core/generate.hpp"
#include "core/mesh.hpp"
#include "core/model.hpp"
#include "core/weights.hpp"
#include "test_meshes.hpp"

namespace deformd {
namespace {

// A mesh's rest positions with control points and weights: what a deformer is built from.
struct DeformSetup {
  std::vector<float> positions;
  ControlPoints points;
  Weights weights;
  double scale = 1;   // bounding-box diagonal
  bool real = false;  // weights from compute_weights (radii mean something)
};

// Hand-built weights: every row has the master point (id local_points) and up to 7 random local
// points, positive weights summing to 1.
DeformSetup synthetic_setup(const Mesh& mesh, std::uint32_t local_points, std::uint32_t seed) {
  DeformSetup setup;
  setup.positions = mesh.positions;
  const Box3 box = bounding_box(mesh);
  setup.scale = box.diagonal();
  std::mt19937 random(seed);
  std::uniform_real_distribution<double> unit(0, 1);
  const std::uint32_t point_count = local_points + 1;
  for (std::uint32_t j = 0; j < point_count; ++j) {
    for (int axis = 0; axis < 3; ++axis) {
      setup.points.positions.push_back(
          float(box.min[axis] + unit(random) * (box.max[axis] - box.min[axis])));
    }
    setup.points.radii.push_back(float(setup.scale));
    setup.points.kinds.push_back(j == local_points ? ControlPointKind::master
                                                   : ControlPointKind::inner);
  }
  Weights& weights = setup.weights;
  weights.vertex_count = std::uint32_t(mesh.vertex_count());
  weights.point_count = point_count;
  weights.row_offsets.push_back(0);
  std::uniform_int_distribution<std::uint32_t> pick(0, local_points - 1);
  for (std::uint32_t i = 0; i < weights.vertex_count; ++i) {
    std::set<std::uint32_t> row;
    const int wanted = 1 + int(random() % 7);
    while (int(row.size()) < wanted) row.insert(pick(random));
    row.insert(local_points);
    std::vector<double> phi;
    for (std::uint32_t j : row) phi.push_back(j == local_points ? 1e-3 : 0.1 + unit(random));
    double total = 0;
    for (double p : phi) total += p;
    std::size_t n = 0;
    for (std::uint32_t j : row) {
      weights.row_points.push_back(j);
      weights.row_weights.push_back(float(phi[n++] / total));
    }
    weights.row_offsets.push_back(std::uint32_t(weights.row_points.size()));
  }
  fill_columns_from_rows(weights);
  return setup;
}

// Real weights: control points and weights from precompute_model with default options.
DeformSetup real_setup(Mesh mesh) {
  DeformationModel model = precompute_model(std::move(mesh));
  DeformSetup setup;
  setup.positions = model.mesh.positions;
  setup.points = std::move(model.points);
  setup.weights = std::move(model.weights);
  setup.scale = bounding_box(model.mesh).diagonal();
  setup.real = true;
  return setup;
}

const DeformSetup& setup_named(const std::string& name) {
  static std::map<std::string, DeformSetup> cache;
  auto found = cache.find(name);
  if (found != cache.end()) return found->second;
  DeformSetup setup;
  if (name == "synthetic_sphere") {
    setup = synthetic_setup(make_sphere({.radius = 1.0, .subdivisions = 3}), 40, 1);
  } else if (name == "synthetic_pillar") {
    setup = synthetic_setup(make_square_pillar(), 64, 2);
  } else if (name == "bunny") {
    setup = real_setup(test::bunny());
  } else if (name == "pillar") {
    setup = real_setup(make_square_pillar());
  } else if (name == "torus") {
    setup = real_setup(make_torus());
  } else {
    throw std::invalid_argument("unknown setup " + name);
  }
  return cache.emplace(name, std::move(setup)).first->second;
}

ControlPointDeformer make_deformer(const DeformSetup& setup) {
  return ControlPointDeformer(setup.positions, setup.points, setup.weights);
}

Vec3f rest_point(const ControlPointDeformer& deformer, std::uint32_t j) {
  const float* p = &deformer.rest_points().positions[3 * j];
  return {p[0], p[1], p[2]};
}

Mat3f rotation(double angle, Vec3d axis) {
  const double length = std::sqrt(axis[0] * axis[0] + axis[1] * axis[1] + axis[2] * axis[2]);
  const double x = axis[0] / length, y = axis[1] / length, z = axis[2] / length;
  const double c = std::cos(angle), s = std::sin(angle), t = 1 - c;
  return {float(t * x * x + c),     float(t * x * y - s * z), float(t * x * z + s * y),
          float(t * x * y + s * z), float(t * y * y + c),     float(t * y * z - s * x),
          float(t * x * z - s * y), float(t * y * z + s * x), float(t * z * z + c)};
}

Vec3f apply(const Mat3f& m, const Vec3f& v) {
  return {m[0] * v[0] + m[1] * v[1] + m[2] * v[2], m[3] * v[0] + m[4] * v[1] + m[5] * v[2],
          m[6] * v[0] + m[7] * v[1] + m[8] * v[2]};
}

double max_difference(const std::vector<float>& a, const std::vector<float>& b) {
  double most = 0;
  for (std::size_t k = 0; k < a.size(); ++k) most = std::max(most, double(std::abs(a[k] - b[k])));
  return most;
}

// eq. (3) for the poses, summed in double straight from the CSR rows of the setup's weights
// (which the deformer does not keep), in the additive form v_i + sum_j w_ij ((M_j - I)(v_i -
// p_j) + (p'_j - p_j)) so that rest poses give v_i exactly: the oracle of update().
std::vector<float> equation_three(const DeformSetup& setup, const std::vector<PointPose>& poses) {
  const Weights& weights = setup.weights;
  std::vector<float> out(3 * std::size_t{weights.vertex_count});
  for (std::uint32_t i = 0; i < weights.vertex_count; ++i) {
    const float* v = &setup.positions[3 * i];
    double sum[3] = {0, 0, 0};
    for (std::uint32_t k = weights.row_offsets[i]; k < weights.row_offsets[i + 1]; ++k) {
      const std::uint32_t j = weights.row_points[k];
      const float* p = &setup.points.positions[3 * j];
      const PointPose& pose = poses[j];
      for (int row = 0; row < 3; ++row) {
        double change = double(pose.position[row]) - p[row];
        for (int column = 0; column < 3; ++column) {
          const double a = double(pose.frame[3 * row + column]) - (row == column ? 1.0 : 0.0);
          change += a * (double(v[column]) - p[column]);
        }
        sum[row] += double(weights.row_weights[k]) * change;
      }
    }
    for (int row = 0; row < 3; ++row) out[3 * i + row] = float(v[row] + sum[row]);
  }
  return out;
}

class DeformTest : public testing::TestWithParam<std::string> {
 protected:
  const DeformSetup& setup() const { return setup_named(GetParam()); }
};

TEST_P(DeformTest, NothingMovedGivesTheRestPositionsExactly) {
  ControlPointDeformer deformer = make_deformer(setup());
  EXPECT_FALSE(deformer.moved());
  EXPECT_EQ(equation_three(setup(), deformer.poses()), setup().positions);

  std::vector<std::uint32_t> touched;
  const PoseChange change{0, {{1, 2, 3}, rotation(0.3, {0, 0, 1})}};
  deformer.update({&change, 1}, std::vector<float>(setup().positions).data(), touched);
  EXPECT_TRUE(deformer.moved());
  deformer.reset_poses();
  EXPECT_FALSE(deformer.moved());
  EXPECT_EQ(equation_three(setup(), deformer.poses()), setup().positions);
}

TEST_P(DeformTest, MovingEveryPointByOneVectorTranslatesTheMesh) {
  ControlPointDeformer deformer = make_deformer(setup());
  const Vec3f shift{0.25f, -0.5f, 0.125f};
  std::vector<PoseChange> changes;
  for (std::uint32_t j = 0; j < deformer.point_count(); ++j) {
    const Vec3f p = rest_point(deformer, j);
    changes.push_back({j, {{p[0] + shift[0], p[1] + shift[1], p[2] + shift[2]}, identity3f}});
  }
  std::vector<float> positions = setup().positions;
  std::vector<std::uint32_t> touched;
  deformer.update(changes, positions.data(), touched);
  EXPECT_EQ(touched.size(), deformer.vertex_count());

  const std::vector<float> full = equation_three(setup(), deformer.poses());
  for (std::size_t i = 0; i < deformer.vertex_count(); ++i) {
    for (int axis = 0; axis < 3; ++axis) {
      const float expected = setup().positions[3 * i + axis] + shift[axis];
      ASSERT_NEAR(full[3 * i + axis], expected, 1e-5) << "vertex " << i;
      ASSERT_NEAR(positions[3 * i + axis], expected, 1e-5) << "vertex " << i;
    }
  }
}

TEST_P(DeformTest, RotatingEveryPointAboutACentreRotatesTheMesh) {
  ControlPointDeformer deformer = make_deformer(setup());
  const Box3 box = bounding_box(setup().positions.data(), deformer.vertex_count());
  const Vec3d c = box.centre();
  const Mat3f turn = rotation(0.7, {1, 2, 3});
  std::vector<PointPose> poses;
  for (std::uint32_t j = 0; j < deformer.point_count(); ++j) {
    const Vec3f p = rest_point(deformer, j);
    const Vec3f r = apply(turn, {float(p[0] - c[0]), float(p[1] - c[1]), float(p[2] - c[2])});
    poses.push_back({{float(c[0] + r[0]), float(c[1] + r[1]), float(c[2] + r[2])}, turn});
  }
  deformer.set_poses(poses);
  const std::vector<float> full = equation_three(setup(), deformer.poses());
  const double tolerance = 1e-4 * setup().scale;
  for (std::size_t i = 0; i < deformer.vertex_count(); ++i) {
    const float* v = &setup().positions[3 * i];
    const Vec3f r = apply(turn, {float(v[0] - c[0]), float(v[1] - c[1]), float(v[2] - c[2])});
    const float expected[3] = {float(c[0] + r[0]), float(c[1] + r[1]), float(c[2] + r[2])};
    ASSERT_LE(test::distance(&full[3 * i], expected), tolerance) << "vertex " << i;
  }
}

TEST_P(DeformTest, MovingOnePointMovesOnlyItsColumnAndNoFartherThanThePoint) {
  ControlPointDeformer deformer = make_deformer(setup());
  const ControlPointDeformer::Columns columns = deformer.columns();
  const float step = float(0.1 * setup().scale);
  for (std::uint32_t j = 0; j < deformer.point_count(); j += 7) {
    deformer.reset_poses();
    std::vector<bool> in_column(deformer.vertex_count(), false);
    for (std::uint32_t k = columns.offsets[j]; k < columns.offsets[j + 1]; ++k) {
      in_column[columns.vertices[k]] = true;
    }
    const Vec3f p = rest_point(deformer, j);
    const PoseChange change{j, {{p[0] + step, p[1] - step, p[2]}, identity3f}};
    std::vector<float> positions = setup().positions;
    std::vector<std::uint32_t> touched;
    deformer.update({&change, 1}, positions.data(), touched);
    const std::vector<float> full = equation_three(setup(), deformer.poses());
    const double moved_by = std::sqrt(2.0) * step;
    for (std::size_t i = 0; i < deformer.vertex_count(); ++i) {
      const float* rest = &setup().positions[3 * i];
      const double moved_full = test::distance(&full[3 * i], rest);
      ASSERT_LE(moved_full, moved_by * (1 + 1e-5)) << "point " << j << " vertex " << i;
      if (!in_column[i]) {
        ASSERT_EQ(moved_full, 0) << "point " << j << " vertex " << i;
        ASSERT_EQ(test::distance(&positions[3 * i], rest), 0) << "point " << j << " vertex " << i;
      } else if (setup().real && moved_full > 0) {
        ASSERT_LE(test::distance(rest, p.data()), deformer.rest_points().radii[j] * (1 + 1e-5))
            << "point " << j << " vertex " << i;
      }
    }
    const std::vector<std::uint32_t> column(columns.vertices.begin() + columns.offsets[j],
                                            columns.vertices.begin() + columns.offsets[j + 1]);
    EXPECT_EQ(touched, column) << "point " << j;
  }
}

TEST_P(DeformTest, IncrementalUpdatesAgreeWithEquationThree) {
  ControlPointDeformer deformer = make_deformer(setup());
  std::vector<float> positions = setup().positions;
  std::mt19937 random(7);
  std::uniform_real_distribution<float> offset(float(-0.05 * setup().scale),
                                               float(0.05 * setup().scale));
  std::uniform_real_distribution<double> angle(-0.5, 0.5);
  std::uniform_int_distribution<std::uint32_t> pick(0, std::uint32_t(deformer.point_count() - 1));
  std::vector<std::uint32_t> touched;
  for (int round = 0; round < 300; ++round) {
    std::vector<PoseChange> changes(1 + random() % 4);
    for (PoseChange& change : changes) {
      change.point = pick(random);
      // Build on the current pose, as a drag would; now and then rotate and scale the frame.
      change.pose = deformer.pose(change.point);
      for (float& x : change.pose.position) x += offset(random);
      if (random() % 4 == 0) {
        change.pose.frame = rotation(angle(random), {1, double(round % 3), 0.5});
        for (float& x : change.pose.frame) x *= float(1 + 0.2 * angle(random));
      }
    }
    if (round % 10 == 0) changes.push_back(changes.front());  // a repeat: both apply, in order
    const std::vector<float> before = positions;
    touched.clear();
    deformer.update(changes, positions.data(), touched);

    const std::set<std::uint32_t> unique(touched.begin(), touched.end());
    ASSERT_EQ(unique.size(), touched.size()) << "round " << round;
    for (std::size_t i = 0; i < deformer.vertex_count(); ++i) {
      if (std::memcmp(&before[3 * i], &positions[3 * i], 3 * sizeof(float)) != 0) {
        ASSERT_TRUE(unique.count(std::uint32_t(i))) << "round " << round << " vertex " << i;
      }
    }
    ASSERT_LE(max_difference(positions, equation_three(setup(), deformer.poses())), 1e-5)
        << "round " << round;
  }
}

TEST_P(DeformTest, OutOfRangeUpdateThrowsAndChangesNothing) {
  ControlPointDeformer deformer = make_deformer(setup());
  const auto count = std::uint32_t(deformer.point_count());
  std::vector<float> positions = setup().positions;
  std::vector<std::uint32_t> touched{42};
  const std::vector<PoseChange> changes{{0, {{1, 1, 1}, identity3f}},
                                        {count, {{1, 1, 1}, identity3f}}};
  EXPECT_THROW(deformer.update(changes, positions.data(), touched), std::out_of_range);
  EXPECT_FALSE(deformer.moved());
  EXPECT_EQ(positions, setup().positions);
  EXPECT_EQ(touched, std::vector<std::uint32_t>{42});
}

INSTANTIATE_TEST_SUITE_P(HandBuiltWeights, DeformTest,
                         testing::Values("synthetic_sphere", "synthetic_pillar"));
INSTANTIATE_TEST_SUITE_P(RealWeights, DeformTest, testing::Values("bunny", "pillar", "torus"));

TEST(DeformConstruction, RejectsSizesThatDisagree) {
  const DeformSetup& setup = setup_named("synthetic_sphere");
  std::vector<float> short_positions(setup.positions.begin(), setup.positions.end() - 3);
  EXPECT_THROW(ControlPointDeformer(short_positions, setup.points, setup.weights),
               std::invalid_argument);
  ControlPoints fewer_points = setup.points;
  fewer_points.radii.pop_back();
  EXPECT_THROW(ControlPointDeformer(setup.positions, fewer_points, setup.weights),
               std::invalid_argument);
  Weights bad_index = setup.weights;
  bad_index.row_points[3] = bad_index.point_count;
  EXPECT_THROW(ControlPointDeformer(setup.positions, setup.points, bad_index),
               std::invalid_argument);
  Weights bad_offsets = setup.weights;
  bad_offsets.column_offsets.pop_back();
  EXPECT_THROW(ControlPointDeformer(setup.positions, setup.points, bad_offsets),
               std::invalid_argument);

  ControlPointDeformer deformer = make_deformer(setup);
  EXPECT_THROW(deformer.set_poses(std::vector<PointPose>(2)), std::invalid_argument);
}

TEST(DeformUpdate, UnchangedPoseTouchesNothing) {
  ControlPointDeformer deformer = make_deformer(setup_named("synthetic_sphere"));
  std::vector<float> positions = deformer.rest_positions();
  std::vector<std::uint32_t> touched;
  const PoseChange same{3, deformer.pose(3)};
  deformer.update({&same, 1}, positions.data(), touched);
  EXPECT_TRUE(touched.empty());
  EXPECT_EQ(positions, deformer.rest_positions());
}

// The master point holds every vertex but must not dilute local control: a vertex near the
// centre of the only local point covering it follows that point almost fully.
TEST(DeformLocality, VertexNearALocalCentreFollowsItNearlyFully) {
  ControlPoints points;
  points.positions = {0, 0, 0, 0, 0, 0};
  points.radii = {1.0f, 10.0f};
  points.kinds = {ControlPointKind::inner, ControlPointKind::master};
  std::vector<float> vertices = {0.0f, 0.0f,  0.0f, 0.1f, 0.0f, 0.0f,
                                 0.0f, 0.25f, 0.0f, 3.0f, 0.0f, 0.0f};
  Weights weights = compute_weights(vertices.data(), 4, points);
  ControlPointDeformer deformer(vertices, points, std::move(weights));
  std::vector<float> positions = vertices;
  std::vector<std::uint32_t> touched;
  const PoseChange lift{0, {.position = {0, 0, 1}}};
  deformer.update({&lift, 1}, positions.data(), touched);
  for (int i = 0; i < 3; ++i) {
    EXPECT_GT(positions[3 * i + 2], 0.999f) << "vertex " << i;
    EXPECT_LE(positions[3 * i + 2], 1.0f) << "vertex " << i;
  }
  EXPECT_EQ(positions[3 * 3 + 2], 0.0f) << "a vertex outside the region stays";
}

}  // namespace
}  // namespace deformd
