// core/coalesce.hpp: a superseded command may be dropped, since applying the later one alone
// gives what applying both gives (checked against MeshEditor itself); other pairs never are.

#include "core/coalesce.hpp"

#include <gtest/gtest.h>

#include <cmath>
#include <string>

#include "core/editor.hpp"
#include "core/generate.hpp"
#include "core/model.hpp"

namespace deformd {
namespace {

const DeformationModel& pillar() {
  static const DeformationModel model = [] {
    ModelOptions options;
    options.control_points.inner_count = 16;
    options.control_points.outer_count = 16;
    return precompute_model(make_square_pillar(), options);
  }();
  return model;
}

Command move_to(std::uint32_t id, Vec3d to, std::optional<std::string> gesture = "drag") {
  return Command{MoveCommand{{PointMove{id, false, to}}}, std::move(gesture)};
}

Command move_by(std::uint32_t id, Vec3d by, std::optional<std::string> gesture = "drag") {
  return Command{MoveCommand{{PointMove{id, true, by}}}, std::move(gesture)};
}

Command twist(double angle, std::optional<std::string> gesture = "scrub", double top = 3.5) {
  TwistCommand t;
  t.axis.from = {0, 0, 0.5};
  t.axis.to = {0, 0, top};
  t.options.end_angle = angle;
  return Command{t, std::move(gesture)};
}

TEST(Supersedes, OnlyLaterCommandsOfTheSameGestureAndShape) {
  EXPECT_TRUE(supersedes(move_to(3, {0, 0, 1}), move_to(3, {0, 0, 2})));
  EXPECT_TRUE(supersedes(twist(0.5), twist(0.2)));
  // Another gesture, no gesture, other points, relative moves, another axis: never.
  EXPECT_FALSE(supersedes(move_to(3, {0, 0, 1}, "other"), move_to(3, {0, 0, 2})));
  EXPECT_FALSE(
      supersedes(move_to(3, {0, 0, 1}, std::nullopt), move_to(3, {0, 0, 2}, std::nullopt)));
  EXPECT_FALSE(supersedes(move_to(4, {0, 0, 1}), move_to(3, {0, 0, 2})));
  EXPECT_FALSE(supersedes(move_by(3, {0, 0, 1}), move_by(3, {0, 0, 2})));
  EXPECT_FALSE(supersedes(move_to(3, {0, 0, 1}), move_by(3, {0, 0, 2})));
  EXPECT_FALSE(supersedes(twist(0.5, "scrub", 3.0), twist(0.2)));
  EXPECT_FALSE(supersedes(twist(0.5), move_to(3, {0, 0, 2}, "scrub")));
  Command rotate{RotateCommand{{3}, {0, 0, 1}, 0.5, std::nullopt}, "drag"};
  EXPECT_FALSE(supersedes(rotate, rotate));
  Command two_points = move_to(3, {0, 0, 1});
  std::get<MoveCommand>(two_points.body).points.push_back(PointMove{4, false, {1, 0, 0}});
  EXPECT_FALSE(supersedes(two_points, move_to(3, {0, 0, 1})));
  EXPECT_TRUE(supersedes(two_points, two_points));
}

/// Applies `earlier` then `later` to one editor and `later` alone to another: the same poses,
/// positions within `tolerance` (0: bit for bit) and history.
void expect_same(const std::vector<Command>& before, const Command& earlier, const Command& later,
                 float tolerance) {
  ASSERT_TRUE(supersedes(later, earlier));
  MeshEditor both(pillar()), alone(pillar());
  for (const Command& c : before) {
    both.apply(c);
    alone.apply(c);
  }
  both.apply(earlier);
  both.apply(later);
  alone.apply(later);
  for (std::uint32_t j = 0; j < both.control_points().size(); ++j) {
    EXPECT_EQ(both.pose(j).position, alone.pose(j).position) << j;
    EXPECT_EQ(both.pose(j).frame, alone.pose(j).frame) << j;
  }
  ASSERT_EQ(both.positions().size(), alone.positions().size());
  float worst = 0;
  for (std::size_t i = 0; i < both.positions().size(); ++i) {
    worst = std::max(worst, std::abs(both.positions()[i] - alone.positions()[i]));
  }
  EXPECT_LE(worst, tolerance);
  // One history entry for the gesture either way: one undo gives the same state back.
  both.apply(Command{UndoCommand{}, std::nullopt});
  alone.apply(Command{UndoCommand{}, std::nullopt});
  EXPECT_EQ(both.positions(), alone.positions());
  EXPECT_EQ(both.can_undo(), alone.can_undo());
}

TEST(Supersedes, TheLaterCommandAloneGivesTheSameMesh) {
  // A drag: the same poses, the positions up to rounding (eq. (3) added from other poses).
  expect_same({}, move_to(5, {0.1, 0.2, 1.5}), move_to(5, {0.3, -0.1, 2.0}), 1e-5f);
  // A drag that continues a gesture begun before.
  expect_same({move_to(5, {0.0, 0.1, 1.2})}, move_to(5, {0.1, 0.2, 1.5}),
              move_to(5, {0.3, -0.1, 2.0}), 1e-5f);
  // A twist scrub: bit for bit, as the first twist of the gesture and within one.
  expect_same({}, twist(0.4), twist(1.1), 0);
  expect_same({twist(0.2)}, twist(0.4), twist(1.1), 0);
  // After a move in the gesture, the twist starts from the moved positions either way.
  expect_same({move_to(5, {0.1, 0.2, 1.5}, "scrub")}, twist(0.4), twist(1.1), 0);
}

}  // namespace
}  // namespace deformd
