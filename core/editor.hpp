#pragma once
// A mesh being edited: current positions, control point poses, and the per-mesh history
// (undo, redo, reset, gestures). The one place where commands change a mesh.

#include <cstddef>
#include <cstdint>
#include <memory>
#include <optional>
#include <stdexcept>
#include <string>
#include <string_view>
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

/// The longest open gesture id that save_state() writes (and load_state() reads).
inline constexpr std::size_t max_saved_gesture_bytes = 65536;

/// History bounds: past either, the oldest entries are dropped (the newest is always kept).
struct EditorOptions {
  std::size_t max_history_entries = 1000;
  std::size_t max_history_bytes = std::size_t{256} << 20;  ///< as history_bytes() counts
};

/// The longest author a history entry keeps (MeshEditor::apply's `author`): a longer one is cut
/// to this many bytes (core does not interpret it; callers give short ids).
inline constexpr std::size_t max_author_bytes = 64;

/// What one undo or redo history entry is (MeshEditor::undo_entries, redo_entries).
/// The fields are unknown (nullopt, "", 0) only for entries read by load_state from a blob of
/// format version 1, which did not hold them (a reset's op is known there).
struct HistoryEntryInfo {
  /// The revision of the state the entry made: that of its last command (a gesture's last).
  std::optional<std::uint64_t> revision;
  std::string op;              ///< its first command's: "move", "rotate", "scale", "twist", "reset"
  std::uint32_t commands = 0;  ///< the commands it holds (a gesture holds several)
  std::optional<std::string> author;  ///< its first command's author (cut as above)

  bool operator==(const HistoryEntryInfo&) const = default;
};

/// What a command changed.
struct EditResult {
  std::uint64_t revision = 0;  ///< the editor's revision after the command
  bool all_changed = false;    ///< every vertex may have changed (reset, undo of a reset, ...)
  std::vector<std::uint32_t> changed;  ///< otherwise: the vertices that changed, each once
  /// undo: the entry it took back (now the next redo); redo: the entry it brought back.
  std::optional<HistoryEntryInfo> undone, redone;
  /// A twist took a kept region (the previous twist's, its gesture's or twist_preview()'s)
  /// instead of finding it. A command log records this, so that a replay takes it too.
  bool kept_region = false;
};

/// Whether a twist may take a kept region (MeshEditor::apply).
enum class KeptRegions {
  /// The editor's rule: a twist that fits a kept region takes it (commands as they come).
  taken,
  /// Every twist finds its region anew, as before the rule existed: the replay of a log
  /// record without "kept_region" (protocol/log_record.hpp).
  ignored,
};

/// Applies commands to one mesh. Order of combination (deterministic): every command acts on
/// the mesh as it is now. A move/rotate/scale adds the change of eq. (3) that its new poses
/// cause (computed on the rest mesh); a twist turns the current positions about its axis.
/// A history entry stores one copy of what it touched: the values of the other side (before
/// values while it can be undone, after values while it can be redone); undo and redo swap them
/// with the current positions and poses, so both restore exactly (bit for bit), at a cost in
/// proportion to what the entry touched. An entry holds 16 bytes a vertex (an id and 3 floats;
/// a reset: 12 bytes a vertex of the mesh, no ids) and 52 a control point, plus a fixed part.
/// Bytes a MeshEditor holds, by what holds them (the capacities of its arrays; per vertex at V
/// vertices, F faces, N weights: docs/BENCHMARKS.md, Memory of a ready mesh).
struct EditorMemory {
  std::size_t rest_mesh = 0;  ///< the rest mesh: positions, normals (12 V each), triangles (12 F)
  std::size_t positions = 0;  ///< the current positions (12 V)
  std::size_t weights = 0;    ///< W by control point, CSC (8 N + offsets)
  /// The deformer's own copy of the rest positions (12 V), its control points and their poses,
  /// and its per-vertex touch markers (4 V).
  std::size_t deformer = 0;
  std::size_t markers = 0;  ///< the editor's per-vertex (8 V) and per-point markers
  /// The gesture twist's source positions (12 V once a twist ran), its region and the region
  /// kept for the next twist (20 B a region vertex each).
  std::size_t twist = 0;
  std::size_t history = 0;  ///< undo and redo entries (history_bytes())
  std::size_t fixed = 0;    ///< the editor's state object itself

