#pragma once
// A mesh being edited: current positions, control point poses, and the per-mesh history
// (undo, redo, reset, gestures). The one place where commands change a mesh.

#include <cstddef>
#include <cstdint>
#include <memory>
#include <stdexcept>
#include <string>
#include <vector>

#include "commands.hpp"
#include "deform.hpp"
#include "model.hpp"

namespace deformd {

/// A command that cannot be applied; nothing changed. code() is one of the protocol's stable
/// error codes: "bad_argument", "unknown_control_point", "nothing_to_undo", "nothing_to_redo",
/// "too_large" (a paper-mode twist region over max_paper_influence_points).
class CommandError : public std::runtime_error {
 public:
  CommandError(std::string code, const std::string& message)
      : std::runtime_error(message), code_(std::move(code)) {}
  const std::string& code() const { return code_; }

 private:
  std::string code_;
};

/// History bounds: past either, the oldest entries are dropped (the newest is always kept).
struct EditorOptions {
  std::size_t max_history_entries = 1000;
  std::size_t max_history_bytes = std::size_t{256} << 20;  ///< before + after values held
};

/// What a command changed.
struct EditResult {
  std::uint64_t revision = 0;  ///< the editor's revision after the command
  bool all_changed = false;    ///< every vertex may have changed (reset, undo of a reset, ...)
  std::vector<std::uint32_t> changed;  ///< otherwise: the vertices that changed, each once
};

/// Applies commands to one mesh. Order of combination (deterministic): every command acts on
/// the mesh as it is now. A move/rotate/scale adds the change of eq. (3) that its new poses
/// cause (computed on the rest mesh); a twist turns the current positions about its axis.
/// History entries store the before and after state of what they touched, so undo and redo
/// restore positions exactly (bit for bit), at a cost in proportion to what the entry touched.
class MeshEditor {
 public:
  explicit MeshEditor(DeformationModel model, const EditorOptions& options = {});
  ~MeshEditor();
  MeshEditor(MeshEditor&&) noexcept;
  MeshEditor& operator=(MeshEditor&&) noexcept;

  const Mesh& rest_mesh() const;
  const ControlPoints& control_points() const;
  /// Nonzeros of the weights W.
  std::size_t weight_count() const;
  const PrecomputeTimings& timings() const;
  /// Current positions, 3*V floats.
  const std::vector<float>& positions() const;
  const PointPose& pose(std::uint32_t point) const;
  std::uint64_t revision() const;
  bool can_undo() const;
  bool can_redo() const;

  /// Applies `command`. Throws CommandError for a command that does not fit this mesh
  /// (unknown control point, zero-length axis, nothing to undo, ...) or whose result would put a
  /// vertex at a non-finite position (a pose or twist beyond the float range: "bad_argument");
  /// then nothing changed: positions, poses, revision and history (an open gesture stays open).
  /// - move: pose position = old + by, or = to (entries in order, a point may repeat);
  ///   rotate: frame M <- R(axis, angle) M; scale: M <- diag(f) M. Costs in proportion to the
  ///   vertices in the changed points' columns.
  /// - twist: region (twist_region) on the current positions, then apply_twist.
  /// - Commands carrying the same gesture id as the open entry join it (a drag, a twist scrub;
  ///   before values are recorded at first touch). Within a gesture a twist is absolute: a
  ///   later twist with the same axis and the same options except start/end angle re-applies
  ///   from the positions before the gesture's first twist with the region kept (cost in
  ///   proportion to the region); another axis or options restores those positions and twists
  ///   anew. A move/rotate/scale in the gesture ends that: a later twist starts from there.
  /// - A command without gesture or with another gesture id, undo, redo and reset close the
  ///   open gesture. reset is an undoable entry (every vertex, all_changed).
  /// Not thread-safe: one caller at a time per editor.
  EditResult apply(const Command& command);

  /// Closes the open gesture, if any (a later command with the same id starts a new entry).
  void end_gesture();

  /// Bytes held by the history: undo entries (the open one included) and the redo stack.
  std::size_t history_bytes() const;
  /// Drops the oldest undo entries until at least `bytes` are freed or only the newest closed
  /// entry (and the open one) is left; returns the bytes freed. For a memory budget.
  std::size_t drop_oldest_history(std::size_t bytes);
  /// Bytes held in all: the mesh, positions, weights and deformer, markers and history.
  std::size_t memory_bytes() const;

 private:
  struct State;
  std::unique_ptr<State> state_;
};

}  // namespace deformd
