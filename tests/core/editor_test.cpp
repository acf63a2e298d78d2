#include "core/editor.hpp"

#include <gtest/gtest.h>

#include <algorithm>
#include <array>
#include <cmath>
#include <cstring>
#include <limits>
#include <memory>
#include <optional>
#include <random>
#include <set>
#include <stdexcept>
#include <string>
#include <string_view>
#include <vector>

#include "core/generate.hpp"
#include "test_meshes.hpp"

namespace deformd {
namespace {

/// The paper's square pillar (1 x 1 x 4, z up) with hand-made control points: `rings` inner
/// points on the axis, one outer point beside each, and the master; weights by a Gaussian of
/// the distance, cut at each point's radius, master phi 1e-4, normalised (rows sum to 1).
DeformationModel pillar_model(int rings = 5, const PillarOptions& pillar = {}) {
  DeformationModel model;
  model.mesh = make_square_pillar(pillar);
  ControlPoints& points = model.points;
  for (int i = 0; i < rings; ++i) {
    points.positions.insert(points.positions.end(), {0.0f, 0.0f, 0.4f + 0.8f * i});
    points.radii.push_back(1.2f);
    points.kinds.push_back(ControlPointKind::inner);
  }
  for (int i = 0; i < rings; ++i) {
    points.positions.insert(points.positions.end(), {0.9f, 0.0f, 0.4f + 0.8f * i});
    points.radii.push_back(1.0f);
    points.kinds.push_back(ControlPointKind::outer);
  }
  points.positions.insert(points.positions.end(), {0.0f, 0.0f, 2.0f});
  points.radii.push_back(10.0f);
  points.kinds.push_back(ControlPointKind::master);

  const std::size_t n = points.size();
  const std::size_t vertex_count = model.mesh.vertex_count();
  Weights& w = model.weights;
  w.vertex_count = static_cast<std::uint32_t>(vertex_count);
  w.point_count = static_cast<std::uint32_t>(n);
  w.row_offsets.push_back(0);
  std::vector<std::vector<std::pair<std::uint32_t, float>>> columns(n);
  for (std::uint32_t v = 0; v < vertex_count; ++v) {
    const float* p = &model.mesh.positions[3 * v];
    std::vector<std::pair<std::uint32_t, double>> row;
    double sum = 0;
    for (std::uint32_t j = 0; j < n; ++j) {
      const float* c = &points.positions[3 * j];
      const double d = std::hypot(p[0] - c[0], p[1] - c[1], p[2] - c[2]);
      if (d > points.radii[j]) continue;
      const double sigma = 0.5 * points.radii[j];
      const double phi = points.kinds[j] == ControlPointKind::master
                             ? 1e-4
                             : std::exp(-d * d / (2 * sigma * sigma));
      row.emplace_back(j, phi);
      sum += phi;
    }
    for (const auto& [j, phi] : row) {
      w.row_points.push_back(j);
      w.row_weights.push_back(static_cast<float>(phi / sum));
      columns[j].emplace_back(v, static_cast<float>(phi / sum));
    }
    w.row_offsets.push_back(static_cast<std::uint32_t>(w.row_points.size()));
  }
  w.column_offsets.push_back(0);
  for (const auto& column : columns) {
    for (const auto& [v, weight] : column) {
      w.column_vertices.push_back(v);
      w.column_weights.push_back(weight);
    }
    w.column_offsets.push_back(static_cast<std::uint32_t>(w.column_vertices.size()));
  }
  return model;
}

constexpr std::uint32_t master_point = 10;  // pillar_model(5): 5 inner, 5 outer, then master

Command move_by(std::uint32_t id, Vec3d by, std::optional<std::string> gesture = {}) {
  return Command{MoveCommand{{PointMove{id, true, by}}}, std::move(gesture)};
}
Command move_to(std::uint32_t id, Vec3d to, std::optional<std::string> gesture = {}) {
  return Command{MoveCommand{{PointMove{id, false, to}}}, std::move(gesture)};
}
Command rotate(std::uint32_t id, Vec3d axis, double angle) {
  return Command{RotateCommand{{id}, axis, angle, std::nullopt}, {}};
}
Command scale(std::uint32_t id, Vec3d factors) {
  return Command{ScaleCommand{{id}, factors, std::nullopt}, {}};
}
Command rotate_points(std::vector<std::uint32_t> points, Vec3d axis, double angle,
                      std::optional<Vec3d> pivot, std::optional<std::string> gesture = {}) {
  return Command{RotateCommand{std::move(points), axis, angle, pivot}, std::move(gesture)};
}
Command scale_points(std::vector<std::uint32_t> points, Vec3d factors, std::optional<Vec3d> pivot,
                     std::optional<std::string> gesture = {}) {
  return Command{ScaleCommand{std::move(points), factors, pivot}, std::move(gesture)};
}
Command twist(Vec3d from, Vec3d to, double angle, std::optional<std::string> gesture = {},
              TwistOptions options = {}) {
  options.end_angle = angle;
  return Command{TwistCommand{TwistAxis{from, to}, options}, std::move(gesture)};
}
Command undo() {
  return Command{UndoCommand{}, {}};
}
Command redo() {
  return Command{RedoCommand{}, {}};
}
Command reset() {
  return Command{ResetCommand{}, {}};
}

bool same_bits(const std::vector<float>& a, const std::vector<float>& b) {
  return a.size() == b.size() && std::memcmp(a.data(), b.data(), a.size() * sizeof(float)) == 0;
}

/// Positions and every pose, for exact comparison.
struct Snapshot {
  std::vector<float> positions;
  std::vector<float> poses;
};

Snapshot snapshot(const MeshEditor& editor) {
  Snapshot s{editor.positions(), {}};
  for (std::uint32_t j = 0; j < editor.control_points().size(); ++j) {
    const PointPose& pose = editor.pose(j);
    s.poses.insert(s.poses.end(), pose.position.begin(), pose.position.end());
    s.poses.insert(s.poses.end(), pose.frame.begin(), pose.frame.end());
  }
  return s;
}

void expect_same(const Snapshot& a, const Snapshot& b, const std::string& what) {
  EXPECT_TRUE(same_bits(a.positions, b.positions)) << what << ": positions differ";
  EXPECT_TRUE(same_bits(a.poses, b.poses)) << what << ": poses differ";
}

/// Every vertex whose position differs between `before` and `after` is listed; none twice.
void expect_changed_covers(const EditResult& result, const std::vector<float>& before,
                           const std::vector<float>& after, const std::string& what) {
  if (result.all_changed) return;
  std::vector<char> listed(before.size() / 3, 0);
  for (const std::uint32_t v : result.changed) {
    ASSERT_LT(v, listed.size()) << what;
    EXPECT_FALSE(listed[v]) << what << ": vertex " << v << " listed twice";
    listed[v] = 1;
  }
  for (std::size_t v = 0; v < listed.size(); ++v) {
    if (listed[v]) continue;
    EXPECT_EQ(std::memcmp(&before[3 * v], &after[3 * v], 3 * sizeof(float)), 0)
        << what << ": vertex " << v << " moved but is not in changed";
  }
}

/// A mix of every kind of edit, each touching part of the pillar.
std::vector<Command> mixed_commands() {
  return {
      move_by(0, {0.1, 0, 0}),
      rotate(2, {0, 0, 1}, 0.4),
      twist({0, 0, 0.5}, {0, 0, 3.5}, 1.2),
      Command{MoveCommand{{PointMove{4, false, {0.2, 0.1, 3.5}}, PointMove{6, true, {0, 0.3, 0}},
                           PointMove{4, true, {0, 0, 0.1}}}},
              {}},
      scale(3, {1.5, 1, 0.8}),
      twist({0, 0, 2}, {0, 0, 4.5}, -0.7),
      scale(1, {2, 2, 2}),
      move_by(master_point, {0.05, -0.05, 0.02}),
      rotate(7, {1, 1, 0}, -0.9),
  };
}

TEST(MeshEditor, StartsAtRest) {
  const DeformationModel model = pillar_model();
  MeshEditor editor(model);
  EXPECT_TRUE(same_bits(editor.positions(), model.mesh.positions));
  EXPECT_EQ(editor.revision(), 0u);
  EXPECT_FALSE(editor.can_undo());
  EXPECT_FALSE(editor.can_redo());
  EXPECT_EQ(editor.control_points().size(), 11u);
  EXPECT_EQ(editor.rest_mesh().vertex_count(), model.mesh.vertex_count());
}

TEST(MeshEditor, UndoRestoresEveryStepExactlyAndRedoReplays) {
  MeshEditor editor(pillar_model());
  std::vector<Snapshot> states{snapshot(editor)};
  for (const Command& command : mixed_commands()) {
    const std::vector<float> before = editor.positions();
    const EditResult result = editor.apply(command);
    expect_changed_covers(result, before, editor.positions(), "apply");
    EXPECT_EQ(result.revision, editor.revision());
    states.push_back(snapshot(editor));
  }
  EXPECT_FALSE(same_bits(states.front().positions, states.back().positions));
  for (std::size_t i = states.size() - 1; i > 0; --i) {
    const std::vector<float> before = editor.positions();
    const EditResult result = editor.apply(undo());
    expect_changed_covers(result, before, editor.positions(), "undo");
    expect_same(snapshot(editor), states[i - 1], "undo to step " + std::to_string(i - 1));
  }
  EXPECT_FALSE(editor.can_undo());
  for (std::size_t i = 1; i < states.size(); ++i) {
    const std::vector<float> before = editor.positions();
    const EditResult result = editor.apply(redo());
    expect_changed_covers(result, before, editor.positions(), "redo");
    expect_same(snapshot(editor), states[i], "redo to step " + std::to_string(i));
  }
  EXPECT_FALSE(editor.can_redo());
}

TEST(MeshEditor, MoveRotateScaleSetThePoses) {
  MeshEditor editor(pillar_model());
  const Vec3f rest = editor.pose(0).position;
  editor.apply(move_by(0, {0.25, 0, -0.5}));
  EXPECT_FLOAT_EQ(editor.pose(0).position[0], rest[0] + 0.25f);
  EXPECT_FLOAT_EQ(editor.pose(0).position[2], rest[2] - 0.5f);
  editor.apply(move_to(0, {1, 2, 3}));
  EXPECT_EQ(editor.pose(0).position, (Vec3f{1, 2, 3}));

  editor.apply(rotate(1, {0, 0, 2}, M_PI / 2));  // the axis need not be unit
  const Mat3f& r = editor.pose(1).frame;
  const Mat3f quarter_turn{0, -1, 0, 1, 0, 0, 0, 0, 1};
  for (int k = 0; k < 9; ++k) EXPECT_NEAR(r[k], quarter_turn[k], 1e-6) << k;
  editor.apply(scale(1, {2, 3, 4}));  // diag(f) * M
  const Mat3f expected{0, -2, 0, 3, 0, 0, 0, 0, 4};
  for (int k = 0; k < 9; ++k) EXPECT_NEAR(editor.pose(1).frame[k], expected[k], 1e-6) << k;
  const float* rest_position = &editor.control_points().positions[3];
  EXPECT_EQ(editor.pose(1).position, (Vec3f{rest_position[0], rest_position[1], rest_position[2]}))
      << "rotate and scale keep the point where it is";
}

TEST(MeshEditor, MovingEveryPointTranslatesTheMesh) {
  const DeformationModel model = pillar_model();
  MeshEditor editor(model);
  MoveCommand all;
  for (std::uint32_t j = 0; j < model.points.size(); ++j) {
    all.points.push_back(PointMove{j, true, {0.5, -0.25, 1}});
  }
  editor.apply(Command{all, {}});
  for (std::size_t i = 0; i < model.mesh.positions.size(); ++i) {
    const double d = i % 3 == 0 ? 0.5 : i % 3 == 1 ? -0.25 : 1;
    EXPECT_NEAR(editor.positions()[i], model.mesh.positions[i] + d, 1e-5) << i;
  }
}

/// Row-major rotation by `angle` radians about `axis` (any length), in double:
/// R = cos I + sin [u]x + (1 - cos) u u^T for the unit u along the axis.
std::array<double, 9> rotation_about(const Vec3d& axis, double angle) {
  const double length = std::sqrt(axis[0] * axis[0] + axis[1] * axis[1] + axis[2] * axis[2]);
  const double x = axis[0] / length, y = axis[1] / length, z = axis[2] / length;
  const double c = std::cos(angle), s = std::sin(angle);
  const std::array<double, 9> cross{0, -z, y, z, 0, -x, -y, x, 0};
  const std::array<double, 3> u{x, y, z};
  std::array<double, 9> r{};
  for (int i = 0; i < 3; ++i) {
    for (int j = 0; j < 3; ++j) {
      r[3 * i + j] = (i == j ? c : 0) + s * cross[3 * i + j] + (1 - c) * u[i] * u[j];
    }
  }
  return r;
}

std::array<double, 9> diagonal(const Vec3d& f) {
  return {f[0], 0, 0, 0, f[1], 0, 0, 0, f[2]};
}

/// c + A (p - c) for the 3 floats at p, in double.
Vec3d map_about(const std::array<double, 9>& a, const Vec3d& c, const float* p) {
  Vec3d out{};
  for (int r = 0; r < 3; ++r) {
    out[r] = c[r];
    for (int k = 0; k < 3; ++k) out[r] += a[3 * r + k] * (double(p[k]) - c[k]);
  }
  return out;
}

/// The bunny with control points and weights from precompute_model (default options), made once.
const DeformationModel& bunny_model() {
  static const DeformationModel model = precompute_model(test::bunny());
  return model;
}

/// The diagonal of the box around 3*V floats.
double box_diagonal(const std::vector<float>& positions) {
  Vec3d lo{INFINITY, INFINITY, INFINITY}, hi{-INFINITY, -INFINITY, -INFINITY};
  for (std::size_t i = 0; i < positions.size(); ++i) {
    lo[i % 3] = std::min(lo[i % 3], double(positions[i]));
    hi[i % 3] = std::max(hi[i % 3], double(positions[i]));
  }
  return std::hypot(hi[0] - lo[0], hi[1] - lo[1], hi[2] - lo[2]);
}

// Rows of W sum to 1 (eq. 3: v' = sum_j w_ij (p'_j + M_j (v_i - p_j))), so turning every
// control point about c (p'_j <- c + R (p'_j - c), M_j <- R M_j) gives v' <- c + R (v' - c):
// the whole mesh turns rigidly, from rest or from any pose; likewise a scale about c.
TEST(MeshEditor, TurningOrScalingEveryPointAboutAPivotMovesTheMeshRigidly) {
  const DeformationModel& model = bunny_model();
  const double size = box_diagonal(model.mesh.positions);
  std::vector<std::uint32_t> all(model.points.size());
  for (std::uint32_t j = 0; j < all.size(); ++j) all[j] = j;
  const Vec3d pivot{0.3 * size, -0.1 * size, 0.2 * size};
  const Vec3d axis{0.3, 1, -0.5}, factors{1.3, 0.8, 1.1};
  const double angle = 0.7;
  // The largest distance of a vertex of `after` from c + A (v - c) for v of `before`, and the
  // largest distance a vertex moved.
  const auto check = [&](const std::vector<float>& before, const std::vector<float>& after,
                         const std::array<double, 9>& a, const std::string& what) {
    double worst = 0, moved = 0;
    for (std::size_t v = 0; v < before.size() / 3; ++v) {
      const Vec3d want = map_about(a, pivot, &before[3 * v]);
      const float want_f[3] = {float(want[0]), float(want[1]), float(want[2])};
      worst = std::max(worst, test::distance(&after[3 * v], want_f));
      moved = std::max(moved, test::distance(&after[3 * v], &before[3 * v]));
    }
    EXPECT_LE(worst, 1e-5 * size) << what;
    EXPECT_GT(moved, 0.1 * size) << what << ": the test moved nothing";
  };
  for (const bool posed_first : {false, true}) {
    const std::string when = posed_first ? "after other edits" : "from rest";
    MeshEditor editor(model);
    if (posed_first) {
      // A deformation that is not rigid: one point moved, another turned, a third scaled.
      editor.apply(move_by(3, {0.05 * size, 0.02 * size, 0}));
      editor.apply(rotate(5, {1, 0, 0}, 0.4));
      editor.apply(scale(7, {1.2, 1, 0.9}));
      double bent = 0;
      for (std::size_t v = 0; v < model.mesh.vertex_count(); ++v) {
        bent = std::max(bent,
                        test::distance(&editor.positions()[3 * v], &model.mesh.positions[3 * v]));
      }
      ASSERT_GT(bent, 1e-3 * size) << "the prior edits changed nothing";
    }
    std::vector<float> before = editor.positions();
    editor.apply(rotate_points(all, axis, angle, pivot));
    check(before, editor.positions(), rotation_about(axis, angle), "rotate " + when);
    before = editor.positions();
    editor.apply(scale_points(all, factors, pivot));
    check(before, editor.positions(), diagonal(factors), "scale " + when);
  }
}

// Each named point's pose is its own function of its old pose (the double formula, rounded to
// float once): the same, bit for bit, as one single-point command per point; the others keep
// theirs. All of it is one revision and one history entry.
TEST(MeshEditor, RotateAndScaleOfSeveralPointsAboutAPivotAreOneEdit) {
  const DeformationModel model = pillar_model();
  const std::vector<std::uint32_t> points{7, 1, 4, master_point};
  const Vec3d pivot{0.25, -0.5, 1.5}, axis{1, 2, 2}, factors{1.5, 0.75, 1.25};
  const double angle = 0.6;
  const auto prelude = [&](MeshEditor& editor) {
    editor.apply(move_by(4, {0.1, 0.2, 0}));
    editor.apply(rotate(7, {0, 1, 0}, 0.3));
  };
  for (const bool scaling : {false, true}) {
    for (const bool with_pivot : {true, false}) {
      const std::string what =
          std::string(scaling ? "scale" : "rotate") + (with_pivot ? " about a pivot" : " in place");
      const std::optional<Vec3d> c = with_pivot ? std::optional<Vec3d>(pivot) : std::nullopt;
      const std::array<double, 9> a = scaling ? diagonal(factors) : rotation_about(axis, angle);
      const auto command = [&](std::vector<std::uint32_t> which) {
        return scaling ? scale_points(std::move(which), factors, c)
                       : rotate_points(std::move(which), axis, angle, c);
      };
      MeshEditor editor(model);
      prelude(editor);
      const Snapshot before = snapshot(editor);
      std::vector<PointPose> old;
      for (std::uint32_t j = 0; j < model.points.size(); ++j) old.push_back(editor.pose(j));
      const std::uint64_t revision = editor.revision();

      const std::vector<float> positions_before = editor.positions();
      const EditResult result = editor.apply(command(points));
      EXPECT_EQ(result.revision, revision + 1) << what;
      expect_changed_covers(result, positions_before, editor.positions(), what);
      for (std::uint32_t j = 0; j < model.points.size(); ++j) {
        const PointPose& pose = editor.pose(j);
        if (std::find(points.begin(), points.end(), j) == points.end()) {
          EXPECT_EQ(pose, old[j]) << what << ": point " << j << " was not named";
          continue;
        }
        const Vec3d want = c ? map_about(a, *c, old[j].position.data())
                             : Vec3d{old[j].position[0], old[j].position[1], old[j].position[2]};
        for (int k = 0; k < 3; ++k) {
          EXPECT_EQ(pose.position[k], static_cast<float>(want[k])) << what << ": point " << j;
        }
        for (int r = 0; r < 3; ++r) {
          for (int k = 0; k < 3; ++k) {
            double sum = 0;
            for (int m = 0; m < 3; ++m) sum += a[3 * r + m] * double(old[j].frame[3 * m + k]);
            EXPECT_NEAR(pose.frame[3 * r + k], sum, 1e-6) << what << ": point " << j;
          }
        }
      }
      const Snapshot after = snapshot(editor);

      MeshEditor one_by_one(model);
      prelude(one_by_one);
      for (const std::uint32_t j : points) one_by_one.apply(command({j}));
      for (std::uint32_t j = 0; j < model.points.size(); ++j) {
        EXPECT_EQ(one_by_one.pose(j), editor.pose(j)) << what << ": point " << j;
      }
      for (std::size_t i = 0; i < after.positions.size(); ++i) {
        EXPECT_NEAR(one_by_one.positions()[i], after.positions[i], 1e-5) << what << " " << i;
      }

      editor.apply(undo());
      expect_same(snapshot(editor), before, what + ": one undo");
      editor.apply(redo());
      expect_same(snapshot(editor), after, what + ": one redo");
      editor.apply(undo());
      editor.apply(undo());
      editor.apply(undo());
      EXPECT_FALSE(editor.can_undo()) << what << ": the command was more than one entry";
    }
  }
}

TEST(MeshEditor, GestureOfFiftyDragsIsOneEntry) {
  const DeformationModel model = pillar_model();
  MeshEditor editor(model);
  for (int i = 0; i < 50; ++i) {
    const EditResult result = editor.apply(move_by(3, {0.01, 0.002 * i, 0}, "drag-1"));
    EXPECT_EQ(result.revision, static_cast<std::uint64_t>(i + 1));
  }
  EXPECT_FALSE(same_bits(editor.positions(), model.mesh.positions));
  const Snapshot dragged = snapshot(editor);
  editor.apply(undo());
  EXPECT_TRUE(same_bits(editor.positions(), model.mesh.positions));
  EXPECT_FALSE(editor.can_undo()) << "the 50 drags must be one entry";
  editor.apply(redo());
  expect_same(snapshot(editor), dragged, "redo of the drag");
}

TEST(MeshEditor, GestureEndsOnOtherIdPlainCommandAndEndGesture) {
  const DeformationModel model = pillar_model();
  MeshEditor editor(model);
  editor.apply(move_by(3, {0.1, 0, 0}, "a"));
  editor.apply(move_by(3, {0.1, 0, 0}, "a"));
  const Snapshot after_a = snapshot(editor);
  editor.apply(move_by(3, {0.1, 0, 0}, "b"));
  const Snapshot after_b = snapshot(editor);
  editor.apply(move_by(2, {0, 0.1, 0}));
  editor.apply(move_by(2, {0, 0.1, 0}, "b"));  // "b" was closed by the plain move
  editor.end_gesture();
  editor.apply(move_by(2, {0, 0.1, 0}, "b"));  // ... and by end_gesture()

  for (int i = 0; i < 3; ++i) editor.apply(undo());
  expect_same(snapshot(editor), after_b, "three undos");
  editor.apply(undo());
  expect_same(snapshot(editor), after_a, "four undos");
  editor.apply(undo());
  EXPECT_TRUE(same_bits(editor.positions(), model.mesh.positions));
  EXPECT_FALSE(editor.can_undo());
}

TEST(MeshEditor, TwistScrubEndsAtTheSingleTwistAndIsOneEntry) {
  const DeformationModel model = pillar_model();
  for (const bool paper : {false, true}) {
    TwistOptions options;
    if (paper) {
      options.region.mode = TwistRegionMode::paper;
      options.region.paper_distance = 0.8;
    }
    MeshEditor single(model);
    single.apply(twist({0, 0, 0.5}, {0, 0, 3.5}, 1.5, {}, options));
    ASSERT_FALSE(same_bits(single.positions(), model.mesh.positions)) << "paper " << paper;

    MeshEditor scrub(model);
    std::size_t region_size = 0;
    for (int i = 1; i <= 30; ++i) {
      const EditResult result =
          scrub.apply(twist({0, 0, 0.5}, {0, 0, 3.5}, 0.05 * i, "scrub", options));
      if (i == 1) region_size = result.changed.size();
      EXPECT_EQ(result.changed.size(), region_size) << "the region is kept while scrubbing";
    }
    EXPECT_TRUE(same_bits(scrub.positions(), single.positions())) << "paper " << paper;

    // Another axis within the gesture, then back: still exactly the single twist.
    scrub.apply(twist({0, 0, 1}, {0, 0.1, 3}, 0.7, "scrub", options));
    EXPECT_FALSE(same_bits(scrub.positions(), single.positions()));
    scrub.apply(twist({0, 0, 0.5}, {0, 0, 3.5}, 1.5, "scrub", options));
    EXPECT_TRUE(same_bits(scrub.positions(), single.positions())) << "paper " << paper;

    scrub.apply(undo());
    EXPECT_TRUE(same_bits(scrub.positions(), model.mesh.positions));
    EXPECT_FALSE(scrub.can_undo()) << "the scrub must be one entry";
  }
}

TEST(MeshEditor, TwistAfterAMoveInAGestureStartsFromTheMovedMesh) {
  const DeformationModel model = pillar_model();
  MeshEditor gesture(model);
  gesture.apply(twist({0, 0, 0.5}, {0, 0, 3.5}, 0.5, "g"));
  gesture.apply(move_by(2, {0.1, 0, 0}, "g"));
  gesture.apply(twist({0, 0, 0.5}, {0, 0, 3.5}, 0.5, "g"));

  MeshEditor plain(model);
  plain.apply(twist({0, 0, 0.5}, {0, 0, 3.5}, 0.5));
  plain.apply(move_by(2, {0.1, 0, 0}));
  plain.apply(twist({0, 0, 0.5}, {0, 0, 3.5}, 0.5));
  EXPECT_TRUE(same_bits(gesture.positions(), plain.positions()));
  gesture.apply(undo());
  EXPECT_TRUE(same_bits(gesture.positions(), model.mesh.positions));
}

// twist_preview is twist_region on the current positions; the twist that follows at that
// revision gives exactly what it gives without a preview (in a scrub too); a preview made
// before an edit, or before load_state of another state at the same revision, is not used.
TEST(MeshEditor, TwistPreviewIsTheRegionTheNextTwistUses) {
  const DeformationModel model = pillar_model();
  const Command first = twist({0, 0, 0.5}, {0, 0, 3.5}, 1.2);
  const TwistCommand& command = std::get<TwistCommand>(first.body);
  MeshEditor previewed(model), plain(model);
  previewed.apply(move_by(1, {0.1, 0, 0}));
  plain.apply(move_by(1, {0.1, 0, 0}));
  const TwistRegion expected =
      twist_region(plain.positions().data(), model.mesh.vertex_count(), model.mesh.triangles,
                   command.axis, command.options.region);
  ASSERT_FALSE(expected.vertices.empty());
  const TwistRegion& region = previewed.twist_preview(command);
  EXPECT_EQ(region.vertices, expected.vertices);
  EXPECT_EQ(region.weight, expected.weight);
  EXPECT_EQ(region.t, expected.t);
  EXPECT_EQ(previewed.revision(), plain.revision());
  EXPECT_TRUE(same_bits(previewed.positions(), plain.positions())) << "a preview moves nothing";
  EXPECT_GT(previewed.memory().twist, plain.memory().twist) << "the kept region is counted";
  EXPECT_EQ(&previewed.twist_preview(command), &region) << "asked again: the kept region";

  // A scrub after the preview: each step as without it.
  for (int i = 1; i <= 3; ++i) {
    const Command step = twist({0, 0, 0.5}, {0, 0, 3.5}, 0.4 * i, "scrub");
    previewed.apply(step);
    plain.apply(step);
    EXPECT_TRUE(same_bits(previewed.positions(), plain.positions())) << "step " << i;
  }
  previewed.end_gesture();
  plain.end_gesture();

  // Previewed, then an edit: the twist finds its region on the moved mesh.
  previewed.twist_preview(command);
  previewed.apply(move_by(3, {0, 0.3, 0}));
  plain.apply(move_by(3, {0, 0.3, 0}));
  previewed.apply(first);
  plain.apply(first);
  EXPECT_TRUE(same_bits(previewed.positions(), plain.positions()));

  // Previewed, then another state of the same revision loaded: the preview is not used. The
  // loaded state is the whole mesh moved off the axis, so its twist moves nothing.
  MeshEditor away(model);
  while (away.revision() + 1 < previewed.revision()) away.apply(move_by(0, {1e-3, 0, 0}));
  MoveCommand all;
  for (std::uint32_t j = 0; j < model.points.size(); ++j)
    all.points.push_back({j, true, {30, 0, 0}});
  away.apply(Command{all, {}});
  ASSERT_EQ(away.revision(), previewed.revision());
  ASSERT_TRUE(twist_region(away.positions().data(), model.mesh.vertex_count(), model.mesh.triangles,
                           command.axis, command.options.region)
                  .vertices.empty());
  previewed.twist_preview(command);
  previewed.load_state(away.save_state());
  away.apply(first);
  previewed.apply(first);
  EXPECT_TRUE(same_bits(previewed.positions(), away.positions()));

  // A bad axis is refused as the command would be, and nothing changes.
  const Command bad = twist({0, 0, 1}, {0, 0, 1}, 1.0);
  EXPECT_THROW(previewed.twist_preview(std::get<TwistCommand>(bad.body)), CommandError);
  EXPECT_EQ(previewed.revision(), away.revision());
}

/// `region` applied to `positions` with `command`'s axis and options: the twist with a given
/// region, as the oracle of which region a twist took.
std::vector<float> twisted_with(const TwistRegion& region, const Command& command,
                                std::vector<float> positions) {
  const TwistCommand& t = std::get<TwistCommand>(command.body);
  apply_twist(region, t.axis, t.options, positions.data(), positions.data());
  return positions;
}

TwistRegion region_on(const std::vector<float>& positions, const DeformationModel& model,
                      const Command& command) {
  const TwistCommand& t = std::get<TwistCommand>(command.body);
  return twist_region(positions.data(), model.mesh.vertex_count(), model.mesh.triangles, t.axis,
                      t.options.region);
}

/// Limits with a falloff band below the lower one, where the twist turns by start_angle: the
/// band's weights (geodesic distances) differ when its region is found again on the twisted
/// mesh, so a test can tell a kept region from one found anew.
TwistOptions banded_options() {
  TwistOptions o;
  o.region.lower_limit = 0.1;
  o.region.upper_limit = 0.9;
  o.region.falloff = 0.3;
  o.start_angle = 0.4;
  return o;
}

// A twist right after a twist about the same axis with the same region options takes the
// first one's region (found before it); after anything else in between, or with other
// options, the region is found on the current positions. Twists in a row then act as one
// twist of their summed angles.
TEST(MeshEditor, TwistAfterATwistAboutTheSameAxisTakesItsRegion) {
  const DeformationModel model = pillar_model();
  const Vec3d from{0, 0, 0.5}, to{0, 0, 3.5};
  for (const TwistOptions& options : {TwistOptions{}, banded_options()}) {
    MeshEditor editor(model);
    editor.apply(move_by(1, {0.1, 0, 0}));
    const std::vector<float> before = editor.positions();
    const Command first = twist(from, to, 0.7, std::nullopt, options);
    const TwistRegion region = region_on(before, model, first);
    ASSERT_FALSE(region.vertices.empty());
    editor.apply(first);
    const std::vector<float> after_first = editor.positions();
    ASSERT_TRUE(same_bits(after_first, twisted_with(region, first, before)));
    ASSERT_FALSE(same_bits(after_first, before));
    const std::size_t kept_bytes = editor.memory().twist;

    // The second twist takes the first's region: the oracle is apply_twist with it.
    const Command second = twist(from, to, 0.5, std::nullopt, options);
    EXPECT_EQ(editor.twist_preview(std::get<TwistCommand>(second.body)).vertices, region.vertices)
        << "the preview is the region the twist takes";
    editor.apply(second);
    EXPECT_TRUE(same_bits(editor.positions(), twisted_with(region, second, after_first)));
    // ... which is one twist of the summed angles up to rounding.
    TwistOptions summed = options;
    summed.start_angle *= 2;
    const std::vector<float> once =
        twisted_with(region, twist(from, to, 1.2, std::nullopt, summed), before);
    for (std::size_t i = 0; i < once.size(); ++i) {
      ASSERT_NEAR(editor.positions()[i], once[i], 1e-5) << "coordinate " << i;
    }
    EXPECT_GE(kept_bytes, 20 * region.vertices.size()) << "the kept region is counted";

    // A move in between: the third twist finds its region on the moved positions.
    editor.apply(move_by(3, {0, 0.2, 0}));
    const std::vector<float> moved = editor.positions();
    const Command third = twist(from, to, 0.4, std::nullopt, options);
    editor.apply(third);
    const std::vector<float> after_third = editor.positions();
    EXPECT_TRUE(same_bits(after_third, twisted_with(region_on(moved, model, third), third, moved)));

    // Other region options, or another axis: found anew.
    TwistOptions other = options;
    other.region.falloff = options.region.falloff + 0.2;
    const Command other_options = twist(from, to, 0.4, std::nullopt, other);
    editor.apply(other_options);
    EXPECT_TRUE(same_bits(
        editor.positions(),
        twisted_with(region_on(after_third, model, other_options), other_options, after_third)));
    const std::vector<float> after_other = editor.positions();
    const Command other_axis = twist(from, {0, 0.05, 3.5}, 0.4, std::nullopt, other);
    editor.apply(other_axis);
    EXPECT_TRUE(same_bits(
        editor.positions(),
        twisted_with(region_on(after_other, model, other_axis), other_axis, after_other)));

    // Undone and redone in between: found anew.
    const std::vector<float> before_undo = editor.positions();
    editor.apply(undo());
    editor.apply(redo());
    ASSERT_TRUE(same_bits(editor.positions(), before_undo));
    editor.apply(other_axis);
    EXPECT_TRUE(same_bits(
        editor.positions(),
        twisted_with(region_on(before_undo, model, other_axis), other_axis, before_undo)));
  }
}

// After a scrub, the first twist about the same axis that does not join it (no gesture, or a
// new gesture) takes the scrub's region (found before the scrub's first step); the scrub's own
// steps are unchanged; a state saved between them carries it.
// apply() says when a twist took a kept region (a command log records it), and
// KeptRegions::ignored, the replay of a record written without it, finds every region anew as
// before the rule existed.
TEST(MeshEditor, ATwistSaysWhenItTookAKeptRegionAndAReplayMayFindItAnew) {
  const DeformationModel model = pillar_model();
  const Vec3d from{0, 0, 0.5}, to{0, 0, 3.5};
  const TwistOptions options = banded_options();
  const Command first = twist(from, to, 0.7, std::nullopt, options);
  const Command second = twist(from, to, 0.5, std::nullopt, options);
  MeshEditor live(model), replay(model);
  EXPECT_FALSE(live.apply(first).kept_region);
  const std::vector<float> after_first = live.positions();
  EXPECT_TRUE(live.apply(second).kept_region);
  EXPECT_FALSE(replay.apply(first, std::nullopt, KeptRegions::ignored).kept_region);
  ASSERT_TRUE(same_bits(replay.positions(), after_first));
  EXPECT_FALSE(replay.apply(second, std::nullopt, KeptRegions::ignored).kept_region);
  EXPECT_TRUE(same_bits(replay.positions(),
                        twisted_with(region_on(after_first, model, second), second, after_first)));
  EXPECT_FALSE(same_bits(replay.positions(), live.positions())) << "the rule matters here";

  // A scrub's steps join its region (not a kept one); the next gesture's first twist takes it.
  MeshEditor scrubbed(model);
  EXPECT_FALSE(scrubbed.apply(twist(from, to, 0.3, "g1", options)).kept_region);
  EXPECT_FALSE(scrubbed.apply(twist(from, to, 0.6, "g1", options)).kept_region);
  EXPECT_TRUE(scrubbed.apply(twist(from, to, 0.2, "g2", options)).kept_region);

  // A preview's region is taken (and said so) and is the one a replay without the preview finds.
  MeshEditor previewed(model), plain(model);
  previewed.twist_preview(std::get<TwistCommand>(first.body));
  EXPECT_TRUE(previewed.apply(first).kept_region);
  EXPECT_FALSE(plain.apply(first).kept_region);
  EXPECT_TRUE(same_bits(previewed.positions(), plain.positions()));
}

TEST(MeshEditor, TwistAfterAScrubAboutTheSameAxisTakesItsRegion) {
  const DeformationModel model = pillar_model();
  const Vec3d from{0, 0, 0.5}, to{0, 0, 3.5};
  const TwistOptions o = banded_options();
  const auto banded = [&](double angle, std::optional<std::string> gesture = {}) {
    return twist(from, to, angle, std::move(gesture), o);
  };
  for (const std::optional<std::string>& next_gesture :
       {std::optional<std::string>{}, std::optional<std::string>{"scrub2"}}) {
    MeshEditor editor(model);
    editor.apply(move_by(2, {0.1, 0, 0}));
    const std::vector<float> before = editor.positions();
    const TwistRegion region = region_on(before, model, banded(0, "scrub"));
    for (const double angle : {0.2, 0.5, 0.9}) editor.apply(banded(angle, "scrub"));
    const std::vector<float> scrubbed = editor.positions();
    ASSERT_TRUE(same_bits(scrubbed, twisted_with(region, banded(0.9), before)));

    MeshEditor loaded{DeformationModel(model)};
    loaded.load_state(editor.save_state());
    const Command next = banded(0.3, next_gesture);
    for (MeshEditor* e : {&editor, &loaded}) {
      e->apply(next);
      EXPECT_TRUE(same_bits(e->positions(), twisted_with(region, next, scrubbed)));
    }
    // Its scrub goes on from there with the same region.
    const Command step = banded(0.6, next_gesture);
    editor.apply(step);
    if (next_gesture) {
      EXPECT_TRUE(same_bits(editor.positions(), twisted_with(region, step, scrubbed)));
    } else {
      EXPECT_TRUE(same_bits(editor.positions(),
                            twisted_with(region, step, twisted_with(region, next, scrubbed))));
    }
  }
  // end_gesture between them keeps it too; a move between them does not.
  MeshEditor editor(model);
  const TwistRegion region = region_on(editor.positions(), model, banded(0));
  editor.apply(banded(0.5, "scrub"));
  editor.end_gesture();
  const std::vector<float> scrubbed = editor.positions();
  editor.apply(banded(0.3));
  EXPECT_TRUE(same_bits(editor.positions(), twisted_with(region, banded(0.3), scrubbed)));
  editor.apply(banded(0.5, "scrub3"));
  editor.apply(move_by(2, {0.1, 0, 0}, "scrub3"));
  const std::vector<float> moved = editor.positions();
  editor.apply(banded(0.3));
  EXPECT_TRUE(same_bits(editor.positions(),
                        twisted_with(region_on(moved, model, banded(0)), banded(0.3), moved)));
}

// A twist refused for a non-finite result, which would have taken the kept region or a scrub's,
// leaves it where it was: the saved state is the same bytes, so a replay (which never sees the
// refused command) goes on as the editor does.
TEST(MeshEditor, ARefusedTwistLeavesTheRegionItWouldHaveTaken) {
  const DeformationModel model = pillar_model();
  // The whole mesh moved to about (3e38, 3e38, z): a quarter turn about the z axis through the
  // origin takes y beyond the float range. Paper mode's one influence point (at the origin)
  // reaches every vertex.
  MoveCommand all;
  for (std::uint32_t j = 0; j < model.points.size(); ++j) {
    all.points.push_back({j, true, {3e38, 3e38, 0}});
  }
  TwistOptions far;
  far.region.mode = TwistRegionMode::paper;
  far.region.paper_distance = 5e38;
  const Vec3d from{0, 0, -3.4e38}, to{0, 0, 3.4e38};
  for (const std::optional<std::string>& first_gesture :
       {std::optional<std::string>{}, std::optional<std::string>{"scrub"}}) {
    MeshEditor editor(model);
    editor.apply(Command{all, {}});
    ASSERT_EQ(editor.apply(twist(from, to, 1e-6, first_gesture, far)).changed.size(),
              model.mesh.vertex_count());
    const std::string before = editor.save_state();
    EXPECT_THROW(editor.apply(twist(from, to, 1.6, std::nullopt, far)), CommandError);
    EXPECT_TRUE(editor.save_state() == before)
        << "first twist in a gesture: " << bool(first_gesture);
    // ... and the next twist takes that region.
    MeshEditor replayed{DeformationModel(model)};
    replayed.load_state(before);
    const Command next = twist(from, to, 2e-6, std::nullopt, far);
    editor.apply(next);
    replayed.apply(next);
    EXPECT_TRUE(same_bits(editor.positions(), replayed.positions()));
  }
}

// The region kept after a twist is in the saved state only while it is of the state's
// revision; a loaded state twists as the editor it was saved from would.
TEST(MeshEditor, SavedStateKeepsTheRegionForTheNextTwist) {
  const DeformationModel model = pillar_model();
  const Vec3d from{0, 0, 0.5}, to{0, 0, 3.5};
  MeshEditor editor(model);
  const std::string bare = editor.save_state();
  editor.apply(twist(from, to, 0.7));
  const std::string with_kept = editor.save_state();
  const TwistRegion region = region_on(model.mesh.positions, model, twist(from, to, 0));
  EXPECT_GT(with_kept.size(), bare.size() + 20 * region.vertices.size());
  MeshEditor loaded{DeformationModel(model)};
  loaded.load_state(with_kept);
  EXPECT_TRUE(loaded.save_state() == with_kept);
  const Command second = twist(from, to, 0.4);
  editor.apply(second);
  loaded.apply(second);
  EXPECT_TRUE(same_bits(loaded.positions(), editor.positions()));
  editor.apply(move_by(1, {0.1, 0, 0}));
  EXPECT_EQ(editor.save_state().back(), '\0') << "has_kept 0: no region kept after the move";

  // Corrupt kept parts are refused: an id out of range, ids not ascending, a truncation.
  const std::size_t n = region.vertices.size();
  const std::size_t ids_at = with_kept.size() - 16 * n - 4 * n;
  std::string bad = with_kept;
  std::memset(bad.data() + ids_at, 0xff, 4);
  EXPECT_THROW(loaded.load_state(bad), std::invalid_argument);
  bad = with_kept;
  std::memcpy(bad.data() + ids_at, with_kept.data() + ids_at + 4, 4);
  EXPECT_THROW(loaded.load_state(bad), std::invalid_argument);
  for (std::size_t cut = bare.size() - 1; cut < with_kept.size(); cut += 7) {
    EXPECT_THROW(loaded.load_state(std::string_view(with_kept).substr(0, cut)),
                 std::invalid_argument)
        << "cut at " << cut;
  }

  // A version 2 state of an open scrub (no made_revision, no has_kept) still loads: its scrub
  // goes on, and the next twist that does not join it finds its region anew.
  MeshEditor scrubbing(model);
  scrubbing.apply(twist(from, to, 0.5, "scrub"));
  const std::string v3 = scrubbing.save_state();
  ASSERT_EQ(v3.substr(v3.size() - 2), std::string("\x01\x00", 2)) << "made_revision, has_kept";
  std::string v2 = v3.substr(0, v3.size() - 2);
  v2[8] = 2;
  MeshEditor old{DeformationModel(model)};
  old.load_state(v2);
  const std::vector<float> scrubbed = old.positions();
  EXPECT_TRUE(same_bits(scrubbed, scrubbing.positions()));
  const Command step = twist(from, to, 0.8, "scrub");
  old.apply(step);
  scrubbing.apply(step);
  EXPECT_TRUE(same_bits(old.positions(), scrubbing.positions()));
  const std::vector<float> stepped = old.positions();
  const Command apart = twist(from, to, 0.3);
  old.apply(apart);
  EXPECT_TRUE(
      same_bits(old.positions(), twisted_with(region_on(stepped, model, apart), apart, stepped)));
}

TEST(MeshEditor, SameCommandsGiveBitIdenticalResults) {
  const DeformationModel model = pillar_model();
  MeshEditor a(model), b(model);
  for (const Command& command : mixed_commands()) {
    a.apply(command);
    b.apply(command);
  }
  a.apply(undo());
  b.apply(undo());
  expect_same(snapshot(a), snapshot(b), "two editors");
  EXPECT_EQ(a.revision(), b.revision());
}

TEST(MeshEditor, RejectedCommandsChangeNothing) {
  MeshEditor editor(pillar_model());
  editor.apply(move_by(1, {0.1, 0, 0}));
  editor.apply(move_by(2, {0.1, 0, 0}, "open"));
  const Snapshot before = snapshot(editor);
  const std::uint64_t revision = editor.revision();

  const auto expect_rejected = [&](const Command& command, const std::string& code) {
    try {
      editor.apply(command);
      ADD_FAILURE() << "accepted; expected " << code;
    } catch (const CommandError& error) {
      EXPECT_EQ(error.code(), code) << error.what();
    }
    expect_same(snapshot(editor), before, code);
    EXPECT_EQ(editor.revision(), revision);
  };
  expect_rejected(
      Command{MoveCommand{{PointMove{0, true, {1, 0, 0}}, PointMove{99, true, {}}}}, {}},
      "unknown_control_point");
  expect_rejected(rotate(99, {0, 0, 1}, 1), "unknown_control_point");
  expect_rejected(scale(11, {1, 1, 1}), "unknown_control_point");
  expect_rejected(rotate(0, {0, 0, 0}, 1), "bad_argument");
  expect_rejected(rotate(0, {0, 0, 1}, NAN), "bad_argument");
  expect_rejected(scale(0, {1, 0, 1}), "bad_argument");
  expect_rejected(scale(0, {1, -1, 1}), "bad_argument");
  expect_rejected(move_to(0, {1e39, 0, 0}), "bad_argument");
  expect_rejected(rotate_points({0, 3, 0}, {0, 0, 1}, 1, std::nullopt), "bad_argument");
  expect_rejected(scale_points({0, 3, 3}, {2, 2, 2}, Vec3d{0, 0, 0}), "bad_argument");
  expect_rejected(rotate_points({}, {0, 0, 1}, 1, std::nullopt), "bad_argument");
  expect_rejected(scale_points({0, 99}, {2, 2, 2}, std::nullopt), "unknown_control_point");
  expect_rejected(rotate_points({0, 1}, {0, 0, 1}, 1, Vec3d{NAN, 0, 0}), "bad_argument");
  expect_rejected(scale_points({0, 1}, {3, 3, 3}, Vec3d{-3e38, 0, 0}), "bad_argument");
  expect_rejected(twist({1, 1, 1}, {1, 1, 1}, 1), "bad_argument");
  TwistOptions paper;
  paper.region.mode = TwistRegionMode::paper;
  paper.region.paper_distance = 0;
  expect_rejected(twist({0, 0, 0}, {0, 0, 1}, 1, {}, paper), "bad_argument");
  TwistOptions mask;
  mask.region.mask_vertices = {1u << 30};
  expect_rejected(twist({0, 0, 0}, {0, 0, 1}, 1, "open", mask), "bad_argument");
  expect_rejected(redo(), "nothing_to_redo");

  // The gesture stayed open through the rejections: this drag joins it.
  editor.apply(move_by(2, {0.1, 0, 0}, "open"));
  editor.apply(undo());
  editor.apply(undo());
  EXPECT_FALSE(editor.can_undo());
}

TEST(MeshEditor, RejectedTwistWithinAScrubKeepsTheScrub) {
  const DeformationModel model = pillar_model();
  MeshEditor editor(model);
  editor.apply(twist({0, 0, 0.5}, {0, 0, 3.5}, 0.8, "s"));
  const Snapshot before = snapshot(editor);
  TwistOptions mask;
  mask.region.mask_vertices = {1u << 30};
  EXPECT_THROW(editor.apply(twist({0, 0, 0.5}, {0, 0, 3.5}, 0.8, "s", mask)), CommandError);
  expect_same(snapshot(editor), before, "after the rejected twist");
  editor.apply(twist({0, 0, 0.5}, {0, 0, 3.5}, 1.5, "s"));
  MeshEditor single(model);
  single.apply(twist({0, 0, 0.5}, {0, 0, 3.5}, 1.5));
  EXPECT_TRUE(same_bits(editor.positions(), single.positions()));
}

TEST(MeshEditor, ResetIsUndoable) {
  const DeformationModel model = pillar_model();
  MeshEditor editor(model);
  for (const Command& command : mixed_commands()) editor.apply(command);
  const Snapshot edited = snapshot(editor);
  const EditResult reset_result = editor.apply(reset());
  EXPECT_TRUE(reset_result.all_changed);
  EXPECT_TRUE(same_bits(editor.positions(), model.mesh.positions));
  for (std::uint32_t j = 0; j < model.points.size(); ++j) {
    EXPECT_EQ(editor.pose(j).frame, identity3f);
    EXPECT_EQ(editor.pose(j).position[2], model.points.positions[3 * j + 2]);
  }
  const EditResult undone = editor.apply(undo());
  EXPECT_TRUE(undone.all_changed);
  expect_same(snapshot(editor), edited, "undo of reset");
  EXPECT_TRUE(editor.apply(redo()).all_changed);
  EXPECT_TRUE(same_bits(editor.positions(), model.mesh.positions));
  // After the reset the poses are at rest, so a move acts as on a fresh editor.
  editor.apply(move_by(0, {0.1, 0.2, 0.3}));
  MeshEditor fresh(model);
  fresh.apply(move_by(0, {0.1, 0.2, 0.3}));
  expect_same(snapshot(editor), snapshot(fresh), "move after reset");
}

TEST(MeshEditor, NothingToUndoOrRedo) {
  MeshEditor editor(pillar_model());
  try {
    editor.apply(undo());
    ADD_FAILURE() << "undo accepted";
  } catch (const CommandError& error) {
    EXPECT_EQ(error.code(), "nothing_to_undo");
  }
  try {
    editor.apply(redo());
    ADD_FAILURE() << "redo accepted";
  } catch (const CommandError& error) {
    EXPECT_EQ(error.code(), "nothing_to_redo");
  }
  EXPECT_EQ(editor.revision(), 0u);
}

TEST(MeshEditor, NewEditClearsRedo) {
  MeshEditor editor(pillar_model());
  editor.apply(move_by(0, {0.1, 0, 0}));
  editor.apply(move_by(1, {0.1, 0, 0}));
  editor.apply(undo());
  EXPECT_TRUE(editor.can_redo());
  editor.apply(move_by(2, {0.1, 0, 0}));
  EXPECT_FALSE(editor.can_redo());
  EXPECT_THROW(editor.apply(redo()), CommandError);
}

TEST(MeshEditor, HistoryLimitDropsTheOldest) {
  const DeformationModel model = pillar_model();
  MeshEditor editor(model, EditorOptions{3, std::size_t{1} << 30});
  std::vector<Snapshot> states{snapshot(editor)};
  for (std::uint32_t i = 0; i < 5; ++i) {
    editor.apply(move_by(i, {0.1, 0, 0}));
    states.push_back(snapshot(editor));
  }
  for (int i = 0; i < 3; ++i) editor.apply(undo());
  expect_same(snapshot(editor), states[2], "three undos with a limit of three");
  EXPECT_FALSE(editor.can_undo());
  EXPECT_THROW(editor.apply(undo()), CommandError);

  // A byte limit below one entry keeps only the newest.
  MeshEditor tight(model, EditorOptions{1000, 1});
  tight.apply(move_by(0, {0.1, 0, 0}));
  const Snapshot one = snapshot(tight);
  tight.apply(move_by(1, {0.1, 0, 0}));
  tight.apply(undo());
  expect_same(snapshot(tight), one, "byte limit");
  EXPECT_FALSE(tight.can_undo());
}

TEST(MeshEditor, RevisionCountsSuccessfulChanges) {
  MeshEditor editor(pillar_model());
  EXPECT_EQ(editor.apply(move_by(0, {0.1, 0, 0})).revision, 1u);
  EXPECT_EQ(editor.apply(reset()).revision, 2u);
  EXPECT_EQ(editor.apply(undo()).revision, 3u);
  EXPECT_EQ(editor.apply(redo()).revision, 4u);
  EXPECT_THROW(editor.apply(redo()), CommandError);
  EXPECT_EQ(editor.revision(), 4u);
}

TEST(MeshEditor, RandomEditsUndoToRest) {
  const DeformationModel model = pillar_model();
  MeshEditor editor(model);
  std::mt19937 random(7);
  std::uniform_real_distribution<double> unit(-1, 1);
  std::vector<Snapshot> states{snapshot(editor)};
  const char* gestures[] = {"g1", "g2"};
  for (int step = 0; step < 120; ++step) {
    const std::uint32_t id = random() % 11;
    const int kind = random() % 5;
    std::optional<std::string> gesture;
    if (random() % 3 == 0) gesture = gestures[random() % 2];
    Command command;
    if (kind == 0) command = move_by(id, {0.1 * unit(random), 0.1 * unit(random), 0}, gesture);
    if (kind == 1)
      command = move_to(id, {0.5 * unit(random), 0.5 * unit(random), 2 + unit(random)}, gesture);
    if (kind == 2)
      command =
          Command{RotateCommand{{id}, {unit(random), 1, 0}, unit(random), std::nullopt}, gesture};
    if (kind == 3)
      command = Command{ScaleCommand{{id}, {1 + 0.2 * unit(random), 1, 1}, std::nullopt}, gesture};
    if (kind == 4) command = twist({0, 0, 1 + unit(random)}, {0, 0, 3}, unit(random), gesture);
    const std::vector<float> before = editor.positions();
    const EditResult result = editor.apply(command);
    expect_changed_covers(result, before, editor.positions(), "step " + std::to_string(step));
    editor.end_gesture();
    states.push_back(snapshot(editor));
  }
  while (editor.can_undo()) {
    editor.apply(undo());
    states.pop_back();
    expect_same(snapshot(editor), states.back(), "undo");
  }
  EXPECT_EQ(states.size(), 1u);
  EXPECT_TRUE(same_bits(editor.positions(), model.mesh.positions));
}

/// A command whose result leaves the float range is refused and changes nothing: positions,
/// poses, revision, and the undo and redo stacks.
TEST(MeshEditor, ResultsBeyondTheFloatRangeAreRefusedAndChangeNothing) {
  MeshEditor editor(pillar_model());
  const std::uint32_t master = static_cast<std::uint32_t>(editor.control_points().size() - 1);
  editor.apply(Command{MoveCommand{{PointMove{0, true, {0, 0, 0.25}}}}, std::nullopt});
  editor.apply(Command{MoveCommand{{PointMove{1, true, {0.1, 0, 0}}}}, std::nullopt});
  editor.apply(Command{UndoCommand{}, std::nullopt});  // one entry to redo
  const std::vector<float> positions = editor.positions();
  const std::uint64_t revision = editor.revision();
  std::vector<PointPose> poses;
  for (std::uint32_t j = 0; j <= master; ++j) poses.push_back(editor.pose(j));

  const std::vector<Command> refused{
      Command{ScaleCommand{{master}, {3e38, 3e38, 3e38}, std::nullopt}, std::nullopt},
      Command{ScaleCommand{{master}, {1, 1, 3e38}, std::nullopt}, std::string("drag")},
  };
  for (const Command& command : refused) {
    try {
      editor.apply(command);
      ADD_FAILURE() << "accepted";
    } catch (const CommandError& e) {
      EXPECT_EQ(e.code(), "bad_argument");
      EXPECT_NE(std::string(e.what()).find("non-finite"), std::string::npos) << e.what();
    }
    EXPECT_EQ(editor.positions(), positions);
    EXPECT_EQ(editor.revision(), revision);
    for (std::uint32_t j = 0; j <= master; ++j) {
      EXPECT_EQ(editor.pose(j).position, poses[j].position);
      EXPECT_EQ(editor.pose(j).frame, poses[j].frame);
    }
    EXPECT_TRUE(editor.can_redo()) << "a refused command cleared the redo stack";
  }
  // The history still works: redo, then undo twice back to rest.
  editor.apply(Command{RedoCommand{}, std::nullopt});
  editor.apply(Command{UndoCommand{}, std::nullopt});
  editor.apply(Command{UndoCommand{}, std::nullopt});
  EXPECT_EQ(editor.positions(), pillar_model().mesh.positions);
}

TEST(MeshEditor, HistoryBytesAreCountedAndTheOldestCanBeDropped) {
  MeshEditor editor(pillar_model());
  EXPECT_EQ(editor.history_bytes(), 0u);
  for (int i = 0; i < 10; ++i) {
    editor.apply(Command{MoveCommand{{PointMove{0, true, {0, 0, 0.01}}}}, std::nullopt});
  }
  const std::size_t ten = editor.history_bytes();
  EXPECT_GT(ten, 0u);
  editor.apply(Command{UndoCommand{}, std::nullopt});
  EXPECT_EQ(editor.history_bytes(), ten) << "an undone entry moves to the redo stack";
  editor.apply(Command{RedoCommand{}, std::nullopt});
  const std::size_t freed = editor.drop_oldest_history(ten / 2);
  EXPECT_GE(freed, ten / 2);
  EXPECT_EQ(editor.history_bytes(), ten - freed);
  EXPECT_EQ(editor.drop_oldest_history(std::size_t{1} << 40) + freed, ten - ten / 10)
      << "the newest entry is kept";
  EXPECT_TRUE(editor.can_undo());
  EXPECT_GT(editor.memory_bytes(), editor.positions().size() * sizeof(float));
}

/// An entry that a new command closes keeps the positions from before that command as its
/// "after" state: redo after undoing across a gesture boundary restores each step exactly.
TEST(MeshEditor, ClosedEntriesKeepTheirOwnAfterStateAcrossGestures) {
  MeshEditor editor(pillar_model());
  const std::vector<float> rest = editor.positions();
  editor.apply(Command{MoveCommand{{PointMove{2, true, {0, 0.1, 0}}}}, std::string("drag")});
  editor.apply(Command{MoveCommand{{PointMove{2, true, {0, 0.1, 0}}}}, std::string("drag")});
  const std::vector<float> dragged = editor.positions();
  TwistCommand twist;
  twist.axis = {{0, 0, 0.5}, {0, 0, 3.5}};
  twist.options.end_angle = 0.5;
  editor.apply(Command{twist, std::string("scrub")});
  twist.options.end_angle = 1.0;
  editor.apply(Command{twist, std::string("scrub")});
  const std::vector<float> twisted = editor.positions();
  editor.apply(Command{MoveCommand{{PointMove{4, true, {0.2, 0, 0}}}}, std::nullopt});
  const std::vector<float> moved = editor.positions();
  for (int k = 0; k < 3; ++k) editor.apply(Command{UndoCommand{}, std::nullopt});
  EXPECT_EQ(editor.positions(), rest);
  editor.apply(Command{RedoCommand{}, std::nullopt});
  EXPECT_EQ(editor.positions(), dragged);
  editor.apply(Command{RedoCommand{}, std::nullopt});
  EXPECT_EQ(editor.positions(), twisted);
  editor.apply(Command{RedoCommand{}, std::nullopt});
  EXPECT_EQ(editor.positions(), moved);
}

// --- compact history ----------------------------------------------------------------------------

/// The vertices in control point j's column of W: what a move of j alone touches.
std::size_t column_size(const DeformationModel& model, std::uint32_t j) {
  return model.weights.column_offsets[j + 1] - model.weights.column_offsets[j];
}

// What an entry holds by its layout: a vertex costs its id and one float triple (the values of
// the other side of the entry), a control point its id and one pose. The former layout held a
// before and an after copy of each: 4 + 24 bytes a vertex, 4 + 96 a point.
constexpr std::size_t bytes_per_vertex = sizeof(std::uint32_t) + 3 * sizeof(float);  // 16
constexpr std::size_t bytes_per_point = sizeof(std::uint32_t) + sizeof(PointPose);   // 52
constexpr std::size_t old_bytes_per_vertex = sizeof(std::uint32_t) + 6 * sizeof(float);
/// An entry's fixed part: a flag and four array headers (104 bytes with libstdc++), with room.
constexpr std::size_t entry_overhead = 256;

TEST(MeshEditor, HistoryEntriesHoldOneCopyOfWhatTheyTouched) {
  const DeformationModel model = pillar_model();
  const std::size_t vertex_count = model.mesh.vertex_count();
  {
    // A drag of the master point: every vertex, one point.
    MeshEditor editor(model);
    const std::size_t k = column_size(model, master_point);
    ASSERT_EQ(k, vertex_count);
    EXPECT_EQ(editor.apply(move_by(master_point, {0.1, 0, 0})).changed.size(), k);
    const std::size_t bytes = editor.history_bytes();
    EXPECT_GE(bytes, k * bytes_per_vertex + bytes_per_point);
    EXPECT_LE(bytes, k * bytes_per_vertex + bytes_per_point + entry_overhead);
    EXPECT_LT(bytes, k * old_bytes_per_vertex) << "not a before and an after copy";
    editor.apply(undo());
    EXPECT_EQ(editor.history_bytes(), bytes) << "on the redo stack it holds the after values";
  }
  {
    // A gesture of 30 drags of one point: one entry of its column, once closed.
    MeshEditor editor(model);
    const std::size_t k = column_size(model, 3);
    for (int i = 0; i < 30; ++i) editor.apply(move_by(3, {0.01, 0.002 * i, 0}, "drag"));
    editor.end_gesture();
    const std::size_t bytes = editor.history_bytes();
    EXPECT_GE(bytes, k * bytes_per_vertex + bytes_per_point);
    EXPECT_LE(bytes, k * bytes_per_vertex + bytes_per_point + entry_overhead);
  }
  {
    // A twist: its region's vertices and no point; a scrub of it in a gesture the same,
    // whatever angles it went through.
    MeshEditor editor(model);
    const std::size_t k = editor.apply(twist({0, 0, 0.5}, {0, 0, 3.5}, 1.0)).changed.size();
    ASSERT_GT(k, 0u);
    EXPECT_GE(editor.history_bytes(), k * bytes_per_vertex);
    EXPECT_LE(editor.history_bytes(), k * bytes_per_vertex + entry_overhead);
    MeshEditor scrub(model);
    for (int i = 1; i <= 20; ++i) scrub.apply(twist({0, 0, 0.5}, {0, 0, 3.5}, 0.05 * i, "s"));
    scrub.end_gesture();
    EXPECT_GE(scrub.history_bytes(), k * bytes_per_vertex);
    EXPECT_LE(scrub.history_bytes(), k * bytes_per_vertex + entry_overhead);
  }
  {
    // A reset: one float triple a vertex of the mesh (no ids) and the points it put back.
    MeshEditor editor(model);
    editor.apply(move_by(0, {0.1, 0, 0}));
    editor.apply(rotate(1, {0, 0, 1}, 0.2));
    const std::size_t before = editor.history_bytes();
    editor.apply(reset());
    const std::size_t bytes = editor.history_bytes() - before;
    EXPECT_GE(bytes, vertex_count * 3 * sizeof(float) + 2 * bytes_per_point);
    EXPECT_LE(bytes, vertex_count * 3 * sizeof(float) + 2 * bytes_per_point + entry_overhead);
  }
}

// --- save_state / load_state --------------------------------------------------------------------

/// One step of a session: a command, or end_gesture() when empty.
using Step = std::optional<Command>;

/// Runs `step`: "ok", or the code of the refusal.
std::string run(MeshEditor& editor, const Step& step) {
  if (!step) {
    editor.end_gesture();
    return "ok";
  }
  try {
    editor.apply(*step);
    return "ok";
  } catch (const CommandError& error) {
    return error.code();
  }
}

/// The same positions and poses bit for bit, revision, can_undo and can_redo.
::testing::AssertionResult same_state(const MeshEditor& a, const MeshEditor& b) {
  const Snapshot sa = snapshot(a), sb = snapshot(b);
  if (!same_bits(sa.positions, sb.positions)) return ::testing::AssertionFailure() << "positions";
  if (!same_bits(sa.poses, sb.poses)) return ::testing::AssertionFailure() << "poses";
  if (a.revision() != b.revision()) {
    return ::testing::AssertionFailure() << "revision " << a.revision() << " vs " << b.revision();
  }
  if (a.can_undo() != b.can_undo()) return ::testing::AssertionFailure() << "can_undo";
  if (a.can_redo() != b.can_redo()) return ::testing::AssertionFailure() << "can_redo";
  return ::testing::AssertionSuccess();
}

bool is_twist(const Step& step) {
  return step && std::holds_alternative<TwistCommand>(step->body);
}

/// A random session of every kind of step: moves, rotates and scales with and without
/// gestures; twists (automatic, paper, masked, limited) with and without gestures; scrubs of the
/// last twist in its gesture (which restart from the positions before it, or start anew when
/// the gesture was closed); undo, redo, reset, end_gesture; and refused commands.
std::vector<Step> random_session(std::uint32_t seed, int count, std::size_t vertex_count) {
  std::mt19937 random(seed);
  std::uniform_real_distribution<double> unit(-1, 1);
  std::vector<Step> steps;
  std::optional<TwistCommand> last_twist;
  std::string twist_gesture = "t0";
  int twist_gestures = 0;
  // Half of the edits join a gesture: one of two drags, or the last twist's.
  const auto maybe_gesture = [&]() -> std::optional<std::string> {
    if (random() % 2) return std::nullopt;
    const unsigned which = random() % 3;
    return which == 2 ? twist_gesture : "g" + std::to_string(which);
  };
  for (int i = 0; i < count; ++i) {
    const std::uint32_t id = random() % 11;
    switch (random() % 14) {
      case 0:
        steps.push_back(move_by(id, {0.1 * unit(random), 0.1 * unit(random), 0.1 * unit(random)},
                                maybe_gesture()));
        break;
      case 1:
        steps.push_back(move_to(id, {0.5 * unit(random), 0.5 * unit(random), 2 + unit(random)},
                                maybe_gesture()));
        break;
      case 2:
        steps.push_back(Command{
            RotateCommand{{id}, {unit(random), 1, unit(random)}, unit(random), std::nullopt},
            maybe_gesture()});
        break;
      case 3:
        steps.push_back(Command{
            ScaleCommand{{id}, {1 + 0.2 * unit(random), 1 + 0.2 * unit(random), 1}, std::nullopt},
            maybe_gesture()});
        break;
      case 4:
      case 5: {
        TwistCommand t;
        t.axis = {{0.1 * unit(random), 0.1 * unit(random), 0.5 + 0.4 * unit(random)},
                  {0.1 * unit(random), 0.1 * unit(random), 3.5 + 0.3 * unit(random)}};
        TwistOptions& o = t.options;
        switch (random() % 4) {
          case 0:
            break;
          case 1:
            o.region.mode = TwistRegionMode::paper;
            o.region.paper_distance = 0.6 + 0.3 * std::abs(unit(random));
            break;
          case 2:
            for (std::uint32_t v = 0; v < vertex_count; ++v) {
              if (random() % 3 != 0) o.region.mask_vertices.push_back(v);
            }
            o.region.mask_sphere = TwistSphereMask{{0, 0, 2}, 1.6};
            break;
          default:
            o.region.lower_limit = 0.2;
            o.region.upper_limit = 0.8;
            o.region.smooth_ramp = true;
            o.region.falloff = 0.3;
            break;
        }
        o.start_angle = 0.2 * unit(random);
        o.end_angle = unit(random);
        std::optional<std::string> gesture;
        if (random() % 3 != 0) {
          twist_gesture = "t" + std::to_string(++twist_gestures % 3);
          gesture = twist_gesture;
        }
        last_twist = t;
        steps.push_back(Command{t, gesture});
        break;
      }
      case 6:
      case 7:
        if (last_twist) {
          TwistCommand t = *last_twist;
          t.options.end_angle = 1.5 * unit(random);
          // Half of them without a gesture: right after a twist of the same axis, it takes
          // that twist's region.
          steps.push_back(
              Command{t, random() % 2 ? std::optional<std::string>(twist_gesture) : std::nullopt});
        }
        break;
      case 8:
        steps.push_back(undo());
        break;
      case 9:
        steps.push_back(redo());
        break;
      case 10:
        steps.push_back(random() % 3 == 0 ? reset() : undo());
        break;
      case 11:
        steps.push_back(std::nullopt);
        break;
      case 12:
        if (random() % 2) {
          steps.push_back(Command{ScaleCommand{{master_point}, {3e38, 3e38, 3e38}, std::nullopt},
                                  twist_gesture});
        } else {
          steps.push_back(twist({1, 1, 1}, {1, 1, 1}, 0.5, twist_gesture));
        }
        break;
      default:
        steps.push_back(move_by(99, {0.1, 0, 0}, maybe_gesture()));
        break;
    }
  }
  return steps;
}

/// Saves an editor at many points of a random session (after twists, in or out of a gesture, among
/// them), loads the state into another editor of a copy of the model (a fresh one, or one with
/// its own history and open gesture), and runs the rest of the session on both, then undoes
/// everything on both: every step must give the same outcome and the same state.
TEST(MeshEditor, LoadedStateBehavesExactlyAsTheSavedEditor) {
  const DeformationModel model = pillar_model();
  const std::vector<Step> steps = random_session(11, 140, model.mesh.vertex_count());
  std::vector<std::size_t> save_points;
  int twist_points = 0;
  for (std::size_t at = 0; at <= steps.size(); ++at) {
    const bool after_twist = at > 0 && is_twist(steps[at - 1]) && twist_points < 20;
    twist_points += after_twist;
    if (at % 20 == 0 || at == steps.size() || after_twist) save_points.push_back(at);
  }
  ASSERT_GE(twist_points, 8);
  const Snapshot rest = snapshot(MeshEditor(model));
  for (std::size_t n = 0; n < save_points.size(); ++n) {
    const std::size_t at = save_points[n];
    MeshEditor original(model);
    for (std::size_t i = 0; i < at; ++i) run(original, steps[i]);
    const std::string blob = original.save_state();

    MeshEditor loaded{DeformationModel(model)};
    if (n % 2 == 1) {
      loaded.apply(move_by(2, {0.3, 0, 0}));
      loaded.apply(twist({0, 0, 1}, {0, 0, 3}, 0.5, "other"));
    }
    loaded.load_state(blob);
    ASSERT_TRUE(same_state(original, loaded)) << "loaded at step " << at;
    EXPECT_TRUE(loaded.save_state() == blob) << "saves as the same bytes, at step " << at;

    for (std::size_t i = at; i < steps.size(); ++i) {
      const std::string outcome = run(original, steps[i]);
      ASSERT_EQ(run(loaded, steps[i]), outcome) << "step " << i << ", loaded at " << at;
      ASSERT_TRUE(same_state(original, loaded)) << "step " << i << ", loaded at " << at;
    }
    EXPECT_TRUE(loaded.save_state() == original.save_state()) << "loaded at " << at;
    // Closed, the entries hold the same bytes (an open one may have grown room in the original).
    EXPECT_LE(loaded.history_bytes(), original.history_bytes());
    original.end_gesture();
    loaded.end_gesture();
    EXPECT_EQ(loaded.history_bytes(), original.history_bytes()) << "loaded at " << at;
    while (original.can_undo()) {
      ASSERT_EQ(run(original, undo()), "ok");
      ASSERT_EQ(run(loaded, undo()), "ok");
      ASSERT_TRUE(same_state(original, loaded)) << "undoing, loaded at " << at;
    }
    EXPECT_FALSE(loaded.can_undo());
    expect_same(snapshot(loaded), rest, "undone to the rest mesh, loaded at " + std::to_string(at));
  }
}

TEST(MeshEditor, LoadedStateContinuesAnOpenTwistScrub) {
  const DeformationModel model = pillar_model();
  for (const bool paper : {false, true}) {
    TwistOptions options;
    if (paper) {
      options.region.mode = TwistRegionMode::paper;
      options.region.paper_distance = 0.8;
    } else {
      options.region.mask_sphere = TwistSphereMask{{0, 0, 2}, 1.4};
      options.region.smooth_ramp = true;
      options.region.mask_vertices = {1, 2, 3};
      for (std::uint32_t v = 10; v < model.mesh.vertex_count(); v += 2) {
        options.region.mask_vertices.push_back(v);
      }
    }
    const Vec3d from{0, 0, 0.5}, to{0, 0, 3.5};
    MeshEditor original(model);
    original.apply(move_by(2, {0.1, 0, 0}));
    const std::vector<float> moved = original.positions();
    original.apply(twist(from, to, 0.3, "scrub", options));
    original.apply(twist(from, to, 0.6, "scrub", options));
    // One editor loaded now, another after the gesture's twist has moved to another axis.
    MeshEditor first(model);
    first.load_state(original.save_state());
    std::unique_ptr<MeshEditor> second;
    const std::vector<Command> rest{
        twist(from, to, 0.9, "scrub", options),
        twist(from, to, 1.2, "scrub", options),
        twist(from, to, -0.4, "scrub", options),
        // another axis: restarts from the positions before the gesture's first twist
        twist({0, 0, 1}, {0.1, 0, 3}, 0.7, "scrub", options),
        // edits joining the gesture, on vertices and points recorded before the second load
        move_by(2, {0, 0.1, 0}, "scrub"),
        move_by(3, {0.1, 0, 0}, "scrub"),
        twist(from, to, 0.5, "scrub", options),
        move_by(2, {0, 0.1, 0}, "scrub"),
    };
    for (std::size_t i = 0; i < rest.size(); ++i) {
      if (i == 4) {
        second = std::make_unique<MeshEditor>(model);
        second->load_state(original.save_state());
      }
      const EditResult a = original.apply(rest[i]);
      const EditResult b = first.apply(rest[i]);
      EXPECT_EQ(a.changed, b.changed);
      ASSERT_TRUE(same_state(original, first)) << "step " << i << ", paper " << paper;
      if (second) {
        EXPECT_EQ(second->apply(rest[i]).changed, a.changed);
        ASSERT_TRUE(same_state(original, *second)) << "step " << i << ", paper " << paper;
      }
    }
    for (MeshEditor* loaded : {&first, second.get()}) {
      loaded->apply(undo());
      EXPECT_EQ(loaded->positions(), moved) << "the whole gesture is one entry";
      loaded->apply(undo());
      EXPECT_EQ(loaded->positions(), model.mesh.positions);
      EXPECT_FALSE(loaded->can_undo());
    }
  }
}

/// A small pillar (few vertices), so that every truncation of a state can be tried.
DeformationModel small_model() {
  return pillar_model(5, PillarOptions{.width = 1, .height = 4, .across = 2, .along = 6});
}

/// Two states that between them hold every part of the blob: closed entries with a reset and a
/// redo stack; closed entries with a reset and an open gesture twist with both masks.
std::vector<std::string> rich_states(const DeformationModel& model) {
  MeshEditor a(model);
  a.apply(move_by(0, {0.1, 0, 0}));
  a.apply(rotate(2, {0, 0, 1}, 0.3));
  EXPECT_FALSE(a.apply(twist({0, 0, 0.5}, {0, 0, 3.5}, 0.8)).changed.empty());
  a.apply(reset());
  a.apply(move_by(master_point, {0, 0.1, 0}));
  a.apply(undo());
  a.apply(undo());
  MeshEditor b(model);
  b.apply(move_by(1, {0.1, 0, 0}, "drag"));
  b.apply(move_by(1, {0.1, 0, 0}, "drag"));
  b.apply(reset());
  b.apply(scale(3, {1.2, 1, 0.9}));
  TwistOptions options;
  for (std::uint32_t v = 0; v < model.mesh.vertex_count(); v += 2) {
    options.region.mask_vertices.push_back(v);
  }
  options.region.mask_sphere = TwistSphereMask{{0, 0, 2}, 3};
  b.apply(twist({0, 0, 0.5}, {0, 0, 3.5}, 0.4, "scrub", options));
  EXPECT_FALSE(b.apply(twist({0, 0, 0.5}, {0, 0, 3.5}, 0.8, "scrub", options)).changed.empty());
  return {a.save_state(), b.save_state()};
}

TEST(MeshEditor, EveryTruncatedStateIsRefusedAndChangesNothing) {
  const DeformationModel model = small_model();
  for (const std::string& blob : rich_states(model)) {
    MeshEditor editor(model);
    editor.apply(move_by(4, {0, 0.2, 0}));
    editor.apply(twist({0, 0, 1}, {0, 0, 3}, 0.5, "open"));
    const std::string before = editor.save_state();
    const Snapshot unchanged = snapshot(editor);
    for (std::size_t length = 0; length < blob.size(); ++length) {
      EXPECT_THROW(editor.load_state(std::string_view(blob).substr(0, length)),
                   std::invalid_argument)
          << "cut at " << length << " of " << blob.size();
      ASSERT_TRUE(editor.save_state() == before) << "changed by a blob cut at " << length;
    }
    EXPECT_THROW(editor.load_state(blob + '\0'), std::invalid_argument) << "a byte past the end";
    expect_same(snapshot(editor), unchanged, "after the refused blobs");
    EXPECT_EQ(editor.revision(), 2u);
    // The gesture is still open: a scrub joins it, and two undos go back to rest.
    editor.apply(twist({0, 0, 1}, {0, 0, 3}, 0.9, "open"));
    editor.apply(undo());
    editor.apply(undo());
    EXPECT_EQ(editor.positions(), model.mesh.positions);
    EXPECT_FALSE(editor.can_undo());
    editor.load_state(blob);
    EXPECT_TRUE(editor.save_state() == blob);
  }
}

/// The message of the std::invalid_argument that load_state throws ("" if none).
std::string refusal(MeshEditor& editor, std::string_view blob) {
  try {
    editor.load_state(blob);
  } catch (const std::invalid_argument& error) {
    return error.what();
  }
  return "";
}

TEST(MeshEditor, StateOfAnotherFormatVersionOrModelIsRefused) {
  const DeformationModel model = small_model();
  MeshEditor editor(model);
  editor.apply(move_by(1, {0.1, 0, 0}));
  const std::string before = editor.save_state();

  std::string blob = before;
  blob[0] ^= 1;
  EXPECT_NE(refusal(editor, blob).find("magic"), std::string::npos);
  blob = before;
  blob[8] = 4;  // the version follows the 8-byte magic
  EXPECT_NE(refusal(editor, blob).find("version"), std::string::npos);

  MeshEditor more_vertices(
      pillar_model(5, PillarOptions{.width = 1, .height = 4, .across = 3, .along = 6}));
  more_vertices.apply(move_by(1, {0.1, 0, 0}));
  EXPECT_NE(refusal(editor, more_vertices.save_state()).find("vertices"), std::string::npos);
  MeshEditor fewer_points(
      pillar_model(4, PillarOptions{.width = 1, .height = 4, .across = 2, .along = 6}));
  EXPECT_NE(refusal(editor, fewer_points.save_state()).find("control points"), std::string::npos);
  EXPECT_NE(refusal(editor, "").find("magic"), std::string::npos);
  EXPECT_TRUE(editor.save_state() == before);
}

/// Runs undo and redo through a loaded editor's history and edits on in its gesture: only
/// CommandError may come out of it.
void exercise(MeshEditor& editor) {
  for (int i = 0; i < 64 && editor.can_undo(); ++i) editor.apply(undo());
  for (int i = 0; i < 64 && editor.can_redo(); ++i) editor.apply(redo());
  for (const Step& step : {Step(twist({0, 0, 0.5}, {0, 0, 3.5}, 0.6, "scrub")),
                           Step(twist({0, 0, 0.5}, {0, 0, 3.5}, 0.2, "scrub")),
                           Step(move_by(master_point, {0.1, 0, 0}, "scrub")), Step(undo())}) {
    run(editor, step);
  }
  EXPECT_GE(editor.memory_bytes(), editor.history_bytes());
  editor.save_state();
}

TEST(MeshEditor, CorruptStatesNeverCrash) {
  const DeformationModel model = small_model();
  std::mt19937 random(5);
  int loaded = 0, refused = 0;
  for (const std::string& blob : rich_states(model)) {
    for (int trial = 0; trial < 1500; ++trial) {
      std::string bad = blob;
      for (int flips = 1 + random() % 4; flips > 0; --flips) {
        bad[random() % bad.size()] ^= static_cast<char>(1 + random() % 255);
      }
      MeshEditor editor(model);
      const std::string before = editor.save_state();
      try {
        editor.load_state(bad);
      } catch (const std::invalid_argument&) {
        ++refused;
        ASSERT_TRUE(editor.save_state() == before) << "trial " << trial;
        continue;
      }
      ++loaded;
      exercise(editor);
    }
  }
  EXPECT_GT(refused, 0);
  EXPECT_GT(loaded, 0);
  // Random bytes after a good header.
  const std::string header = rich_states(model)[0].substr(0, 20);
  for (int trial = 0; trial < 300; ++trial) {
    std::string bad = header;
    for (int i = 0, n = random() % 400; i < n; ++i) bad += static_cast<char>(random());
    MeshEditor editor(model);
    EXPECT_THROW(editor.load_state(bad), std::invalid_argument);
  }
}

/// positions_at(r) for r = 0 .. the current revision + 2: exactly the revisions in `kept` give
/// positions, those recorded at r bit for bit; the others nullopt. The editor is unchanged.
void expect_positions_at(const MeshEditor& editor, const std::vector<std::vector<float>>& at,
                         const std::set<std::uint64_t>& kept, const std::string& what) {
  const Snapshot before = snapshot(editor);
  for (std::uint64_t r = 0; r <= editor.revision() + 2; ++r) {
    const std::optional<std::vector<float>> positions = editor.positions_at(r);
    EXPECT_EQ(positions.has_value(), kept.count(r) == 1) << what << ": revision " << r;
    if (positions && r < at.size()) {
      EXPECT_TRUE(same_bits(*positions, at[r])) << what << ": revision " << r;
    }
  }
  EXPECT_FALSE(editor.positions_at(std::numeric_limits<std::uint64_t>::max()).has_value());
  expect_same(snapshot(editor), before, what + ": positions_at changed the editor");
}

TEST(MeshEditor, PositionsAtEveryRevisionInTheHistoryBitForBit) {
  MeshEditor editor(pillar_model(), EditorOptions{6, std::size_t{1} << 30});
  std::vector<std::vector<float>> at{editor.positions()};  // at[r]: the positions at revision r
  const auto apply = [&](const Command& command) {
    editor.apply(command);
    ASSERT_EQ(editor.revision(), at.size());
    at.push_back(editor.positions());
  };
  expect_positions_at(editor, at, {0}, "at rest");
  apply(move_by(0, {0.1, 0, 0}));               // 1
  apply(move_by(3, {0, 0.2, 0.1}));             // 2
  apply(rotate(2, {0, 0, 1}, 0.4));             // 3
  apply(twist({0, 0, 0.5}, {0, 0, 3.5}, 1.2));  // 4
  for (int k = 1; k <= 3; ++k) {                // 5, 6, 7: one drag
    apply(move_to(4, {0.1 * k, 0, 3.5}, "drag"));
  }
  apply(twist({0, 0, 1}, {0, 0, 3}, 0.3, "scrub"));  // 8, 9: one scrub
  apply(twist({0, 0, 1}, {0, 0, 3}, 0.9, "scrub"));
  expect_positions_at(editor, at, {0, 1, 2, 3, 4, 7, 9}, "gesture open");
  apply(scale(1, {1.5, 1, 0.8}));  // 10: the seventh entry drops the first (limit 6)
  apply(undo());                   // 11: the state of 9
  apply(undo());                   // 12: the state of 7
  // Undo reaches 2, 3, 4 and 7 (and 1, the state before the oldest entry kept), redo 9 and 10;
  // 0 was dropped, 5, 6 and 8 were inside gestures, 11 was left by the next undo.
  expect_positions_at(editor, at, {1, 2, 3, 4, 7, 9, 10, 12}, "after two undos");
  EXPECT_TRUE(same_bits(*editor.positions_at(12), *editor.positions_at(7)));

  apply(move_by(master_point, {0.05, -0.05, 0.02}));  // 13: clears the redo stack
  expect_positions_at(editor, at, {1, 2, 3, 4, 7, 13}, "a new edit after the undos");
  apply(reset());  // 14
  apply(undo());   // 15: the state of 13; the reset is on the redo stack
  expect_positions_at(editor, at, {1, 2, 3, 4, 7, 13, 14, 15}, "reset undone");
  apply(redo());  // 16
  expect_positions_at(editor, at, {1, 2, 3, 4, 7, 13, 14, 16}, "reset redone");

  EXPECT_GT(editor.drop_oldest_history(1), 0u);  // drops the entry of 2: 1 goes, 2 stays
  expect_positions_at(editor, at, {2, 3, 4, 7, 13, 14, 16}, "oldest entry dropped");

  // A loaded state knows its own revision; which revision each entry showed is not saved.
  MeshEditor loaded(pillar_model());
  loaded.load_state(editor.save_state());
  expect_positions_at(loaded, at, {16}, "loaded");
  loaded.apply(undo());  // 17: the state of 13, now reachable by redo under 16
  at.push_back(loaded.positions());
  expect_positions_at(loaded, at, {16, 17}, "loaded, then undone");
}

TEST(MeshEditor, PositionsAtMatchesWhatEachRevisionShowedInARandomSession) {
  const DeformationModel model = pillar_model();
  for (const std::uint32_t seed : {3u, 17u, 29u}) {
    MeshEditor editor(model, EditorOptions{25, std::size_t{1} << 30});
    std::vector<std::vector<float>> at{editor.positions()};
    std::size_t found = 0;
    const std::vector<Step> steps = random_session(seed, 200, model.mesh.vertex_count());
    for (std::size_t i = 0; i < steps.size(); ++i) {
      run(editor, steps[i]);
      if (editor.revision() == at.size()) at.push_back(editor.positions());
      ASSERT_EQ(editor.revision() + 1, at.size());
      if (i % 10 != 9) continue;
      for (std::uint64_t r = 0; r < at.size(); ++r) {
        const std::optional<std::vector<float>> positions = editor.positions_at(r);
        if (!positions) continue;
        ++found;
        ASSERT_TRUE(same_bits(*positions, at[r]))
            << "seed " << seed << ", revision " << r << ", at step " << i;
      }
      ASSERT_TRUE(editor.positions_at(editor.revision()).has_value());
    }
    EXPECT_GT(found, 5 * at.size() / 10) << "seed " << seed;
  }
}

// --- history entries' info -----------------------------------------------------------------

HistoryEntryInfo entry_info(std::uint64_t revision, std::string op, std::uint32_t commands,
                            std::optional<std::string> author) {
  return HistoryEntryInfo{revision, std::move(op), commands, std::move(author)};
}

TEST(MeshEditor, HistoryEntriesTellRevisionOpCommandCountAndAuthor) {
  MeshEditor editor(pillar_model());
  EXPECT_TRUE(editor.undo_entries().empty());
  EXPECT_TRUE(editor.redo_entries().empty());
  editor.apply(move_by(0, {0.1, 0, 0}), "s1");                        // 1
  editor.apply(twist({0, 0, 0.5}, {0, 0, 3.5}, 0.3, "scrub"), "s2");  // 2
  editor.apply(twist({0, 0, 0.5}, {0, 0, 3.5}, 0.6, "scrub"), "s1");  // 3: joins
  editor.apply(move_by(2, {0, 0.1, 0}, "scrub"), "s1");               // 4: joins
  // The open gesture is on the undo stack already, with what it holds so far.
  EXPECT_EQ(editor.undo_entries().back(), entry_info(4, "twist", 3, "s2"));
  editor.apply(rotate(3, {0, 0, 1}, 0.2));                     // 5: no author
  editor.apply(reset(), "http");                               // 6
  editor.apply(scale(1, {1.2, 1, 1}), std::string(100, 'a'));  // 7: cut to 64
  const std::vector<HistoryEntryInfo> expected{
      entry_info(1, "move", 1, "s1"), entry_info(4, "twist", 3, "s2"),
      entry_info(5, "rotate", 1, std::nullopt), entry_info(6, "reset", 1, "http"),
      entry_info(7, "scale", 1, std::string(max_author_bytes, 'a'))};
  EXPECT_EQ(editor.undo_entries(), expected);
  EXPECT_TRUE(editor.redo_entries().empty());

  // Undo moves the newest entry to the redo stack and says which; redo brings it back.
  const EditResult undone = editor.apply(undo(), "s9");  // 8
  ASSERT_TRUE(undone.undone.has_value());
  EXPECT_FALSE(undone.redone.has_value());
  EXPECT_EQ(*undone.undone, expected[4]);
  const EditResult undone_reset = editor.apply(undo());  // 9
  EXPECT_EQ(*undone_reset.undone, expected[3]);
  EXPECT_EQ(editor.undo_entries(),
            std::vector<HistoryEntryInfo>(expected.begin(), expected.begin() + 3));
  EXPECT_EQ(editor.redo_entries(), (std::vector<HistoryEntryInfo>{expected[3], expected[4]}))
      << "next redo first";
  const EditResult redone = editor.apply(redo());  // 10
  ASSERT_TRUE(redone.redone.has_value());
  EXPECT_FALSE(redone.undone.has_value());
  EXPECT_EQ(*redone.redone, expected[3]) << "an entry keeps the revision of the state it made";
  EXPECT_EQ(editor.redo_entries(), std::vector<HistoryEntryInfo>{expected[4]});
  // A refused command changes no entry; a new edit clears the redo stack.
  EXPECT_THROW(editor.apply(move_by(99, {0.1, 0, 0}), "s5"), CommandError);
  EXPECT_EQ(editor.undo_entries().size(), 4u);
  editor.apply(move_by(4, {0.1, 0, 0}), "s5");  // 11
  EXPECT_TRUE(editor.redo_entries().empty());
  EXPECT_EQ(editor.undo_entries().back(), entry_info(11, "move", 1, "s5"));
  // Edits and undo results only: a plain edit's result names no entry.
  EXPECT_FALSE(editor.apply(move_by(4, {0.1, 0, 0})).undone.has_value());
}

TEST(MeshEditor, HistoryBoundsDropTheOldestEntriesWithTheirInfo) {
  MeshEditor editor(pillar_model(), EditorOptions{3, std::size_t{1} << 30});
  const std::vector<std::string> authors{"s0", "s1", "s2", "s3", "s4"};
  for (std::uint32_t k = 0; k < 5; ++k) editor.apply(move_by(k, {0.1, 0, 0}), authors[k]);
  EXPECT_EQ(editor.undo_entries(), (std::vector<HistoryEntryInfo>{entry_info(3, "move", 1, "s2"),
                                                                  entry_info(4, "move", 1, "s3"),
                                                                  entry_info(5, "move", 1, "s4")}));
  editor.drop_oldest_history(1);
  EXPECT_EQ(editor.undo_entries().front(), entry_info(4, "move", 1, "s3"));
}

/// `blob` (save_state's, version 2, without an active twist) as format version 1 wrote it:
/// the entries without their info.
std::string as_version_1(const std::string& blob, std::size_t vertex_count,
                         std::size_t point_count) {
  std::size_t at = 8;
  std::string out = blob.substr(0, 8);
  const std::uint32_t version = 1;
  out.append(reinterpret_cast<const char*>(&version), 4);
  at += 4;
  const auto u32 = [&](std::size_t where) {
    std::uint32_t x;
    std::memcpy(&x, blob.data() + where, 4);
    return std::size_t{x};
  };
  std::size_t header = 4 + 4 + 8 + 12 * vertex_count + 48 * point_count + 3;
  header += 4 + u32(at + header);
  out += blob.substr(at, header);
  at += header;
  for (int stack = 0; stack < 2; ++stack) {
    std::uint64_t count;
    std::memcpy(&count, blob.data() + at, 8);
    out += blob.substr(at, 8);
    at += 8;
    for (std::uint64_t i = 0; i < count; ++i) {
      const std::size_t start = at;
      const bool all = blob[at] != 0;
      at += 1;
      if (all) {
        at += 12 * vertex_count;
      } else {
        at += 4 + 16 * u32(at);
      }
      at += 4 + 52 * u32(at);
      out += blob.substr(start, at - start);
      at += 8 + 1 + 4 + 1;  // the info: revision, op, commands, has_author
      at += 4 + u32(at);
    }
  }
  EXPECT_EQ(blob[at], 0) << "has_kept (version 3)";
  EXPECT_EQ(at + 1, blob.size());
  return out;
}

TEST(MeshEditor, SavedStateKeepsTheEntriesInfoAndVersion1StatesStillLoad) {
  const DeformationModel model = pillar_model();
  MeshEditor editor(model);
  editor.apply(move_by(0, {0.1, 0, 0}), "s1");
  editor.apply(move_to(1, {0.2, 0, 1}, "drag"), "s2");
  editor.apply(move_to(1, {0.3, 0, 1}, "drag"), "s2");
  editor.apply(reset(), "http");
  editor.apply(rotate(3, {0, 0, 1}, 0.2));
  editor.apply(undo());
  const std::string blob = editor.save_state();

  MeshEditor loaded{DeformationModel(model)};
  loaded.load_state(blob);
  EXPECT_EQ(loaded.undo_entries(), editor.undo_entries());
  EXPECT_EQ(loaded.redo_entries(), editor.redo_entries());
  EXPECT_EQ(*loaded.apply(undo()).undone, entry_info(4, "reset", 1, "http"));
  EXPECT_EQ(*loaded.apply(redo()).redone, entry_info(4, "reset", 1, "http"));

  // Version 1: the same state, the entries' info unknown but for a reset's op.
  const std::string old = as_version_1(blob, model.mesh.vertex_count(), 2 * 5 + 1);
  MeshEditor from_old{DeformationModel(model)};
  from_old.load_state(old);
  EXPECT_TRUE(same_state(editor, from_old));
  const HistoryEntryInfo unknown{};
  HistoryEntryInfo unknown_reset;
  unknown_reset.op = "reset";
  EXPECT_EQ(from_old.undo_entries(),
            (std::vector<HistoryEntryInfo>{unknown, unknown, unknown_reset}));
  EXPECT_EQ(from_old.redo_entries(), std::vector<HistoryEntryInfo>{unknown});
  // Saved again, it is a version 3 blob that keeps "unknown"; new entries have their info.
  from_old.apply(move_by(2, {0.1, 0, 0}), "s7");
  MeshEditor again{DeformationModel(model)};
  again.load_state(from_old.save_state());
  EXPECT_EQ(again.undo_entries(), from_old.undo_entries());
  EXPECT_EQ(again.undo_entries().back(), entry_info(7, "move", 1, "s7"));

  // A version 3 blob with a bad op or an author over the bound is refused.
  std::string bad = blob;
  // The last entry, no author, then has_kept.
  const std::size_t op_at = blob.size() - 1 - 4 - 1 - 4 - 1;
  ASSERT_EQ(bad[op_at], 2) << "the redo entry is a rotate";
  bad[op_at] = 9;
  EXPECT_THROW(loaded.load_state(bad), std::invalid_argument);
  bad[op_at] = 5;  // reset, but not of every vertex
  EXPECT_THROW(loaded.load_state(bad), std::invalid_argument);
}

}  // namespace
}  // namespace deformd