  std::size_t total() const {
    return rest_mesh + positions + weights + deformer + markers + twist + history + fixed;
  }
};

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
  /// W by control point (CSC, as ControlPointDeformer::columns: point j's vertices, ascending,
  /// and their weights). Commands never change W: the spans stay valid and their values the
  /// same for the editor's life (a move or load_state of the editor keeps them).
  ControlPointDeformer::Columns weight_columns() const;
  const PrecomputeTimings& timings() const;
  /// Current positions, 3*V floats.
  const std::vector<float>& positions() const;
  const PointPose& pose(std::uint32_t point) const;
  std::uint64_t revision() const;
  bool can_undo() const;
  bool can_redo() const;
  /// The undo stack's entries, oldest first; the last (the open entry of a gesture while it is
  /// open) is the one the next undo takes back.
  std::vector<HistoryEntryInfo> undo_entries() const;
  /// The redo stack's entries, the next redo first.
  std::vector<HistoryEntryInfo> redo_entries() const;

  /// The positions (3*V floats) the mesh had at `revision`, bit for bit, when that state is
  /// still in the history; nullopt otherwise. Changes nothing: the result is a copy, made by
  /// writing the entries' stored values over the current positions (a cost in proportion to
  /// the entries between the two states, plus the copy).
  /// Still in the history means one of:
  /// - the current revision;
  /// - the revision of an edit (move, rotate, scale, twist, reset; for a gesture, its last
  ///   command) whose entry is on the undo stack (its after state: reachable by undo) or on
  ///   the redo stack (reachable by redo), or the revision of the edit that made the state
  ///   before the oldest undo entry (0 until an entry is dropped from the front);
  /// - after load_state, only the loaded revision and the revisions applied since (the blob
  ///   does not say which revision each entry showed).
  /// Not in it: revisions above the current one; a revision made by undo or redo once the mesh
  /// has left it (the same state may still be there under its edit's revision); the earlier
  /// commands of a gesture (only its last state is kept); the state before an entry dropped by
  /// the history bounds or drop_oldest_history; states on a redo stack that a new edit cleared.
  std::optional<std::vector<float>> positions_at(std::uint64_t revision) const;

  /// Applies `command`. Throws CommandError for a command that does not fit this mesh
  /// (unknown control point, zero-length axis, nothing to undo, ...) or whose result would put a
  /// vertex at a non-finite position (a pose or twist beyond the float range: "bad_argument");
  /// then nothing changed: positions, poses, revision and history (an open gesture stays open).
  /// - move: pose position = old + by, or = to (entries in order, a point may repeat);
  ///   rotate: for each of its points (at least one, each once, else "bad_argument") frame
  ///   M <- R(axis, angle) M and, with a pivot c, position p <- c + R (p - c); scale: likewise
  ///   with diag(f). Each new pose is computed in double from the float one and rounded once;
  ///   all of a command's points change together (one revision, one history entry). Costs in
  ///   proportion to the vertices in the changed points' columns.
  /// - twist: region (twist_region) on the current positions, then apply_twist. A twist that
  ///   does not join a gesture's twist and comes right after a twist (the revision that twist
  ///   made) about the same axis (same_twist_axis) with the same region options (==) takes that
  ///   twist's region instead of finding it on the twisted positions (a twist about an axis keeps
  ///   every vertex's t and distance from it, and the region's weights stay those of the first
  ///   twist: two twists in a row act as one of their summed angles, up to rounding). So does
  ///   the first twist of a new gesture after a scrub about the same axis. Otherwise a kept
  ///   twist_preview() region of this revision is taken, else the region is found.
  /// - Commands carrying the same gesture id as the open entry join it (a drag, a twist scrub;
  ///   before values are recorded at first touch). Within a gesture a twist is absolute: a
  ///   later twist with the same axis and the same options except start/end angle re-applies
  ///   from the positions before the gesture's first twist with the region kept (cost in
  ///   proportion to the region); another axis or options restores those positions and twists
  ///   anew. A move/rotate/scale in the gesture ends that: a later twist starts from there.
  /// - A command without gesture or with another gesture id, undo, redo and reset close the
  ///   open gesture. reset is an undoable entry (every vertex, all_changed).
  /// - A command that starts an entry gives it its op and `author` (an opaque name of who sent
  ///   it, e.g. a session id; core does not interpret it; cut to max_author_bytes); every command
  ///   applied into an entry counts in its `commands` and sets its revision. undo and redo say
  ///   which entry they moved (EditResult::undone, redone).
  /// Not thread-safe: one caller at a time per editor.
  /// `kept_regions`: KeptRegions::ignored makes a twist find its region anew even where it
  /// fits a kept one (the replay of a record that says it did not take one).
  EditResult apply(const Command& command, std::optional<std::string_view> author = std::nullopt,
                   KeptRegions kept_regions = KeptRegions::taken);

  /// The region `command` (a twist; its angles are not used) would take now if it does not join
  /// a gesture's twist: the previous twist's region when apply() would take it, else
  /// twist_region as apply() finds it on the current positions. Kept until the revision changes:
  /// the next twist at this revision with the same axis and region options (==) that does not
  /// join a gesture's twist takes it instead of finding it again (the positions it is found on
  /// are those it would be found on), so a preview costs the first twist nothing. A second call
  /// for the same twist returns the kept region. Throws CommandError as apply() does for the
  /// region ("bad_argument", "too_large"); changes no positions, poses, revision or history.
  /// The reference is valid until the next call of a non-const member.
  const TwistRegion& twist_preview(const TwistCommand& command);

  /// Closes the open gesture, if any (a later command with the same id starts a new entry).
  void end_gesture();

  /// Bytes held by the history: undo entries (the open one included, with the room its arrays
  /// have grown to) and the redo stack.
  std::size_t history_bytes() const;
  /// Drops the oldest undo entries until at least `bytes` are freed or only the newest closed
  /// entry (and the open one) is left; returns the bytes freed. For a memory budget.
  std::size_t drop_oldest_history(std::size_t bytes);
  /// Bytes held, by part; memory_bytes() is their total.
  EditorMemory memory() const;
  std::size_t memory_bytes() const { return memory().total(); }

  /// The editor's whole mutable state as a binary blob, for a snapshot: the revision, the
  /// current positions, every control point's pose, the undo history (the open entry
  /// included) with each entry's HistoryEntryInfo, the redo stack, the open entry and gesture
  /// with its id, the open gesture's twist (axis, options with masks, region, and the positions
  /// a scrub restarts from), and the region kept for the next twist (apply, twist_preview) when
  /// it is of the current revision. Not the model (rest mesh, control points, weights) nor the
  /// EditorOptions: the blob is for load_state of an editor of the same model. Little-endian,
  /// starting with a magic and a format version (the layout is described in editor.cpp). Cost: one
  /// copy of what is held, about 12 bytes a vertex plus 48 a control point plus what
  /// history_bytes() counts. Throws std::length_error when the open gesture's id is longer than
  /// max_saved_gesture_bytes.
  std::string save_state() const;

  /// Replaces all of the editor's mutable state by `blob`, from save_state() of an editor of
  /// the same model. From then on the editor behaves exactly as the saved one did: the same
  /// positions and poses bit for bit, the same revision, undo and redo with the same results,
  /// and the open gesture continues (a twist scrub in it restarts from the same positions).
  /// The history is taken as stored; this editor's EditorOptions bound it from the next entry
  /// that closes. Only the vertex and control point counts identify the model: a blob of
  /// another model with the same counts loads, and later edits then follow this model.
  /// A blob of format version 1 (before entries held their HistoryEntryInfo) still loads: its
  /// entries' info is unknown (a reset's op aside).
  /// Validates all of the blob before changing anything: magic, version, the counts, every
  /// length against the bytes left before allocating, every vertex and control point id in
  /// range and once per entry, the flags' consistency (an open gesture has an open entry, a
  /// twist an open gesture, an open entry an empty redo stack, a reset is never open), the
  /// twist's axis and options as a twist command checks them, its region's ids ascending and
  /// in the open entry; floats are otherwise taken as stored. Throws std::invalid_argument
  /// naming what is wrong for a bad blob (std::bad_alloc if memory runs out), and then nothing
  /// changed. Safe on any bytes.
  void load_state(std::string_view blob);

 private:
  struct State;
  std::unique_ptr<State> state_;
};

}  // namespace deformd
