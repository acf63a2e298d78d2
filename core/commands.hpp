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

/// Turns a control point's frame about `axis` (through the point) by `angle` radians.
struct RotateCommand {
  std::uint32_t id = 0;
  Vec3d axis{0, 0, 1};
  double angle = 0;
};

/// Scales a control point's frame by `factors` (x, y, z; uniform when all equal).
struct ScaleCommand {
  std::uint32_t id = 0;
  Vec3d factors{1, 1, 1};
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
