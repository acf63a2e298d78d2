#pragma once
// Edit commands as plain values: what `deformd apply`, the HTTP API and the WebSocket send.
// protocol/ turns JSON into these; MeshEditor applies them.

#include <cstdint>
#include <optional>
#include <string>
#include <variant>
#include <vector>

#include "mesh.hpp"
#include "twist.hpp"

namespace deformd {

/// One control point of a move: to an absolute position, or by a displacement.
struct PointMove {
  std::uint32_t id = 0;
  bool relative = false;  ///< true: `value` is "by", false: "to"
  Vec3d value{0, 0, 0};
};

struct MoveCommand {
  std::vector<PointMove> points;
};

/// Turns the frames of `points` by R, the rotation about `axis` by `angle` radians: each frame
/// M <- R M. Without a pivot the points stay where they are (each turns about itself); with one,
/// each point's position p also turns about it: p <- pivot + R (p - pivot), so that turning
/// every control point about a pivot turns the whole mesh rigidly about it (rows of W sum to 1).
struct RotateCommand {
  std::vector<std::uint32_t> points;  ///< at least one; each once
  Vec3d axis{0, 0, 1};
  double angle = 0;
  std::optional<Vec3d> pivot;
};

/// Scales the frames of `points` by `factors` (x, y, z; uniform when all equal): each frame
/// M <- diag(f) M. With a pivot, each point's position p also scales about it:
/// p <- pivot + diag(f) (p - pivot); without, the points stay where they are.
struct ScaleCommand {
  std::vector<std::uint32_t> points;  ///< at least one; each once
  Vec3d factors{1, 1, 1};
  std::optional<Vec3d> pivot;
};

struct TwistCommand {
  TwistAxis axis;
  TwistOptions options;
};

struct UndoCommand {};
struct RedoCommand {};
struct ResetCommand {};

using CommandBody = std::variant<MoveCommand, RotateCommand, ScaleCommand, TwistCommand,
                                 UndoCommand, RedoCommand, ResetCommand>;

/// A command and the interactive gesture it belongs to, if any: consecutive commands with the
/// same gesture id form one history entry.
struct Command {
  CommandBody body;
  std::optional<std::string> gesture;
};

}  // namespace deformd
