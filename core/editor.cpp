#include "editor.hpp"

#include <algorithm>
#include <array>
#include <cmath>
#include <cstring>
#include <deque>
#include <limits>
#include <optional>
#include <span>
#include <string_view>
#include <type_traits>
#include <utility>

#include "byte_codec.hpp"
#include "vec3.hpp"

namespace deformd {
namespace {

/// An entry's or the base state's revision when it is not known (never one that positions_at
/// matches: it answers a revision above the current one before looking).
constexpr std::uint64_t unknown_revision = std::numeric_limits<std::uint64_t>::max();

/// positions[3 v, 3 v + 3) = values[3 i, 3 i + 3) for each vertices[i] = v.
void write_vertex_values(std::vector<float>& positions, std::span<const std::uint32_t> vertices,
                         std::span<const float> values) {
  for (std::size_t i = 0; i < vertices.size(); ++i) {
    std::copy_n(values.begin() + 3 * i, 3, positions.begin() + 3 * std::size_t{vertices[i]});
  }
}

/// One undoable step, holding one copy of what it touched: the values the other side of the
/// entry has. On the undo stack (the open entry included) `values` and `poses` are the values
/// from before the entry; undo swaps them with the current positions and poses, which leaves
/// the entry holding its after values on the redo stack, and redo swaps them back. Undo and
/// redo go in stack order, so when an entry is swapped the mesh is always on its own side
/// (the after state on the undo stack, the before state on the redo stack): nothing needs to
/// be recorded when an entry closes, and both directions are bit-exact.
/// `revision` names the entry's after state (see State::base_revision).
struct Entry {
  /// reset: `values` holds every vertex (3 V floats, vertex order), `vertices` is empty.
  bool all_vertices = false;
  std::vector<std::uint32_t> vertices;  ///< each once, in order of first touch
  std::vector<float> values;            ///< 3 floats per entry of `vertices`
  std::vector<std::uint32_t> points;    ///< control points whose pose changed, each once
  std::vector<PointPose> poses;         ///< one per entry of `points`
  /// A revision at which the mesh showed the entry's after state: that of the last command
  /// that changed the entry (its own, or the last of its gesture); for an entry read by
  /// load_state, the editor's revision when it holds the current state, else unknown_revision.
  std::uint64_t revision = unknown_revision;

  // What the entry is (HistoryEntryInfo), set by State::note_command; unknown for an entry
  // read from a version 1 blob (made_revision unknown_revision, op unknown_op, commands 0).
  std::uint64_t made_revision = unknown_revision;  ///< the revision its last command made
  std::uint8_t op = 0;                             ///< an index of op_names
  std::uint32_t commands = 0;
  std::optional<std::string> author;  ///< at most max_author_bytes

  /// Bytes held: the struct and its arrays' capacities (closed entries are shrunk to fit, so
  /// then 16 bytes a vertex and 52 a control point), and an author too long to be held inline.
  std::size_t bytes() const {
    return sizeof(Entry) + vertices.capacity() * sizeof(std::uint32_t) +
           values.capacity() * sizeof(float) + points.capacity() * sizeof(std::uint32_t) +
           poses.capacity() * sizeof(PointPose) +
           (author && author->capacity() > std::string().capacity() ? author->capacity() : 0);
  }

  /// Gives back what the arrays hold beyond their sizes (entries grow while open).
  void shrink() {
    auto fit = [](auto& v) {
      if (v.capacity() != v.size()) v.shrink_to_fit();
    };
    fit(vertices);
    fit(values);
    fit(points);
    fit(poses);
  }
};

/// Entry::op: the op of an entry's first command; 0 (unknown_op) only for entries of a version 1
/// blob that are not resets.
constexpr std::uint8_t unknown_op = 0, move_op = 1, rotate_op = 2, scale_op = 3, twist_op = 4,
                       reset_op = 5;
constexpr const char* op_names[] = {"", "move", "rotate", "scale", "twist", "reset"};

HistoryEntryInfo info_of(const Entry& entry) {
  HistoryEntryInfo info;
  if (entry.made_revision != unknown_revision) info.revision = entry.made_revision;
  info.op = op_names[entry.op];
  info.commands = entry.commands;
  info.author = entry.author;
  return info;
}

/// The twist of the open gesture: later twists of the gesture restart from the positions the
/// region's vertices had before the gesture's first twist (State::twist_source).
struct GestureTwist {
  bool active = false;
  TwistAxis axis;
  TwistOptions options;
  TwistRegion region;
  /// The revision its latest step made: while it is the editor's, the region is the one the
  /// next twist about the same axis takes (State::gesture_region_fits).
  std::uint64_t revision = unknown_revision;
};

bool is_rest(const PointPose& pose, const float* rest_position) {
  return pose.frame == identity3f && pose.position[0] == rest_position[0] &&
         pose.position[1] == rest_position[1] && pose.position[2] == rest_position[2];
}

bool finite(const PointPose& pose) {
  return std::all_of(pose.position.begin(), pose.position.end(),
                     [](float x) { return std::isfinite(x); }) &&
         std::all_of(pose.frame.begin(), pose.frame.end(),
                     [](float x) { return std::isfinite(x); });
}

/// Advances a marker epoch; on wrap-around clears the markers so that no stale mark matches.
void next_epoch(std::vector<std::uint32_t>& marks, std::uint32_t& epoch) {
  if (++epoch == 0) {
    std::fill(marks.begin(), marks.end(), 0);
    epoch = 1;
  }
}

/// out = a * b, row-major 3x3, in double, rounded to float once.
Mat3f multiply(const std::array<double, 9>& a, const Mat3f& b) {
  Mat3f out{};
  for (int r = 0; r < 3; ++r) {
    for (int c = 0; c < 3; ++c) {
      double sum = 0;
      for (int k = 0; k < 3; ++k) sum += a[3 * r + k] * double(b[3 * k + c]);
      out[3 * r + c] = static_cast<float>(sum);
    }
  }
  return out;
}

/// Rotation by `angle` radians about the unit vector `u` (Rodrigues), row-major.
std::array<double, 9> rotation(const Vec3d& u, double angle) {
  const double c = std::cos(angle), s = std::sin(angle), t = 1 - c;
  const double x = u[0], y = u[1], z = u[2];
  return {t * x * x + c,     t * x * y - s * z, t * x * z + s * y, t * x * y + s * z, t * y * y + c,
          t * y * z - s * x, t * x * z - s * y, t * y * z + s * x, t * z * z + c};
}

/// What load_state has read from a blob before its commit (defined with the state blobs).
struct LoadedState;

}  // namespace

struct MeshEditor::State {
  State(DeformationModel model, const EditorOptions& editor_options)
      : mesh(std::move(model.mesh)),
        timings(model.timings),
        deformer(mesh.positions, std::move(model.points), std::move(model.weights)),
        options(editor_options),
        positions(mesh.positions),
        vertex_mark(mesh.vertex_count(), 0),
        changed_mark(mesh.vertex_count(), 0),
        point_mark(deformer.point_count(), 0),
        slot_mark(deformer.point_count(), 0),
        slot_index(deformer.point_count(), 0) {}

  Mesh mesh;
  PrecomputeTimings timings;
  ControlPointDeformer deformer;
  EditorOptions options;
  std::vector<float> positions;
  std::uint64_t revision = 0;
  /// A revision at which the mesh showed the state before history.front() (the oldest one
  /// undo reaches): 0 at first, then the revision of the last entry dropped from the front
  /// (unknown_revision after load_state, unless it is the current state).
  std::uint64_t base_revision = 0;

  std::deque<Entry> history;      ///< oldest first; back() is the open entry while entry_open
  std::size_t history_bytes = 0;  ///< of the closed entries in `history`
  std::size_t redo_bytes = 0;     ///< of the entries in `redo`
  std::vector<Entry> redo;        ///< next redo at back()

  /// The op and author of the command being applied, which a new entry takes (begin_entry).
  std::uint8_t command_op = unknown_op;
  std::optional<std::string> command_author;

  bool entry_open = false;    ///< history.back() is still collecting changes
  bool gesture_open = false;  ///< ... and belongs to the gesture `gesture_id`
  std::string gesture_id;
  GestureTwist twist;
  std::vector<float> twist_source;  ///< 3V floats, valid at twist.region's vertices
  /// A region kept for the next twist at `revision` about `axis` with these region options:
  /// twist_preview()'s (found on the current positions), or the region of the twist that made
  /// this revision (MeshEditor::apply). Dropped when the revision changes.
  struct KeptRegion {
    std::uint64_t revision = 0;
    TwistAxis axis;
    TwistRegionOptions options;
    TwistRegion region;
  };
  std::optional<KeptRegion> kept;
  /// The kept region is the one `command` takes now (same revision, axis, region options).
  bool kept_fits(const TwistCommand& command) const {
    return kept && kept->revision == revision && same_twist_axis(kept->axis, command.axis) &&
           kept->options == command.options.region;
  }
  /// The open gesture's twist made this revision about `command`'s axis with its region
  /// options: a twist that does not join it takes its region.
  bool gesture_region_fits(const TwistCommand& command) const {
    return twist_made_revision() && same_twist_axis(twist.axis, command.axis) &&
           twist.options.region == command.options.region;
  }
  /// The open gesture's twist is active and its latest step made the current revision.
  bool twist_made_revision() const { return twist.active && twist.revision == revision; }

  /// vertex_mark[v] == vertex_epoch: v is in the open entry (its before value is recorded).
  std::vector<std::uint32_t> vertex_mark;
  std::uint32_t vertex_epoch = 0;
  /// changed_mark[v] == changed_epoch: v is in the current command's changed list.
  std::vector<std::uint32_t> changed_mark;
  std::uint32_t changed_epoch = 0;
  /// point_mark[j] == point_epoch: j is in the open entry.
  std::vector<std::uint32_t> point_mark;
  std::uint32_t point_epoch = 0;
  /// slot_mark[j] == slot_epoch: j already has a pose in `changes` at slot_index[j].
  std::vector<std::uint32_t> slot_mark;
  std::vector<std::uint32_t> slot_index;
  std::uint32_t slot_epoch = 0;
  std::vector<PoseChange> changes;

  /// Positions saved before a command writes them, so that a refused result is put back.
  struct Saved {
    std::vector<std::uint32_t> vertices;
    std::vector<float> values;  ///< 3 per entry of `vertices`
    void clear() {
      vertices.clear();
      values.clear();
    }
  };
  Saved saved_first, saved_second;
  std::vector<PoseChange> saved_poses;

  /// `field` names where the unknown id came from in the command.
  [[noreturn]] void unknown_point(const std::string& field, std::uint32_t point) const {
    throw CommandError("unknown_control_point", field + ": no control point " +
                                                    std::to_string(point) + " (mesh has " +
                                                    std::to_string(deformer.point_count()) + ")");
  }

  /// The pose `point` has after the changes collected so far in this command.
  PointPose& pending_pose(std::uint32_t point) {
    if (slot_mark[point] != slot_epoch) {
      slot_mark[point] = slot_epoch;
      slot_index[point] = static_cast<std::uint32_t>(changes.size());
      changes.push_back(PoseChange{point, deformer.pose(point)});
    }
    return changes[slot_index[point]].pose;
  }

  void start_changes() {
    changes.clear();
    next_epoch(slot_mark, slot_epoch);
  }

  // --- history entries --------------------------------------------------------------------

  /// The entry that the next change goes into: the open gesture's when `gesture` names it,
  /// else a new one (closing the open entry first). A new entry clears the redo stack.
  Entry& begin_entry(const std::optional<std::string>& gesture) {
    if (gesture_open && gesture && *gesture == gesture_id) return history.back();
    close_entry();
    redo.clear();
    redo_bytes = 0;
    Entry& entry = history.emplace_back();
    entry.op = command_op;
    entry.author = std::move(command_author);  // moved: nothing here throws once it is placed
    entry_open = true;
    next_epoch(vertex_mark, vertex_epoch);
    next_epoch(point_mark, point_epoch);
    gesture_open = gesture.has_value();
    if (gesture) gesture_id = *gesture;
    return history.back();
  }

  /// Closes the entry of a command that is not part of a gesture.
  void finish_command(const std::optional<std::string>& gesture) {
    if (!gesture) close_entry();
  }

  /// Closes the open entry, if any, and trims the history (never dropping the newest entry).
  /// Nothing is recorded: the entry's after state is the current one (see Entry).
  void close_entry() {
    if (!entry_open) return;
    Entry& entry = history.back();
    entry.shrink();
    history_bytes += entry.bytes();
    while (history.size() > 1 && (history.size() > options.max_history_entries ||
                                  history_bytes > options.max_history_bytes)) {
      history_bytes -= history.front().bytes();
      base_revision = history.front().revision;
      history.pop_front();
    }
    entry_open = false;
    gesture_open = false;
    end_twist();
  }

  /// The open gesture's twist ends: its region is kept (KeptRegion) when its latest step made
  /// the current revision, else freed.
  void end_twist() {
    if (twist_made_revision()) {
      kept = KeptRegion{revision, twist.axis, twist.options.region, std::move(twist.region)};
    }
    twist = GestureTwist{};
  }

  void record_point(Entry& entry, std::uint32_t point) {
    if (point_mark[point] == point_epoch) return;
    point_mark[point] = point_epoch;
    entry.points.push_back(point);
    entry.poses.push_back(deformer.pose(point));
  }

  /// record_vertex with the value v had before the command (`before`: 3 floats).
  void record_vertex_value(Entry& entry, std::uint32_t v, const float* before) {
    if (vertex_mark[v] == vertex_epoch) return;
    vertex_mark[v] = vertex_epoch;
    entry.vertices.push_back(v);
    entry.values.insert(entry.values.end(), before, before + 3);
  }

  void record_point_pose(Entry& entry, std::uint32_t point, const PointPose& before) {
    if (point_mark[point] == point_epoch) return;
    point_mark[point] = point_epoch;
    entry.points.push_back(point);
    entry.poses.push_back(before);
  }

  void save(std::span<const std::uint32_t> vertices, Saved& saved) const {
    for (const std::uint32_t v : vertices) {
      saved.vertices.push_back(v);
      saved.values.insert(saved.values.end(), positions.begin() + 3 * std::size_t{v},
                          positions.begin() + 3 * std::size_t{v} + 3);
    }
  }

  void restore(const Saved& saved) { write_positions(saved.vertices, saved.values); }

  /// Records the values in `saved` (from before the command) of the vertices not yet in
  /// `entry`; a fresh entry is sized for them first.
  void record_saved(Entry& entry, const Saved& saved) {
    if (entry.vertices.empty()) {
      entry.vertices.reserve(saved.vertices.size());
      entry.values.reserve(saved.values.size());
    }
    for (std::size_t i = 0; i < saved.vertices.size(); ++i) {
      record_vertex_value(entry, saved.vertices[i], saved.values.data() + 3 * i);
    }
  }

  bool all_finite(std::span<const std::uint32_t> vertices) const {
    for (const std::uint32_t v : vertices) {
      const float* p = positions.data() + 3 * std::size_t{v};
      if (!std::isfinite(p[0]) || !std::isfinite(p[1]) || !std::isfinite(p[2])) return false;
    }
    return true;
  }

  [[noreturn]] static void non_finite_result(const char* op) {
    throw CommandError("bad_argument", std::string(op) +
                                           ": the result would put a vertex at a non-finite "
                                           "position (beyond the float range); nothing changed");
  }

  /// Every pose as it is, but `entry`'s points at the poses the entry holds: what swap_entry
  /// sets. Made before anything changes, as it allocates (empty when the entry has no points).
  std::vector<PointPose> poses_with(const Entry& entry) const {
    if (entry.points.empty()) return {};
    std::vector<PointPose> all = deformer.poses();
    for (std::size_t i = 0; i < entry.points.size(); ++i) all[entry.points[i]] = entry.poses[i];
    return all;
  }

  /// Swaps `entry`'s values with the current positions and poses; `poses` is
  /// poses_with(entry). Allocates nothing.
  void swap_entry(Entry& entry, std::vector<PointPose>&& poses) {
    if (entry.all_vertices) {
      positions.swap(entry.values);
    } else {
      for (std::size_t i = 0; i < entry.vertices.size(); ++i) {
        float* p = positions.data() + 3 * std::size_t{entry.vertices[i]};
        std::swap_ranges(p, p + 3, entry.values.data() + 3 * i);
      }
    }
    if (entry.points.empty()) return;
    for (std::size_t i = 0; i < entry.points.size(); ++i) {
      entry.poses[i] = deformer.pose(entry.points[i]);
    }
    deformer.set_poses(std::move(poses));
  }

  EditResult changed(std::vector<std::uint32_t> vertices) {
    ++revision;
    kept.reset();  // of the revision before
    EditResult result;
    result.revision = revision;
    result.changed = std::move(vertices);
    return result;
  }

  EditResult all_changed() {
    ++revision;
    kept.reset();  // of the revision before
    EditResult result;
    result.revision = revision;
    result.all_changed = true;
    return result;
  }

  /// changed() of an edit (not undo or redo): the newest entry now shows this revision.
  EditResult edited(std::vector<std::uint32_t> vertices) {
    EditResult result = changed(std::move(vertices));
    history.back().revision = revision;
    return result;
  }

  // --- commands -----------------------------------------------------------------------------

  /// Applies the pose changes collected in `changes` (already validated).
  EditResult apply_changes(const std::optional<std::string>& gesture) {
    for (const PoseChange& change : changes) {
      if (!finite(change.pose)) {
        throw CommandError("bad_argument", "control point " + std::to_string(change.point) +
                                               ": the new pose is not finite in float");
      }
    }
    // Update first, keeping what it overwrites; a result beyond the float range is put back
    // before anything else (history, redo stack, gesture) changes.
    const ControlPointDeformer::Columns columns = deformer.columns();
    saved_first.clear();
    saved_poses.clear();
    for (const PoseChange& change : changes) {
      saved_poses.push_back(PoseChange{change.point, deformer.pose(change.point)});
      save(columns.vertices.subspan(
               columns.offsets[change.point],
               columns.offsets[change.point + 1] - columns.offsets[change.point]),
           saved_first);
    }
    std::vector<std::uint32_t> touched;
    deformer.update(changes, positions.data(), touched);
    if (!all_finite(touched)) {
      restore(saved_first);
      std::vector<PointPose> poses = deformer.poses();
      for (const PoseChange& old : saved_poses) poses[old.point] = old.pose;
      deformer.set_poses(std::move(poses));
      non_finite_result("control point edit");
    }
    Entry& entry = begin_entry(gesture);
    twist.active = false;  // a later twist of the gesture starts from the moved positions
    for (const PoseChange& old : saved_poses) record_point_pose(entry, old.point, old.pose);
    record_saved(entry, saved_first);
    finish_command(gesture);
    return edited(std::move(touched));
  }

  EditResult move(const MoveCommand& move, const std::optional<std::string>& gesture) {
    for (std::size_t i = 0; i < move.points.size(); ++i) {
      if (move.points[i].id >= deformer.point_count()) {
        unknown_point("points[" + std::to_string(i) + "].point", move.points[i].id);
      }
    }
    start_changes();
    for (const PointMove& point : move.points) {
      PointPose& pose = pending_pose(point.id);
      for (int k = 0; k < 3; ++k) {
        pose.position[k] = static_cast<float>(
            point.relative ? double(pose.position[k]) + point.value[k] : point.value[k]);
      }
    }
    return apply_changes(gesture);
  }

  /// The points of a rotate or scale (`op`): at least one, each known, else CommandError.
  void check_points(const char* op, const std::vector<std::uint32_t>& points) const {
    if (points.empty()) {
      throw CommandError("bad_argument", std::string(op) + ": expected at least one control point");
    }
    for (std::size_t i = 0; i < points.size(); ++i) {
      if (points[i] >= deformer.point_count()) {
        unknown_point(points.size() == 1 ? "point" : "points[" + std::to_string(i) + "]",
                      points[i]);
      }
    }
  }

  static void check_pivot(const char* op, const std::optional<Vec3d>& pivot) {
    if (pivot &&
        !std::all_of(pivot->begin(), pivot->end(), [](double x) { return std::isfinite(x); })) {
      throw CommandError("bad_argument", std::string(op) + ": the pivot must be finite");
    }
  }

  /// Maps each of `points` (checked by check_points) by A = `map`: its frame M <- A M and, with
  /// a pivot c, its position p <- c + A (p - c); each in double from the float pose, rounded to
  /// float once. All in one apply_changes (one entry, one revision). A point named twice is
  /// bad_argument (`op` names the command); nothing changes then.
  EditResult map_points(const char* op, const std::vector<std::uint32_t>& points,
                        const std::array<double, 9>& map, const std::optional<Vec3d>& pivot,
                        const std::optional<std::string>& gesture) {
    start_changes();
    for (const std::uint32_t point : points) {
      if (slot_mark[point] == slot_epoch) {
        throw CommandError("bad_argument", std::string(op) + ": control point " +
                                               std::to_string(point) + " named twice");
      }
      PointPose& pose = pending_pose(point);
      pose.frame = multiply(map, pose.frame);
      if (!pivot) continue;
      const Vec3f p = pose.position;
      const Vec3d& c = *pivot;
      for (int r = 0; r < 3; ++r) {
        double sum = c[r];
        for (int k = 0; k < 3; ++k) sum += map[3 * r + k] * (double(p[k]) - c[k]);
        pose.position[r] = static_cast<float>(sum);
      }
    }
    return apply_changes(gesture);
  }

  EditResult rotate(const RotateCommand& rotate, const std::optional<std::string>& gesture) {
    check_points("rotate", rotate.points);
    const double scale =
        std::max({std::abs(rotate.axis[0]), std::abs(rotate.axis[1]), std::abs(rotate.axis[2])});
    if (!std::isfinite(scale) || scale == 0 || !std::isfinite(rotate.angle)) {
      throw CommandError("bad_argument",
                         "rotate: the axis must be finite and not zero, the "
                         "angle finite");
    }
    check_pivot("rotate", rotate.pivot);
    Vec3d u{rotate.axis[0] / scale, rotate.axis[1] / scale, rotate.axis[2] / scale};
    const double length = std::sqrt(u[0] * u[0] + u[1] * u[1] + u[2] * u[2]);
    for (double& c : u) c /= length;
    return map_points("rotate", rotate.points, rotation(u, rotate.angle), rotate.pivot, gesture);
  }

  EditResult scale(const ScaleCommand& scale, const std::optional<std::string>& gesture) {
    check_points("scale", scale.points);
    for (const double f : scale.factors) {
      if (!std::isfinite(f) || !(f > 0)) {
        throw CommandError("bad_argument", "scale: the factors must be finite and > 0");
      }
    }
    check_pivot("scale", scale.pivot);
    const auto& f = scale.factors;
    return map_points("scale", scale.points, {f[0], 0, 0, 0, f[1], 0, 0, 0, f[2]}, scale.pivot,
                      gesture);
  }

  TwistRegion region_of(const TwistCommand& command) const {
    try {
      return twist_region(positions.data(), mesh.vertex_count(), mesh.triangles, command.axis,
                          command.options.region);
    } catch (const std::invalid_argument& error) {
      throw CommandError("bad_argument", std::string("twist: ") + error.what());
    } catch (const std::length_error& error) {
      throw CommandError("too_large", std::string("twist: ") + error.what());
    }
  }

  EditResult twist_command(const TwistCommand& command, const std::optional<std::string>& gesture,
                           KeptRegions kept_regions) {
    if (!std::isfinite(command.options.start_angle) || !std::isfinite(command.options.end_angle)) {
      throw CommandError("bad_argument", "twist: the angles must be finite");
    }
    const bool joins = gesture_open && gesture && *gesture == gesture_id && twist.active;
    if (joins && same_twist_axis(command.axis, twist.axis) &&
        command.options.region == twist.options.region) {
      // An angle scrub: the region stays, the twist restarts from the saved positions.
      saved_first.clear();
      save(twist.region.vertices, saved_first);
      apply_twist(twist.region, command.axis, command.options, twist_source.data(),
                  positions.data());
      if (!all_finite(twist.region.vertices)) {
        restore(saved_first);
        non_finite_result("twist");
      }
      twist.options = command.options;
      EditResult result = edited(twist.region.vertices);
      twist.revision = revision;
      return result;
    }
    // saved_first: the gesture's twisted vertices before this command; saved_second: the new
    // region's vertices before it is twisted. Writing back second, then first, restores all.
    saved_first.clear();
    saved_second.clear();
    std::vector<std::uint32_t> restored;
    if (joins) {
      // Another axis or region within the gesture: undo the gesture's twist, then twist anew.
      save(twist.region.vertices, saved_first);
      for (const std::uint32_t v : twist.region.vertices) {
        std::copy_n(twist_source.begin() + 3 * std::size_t{v}, 3,
                    positions.begin() + 3 * std::size_t{v});
      }
      restored = std::move(twist.region.vertices);
    }
    // Where the region comes from: found now, or taken from the kept region or from the twist
    // of a gesture this command does not join (given back if the command fails).
    TwistRegion region;
    bool from_kept = false, from_gesture = false;
    auto put_back = [&] {
      restore(saved_second);
      restore(saved_first);
      if (joins) twist.region.vertices = std::move(restored);
      if (from_kept) kept->region = std::move(region);
      if (from_gesture) {
        twist.region = std::move(region);
        twist.active = true;
      }
    };
    const bool may_take = !joins && kept_regions == KeptRegions::taken;
    if (may_take && kept_fits(command)) {
      region = std::move(kept->region);  // (kept is dropped with the revision it is of)
      from_kept = true;
    } else if (may_take && gesture_region_fits(command)) {
      region = std::move(twist.region);
      twist.active = false;  // its region is taken; close_entry keeps nothing of it
      from_gesture = true;
    } else {
      try {
        region = region_of(command);
      } catch (const CommandError&) {
        put_back();
        throw;
      }
    }
    save(region.vertices, saved_second);
    if (gesture) {
      if (twist_source.empty()) twist_source.resize(positions.size());
      for (const std::uint32_t v : region.vertices) {
        std::copy_n(positions.begin() + 3 * std::size_t{v}, 3,
                    twist_source.begin() + 3 * std::size_t{v});
      }
      apply_twist(region, command.axis, command.options, twist_source.data(), positions.data());
    } else {
      apply_twist(region, command.axis, command.options, positions.data(), positions.data());
    }
    if (!all_finite(region.vertices)) {
      put_back();
      non_finite_result("twist");
    }

    // Vertices of the gesture's earlier twist are in its entry already; the others' values
    // before this command are in saved_second.
    Entry& entry = begin_entry(gesture);
    record_saved(entry, saved_second);
    std::vector<std::uint32_t> changed_vertices = region.vertices;
    if (!restored.empty()) {
      next_epoch(changed_mark, changed_epoch);
      for (const std::uint32_t v : changed_vertices) changed_mark[v] = changed_epoch;
      for (const std::uint32_t v : restored) {
        if (changed_mark[v] != changed_epoch) changed_vertices.push_back(v);
      }
    }
    if (gesture) twist = GestureTwist{true, command.axis, command.options, std::move(region)};
    finish_command(gesture);
    EditResult result = edited(std::move(changed_vertices));
    result.kept_region = from_kept || from_gesture;
    // The next twist about this axis with these options, if it comes at this revision, takes
    // this twist's region instead of finding it on the twisted positions.
    if (gesture) {
      twist.revision = revision;
    } else {
      kept = KeptRegion{revision, command.axis, command.options.region, std::move(region)};
    }
    return result;
  }

  EditResult undo() {
    if (history.empty()) throw CommandError("nothing_to_undo", "undo: nothing to undo");
    close_entry();
    // What allocates comes first, so that running out of memory changes nothing.
    std::vector<PointPose> poses = poses_with(history.back());
    if (redo.size() == redo.capacity()) redo.reserve(std::max<std::size_t>(8, 2 * redo.size()));
    Entry& undone = redo.emplace_back(std::move(history.back()));
    history.pop_back();
    history_bytes -= undone.bytes();
    swap_entry(undone, std::move(poses));
    redo_bytes += undone.bytes();
    EditResult result = undone.all_vertices ? all_changed() : changed(undone.vertices);
    result.undone = info_of(undone);
    return result;
  }

  EditResult redo_command() {
    // An open entry means an empty redo stack, so a refused redo leaves the gesture open.
    if (redo.empty()) throw CommandError("nothing_to_redo", "redo: nothing to redo");
    close_entry();
    std::vector<PointPose> poses = poses_with(redo.back());
    Entry& redone = history.emplace_back(std::move(redo.back()));
    redo.pop_back();
    redo_bytes -= redone.bytes();
    swap_entry(redone, std::move(poses));
    history_bytes += redone.bytes();
    EditResult result = redone.all_vertices ? all_changed() : changed(redone.vertices);
    result.redone = info_of(redone);
    return result;
  }

  EditResult reset() {
    Entry& entry = begin_entry(std::nullopt);
    entry.all_vertices = true;
    const std::vector<float>& rest_points = deformer.rest_points().positions;
    for (std::uint32_t j = 0; j < deformer.point_count(); ++j) {
      if (!is_rest(deformer.pose(j), rest_points.data() + 3 * std::size_t{j})) {
        record_point(entry, j);
      }
    }
    // The entry keeps the current positions' buffer; the rest positions take its place.
    entry.values = deformer.rest_positions();
    entry.values.swap(positions);
    deformer.reset_poses();
    close_entry();
    EditResult result = all_changed();
    history.back().revision = revision;
    return result;
  }

  /// After a command was applied into history.back() (the entry it started or joined, which
  /// begin_entry gave command_op and command_author if it started it): counts it and sets the
  /// entry's revision. Does not throw.
  void note_command() {
    Entry& entry = history.back();
    ++entry.commands;
    entry.made_revision = revision;
  }

  void write_positions(std::span<const std::uint32_t> vertices, std::span<const float> values) {
    write_vertex_values(positions, vertices, values);
  }

  /// load_state's last stage: replaces the mutable state by `loaded` (read and checked, its
  /// twist_source sized if it had to be), copies the twist's source values in, and renews the
  /// open entry's markers. Does not throw or allocate: it only copies, swaps and moves.
  void commit_load(LoadedState& loaded);
};

MeshEditor::MeshEditor(DeformationModel model, const EditorOptions& options)
    : state_(std::make_unique<State>(std::move(model), options)) {}
MeshEditor::~MeshEditor() = default;
MeshEditor::MeshEditor(MeshEditor&&) noexcept = default;
MeshEditor& MeshEditor::operator=(MeshEditor&&) noexcept = default;

const Mesh& MeshEditor::rest_mesh() const {
  return state_->mesh;
}
const ControlPoints& MeshEditor::control_points() const {
  return state_->deformer.rest_points();
}
std::size_t MeshEditor::weight_count() const {
  return state_->deformer.weight_count();
}
ControlPointDeformer::Columns MeshEditor::weight_columns() const {
  return state_->deformer.columns();
}
const PrecomputeTimings& MeshEditor::timings() const {
  return state_->timings;
}
const std::vector<float>& MeshEditor::positions() const {
  return state_->positions;
}
const PointPose& MeshEditor::pose(std::uint32_t point) const {
  return state_->deformer.pose(point);
}
std::uint64_t MeshEditor::revision() const {
  return state_->revision;
}
bool MeshEditor::can_undo() const {
  return !state_->history.empty();
}
bool MeshEditor::can_redo() const {
  return !state_->redo.empty();
}

std::optional<std::vector<float>> MeshEditor::positions_at(std::uint64_t revision) const {
  const State& s = *state_;
  if (revision > s.revision) return std::nullopt;
  if (revision == s.revision) return s.positions;
  // Where the state is, before anything is copied: after undo entry `back` (counting from the
  // newest), the base state, or after redo entry `forward` (counting from the next redo).
  const auto write = [](std::vector<float>& positions, const Entry& entry) {
    if (entry.all_vertices) {
      positions = entry.values;
    } else {
      write_vertex_values(positions, entry.vertices, entry.values);
    }
  };
  const std::size_t undo_count = s.history.size();
  for (std::size_t back = 0; back < undo_count; ++back) {
    if (s.history[undo_count - 1 - back].revision != revision) continue;
    std::vector<float> positions = s.positions;
    // The before values of the newer entries, newest first.
    for (std::size_t k = 0; k < back; ++k) write(positions, s.history[undo_count - 1 - k]);
    return positions;
  }
  if (s.base_revision == revision) {
    std::vector<float> positions = s.positions;
    for (std::size_t k = undo_count; k-- > 0;) write(positions, s.history[k]);
    return positions;
  }
  const std::size_t redo_count = s.redo.size();
  for (std::size_t forward = 0; forward < redo_count; ++forward) {
    if (s.redo[redo_count - 1 - forward].revision != revision) continue;
    std::vector<float> positions = s.positions;
    // The after values of the redo entries up to this one, next redo first.
    for (std::size_t k = 0; k <= forward; ++k) write(positions, s.redo[redo_count - 1 - k]);
    return positions;
  }
  return std::nullopt;
}

EditResult MeshEditor::apply(const Command& command, std::optional<std::string_view> author,
                             KeptRegions kept_regions) {
  State& s = *state_;
  const auto& gesture = command.gesture;
  if (std::holds_alternative<UndoCommand>(command.body)) return s.undo();
  if (std::holds_alternative<RedoCommand>(command.body)) return s.redo_command();
  // The author is copied before anything changes (begin_entry moves it into a new entry), so
  // that running out of memory changes nothing.
  s.command_author.reset();
  if (author) s.command_author.emplace(author->substr(0, max_author_bytes));
  EditResult result;
  if (const auto* move = std::get_if<MoveCommand>(&command.body)) {
    s.command_op = move_op;
    result = s.move(*move, gesture);
  } else if (const auto* rotate = std::get_if<RotateCommand>(&command.body)) {
    s.command_op = rotate_op;
    result = s.rotate(*rotate, gesture);
  } else if (const auto* scale = std::get_if<ScaleCommand>(&command.body)) {
    s.command_op = scale_op;
    result = s.scale(*scale, gesture);
  } else if (const auto* twist = std::get_if<TwistCommand>(&command.body)) {
    s.command_op = twist_op;
    result = s.twist_command(*twist, gesture, kept_regions);
  } else {
    s.command_op = reset_op;
    result = s.reset();
  }
  s.note_command();
  return result;
}

std::vector<HistoryEntryInfo> MeshEditor::undo_entries() const {
  std::vector<HistoryEntryInfo> out;
  out.reserve(state_->history.size());
  for (const Entry& entry : state_->history) out.push_back(info_of(entry));
  return out;
}

std::vector<HistoryEntryInfo> MeshEditor::redo_entries() const {
  std::vector<HistoryEntryInfo> out;
  out.reserve(state_->redo.size());
  for (auto it = state_->redo.rbegin(); it != state_->redo.rend(); ++it) {
    out.push_back(info_of(*it));
  }
  return out;
}

std::size_t MeshEditor::history_bytes() const {
  const State& s = *state_;
  return s.history_bytes + s.redo_bytes + (s.entry_open ? s.history.back().bytes() : 0);
}

std::size_t MeshEditor::drop_oldest_history(std::size_t bytes) {
  State& s = *state_;
  std::size_t freed = 0;
  // The open entry (the newest) is never dropped; nor is the newest closed one.
  const std::size_t keep = s.entry_open ? 2 : 1;
  while (freed < bytes && s.history.size() > keep) {
    const std::size_t entry_bytes = s.history.front().bytes();
    s.history_bytes -= entry_bytes;
    freed += entry_bytes;
    s.base_revision = s.history.front().revision;
    s.history.pop_front();
  }
  return freed;
}

EditorMemory MeshEditor::memory() const {
  const State& s = *state_;
  auto held = [](const auto& v) { return v.capacity() * sizeof(v[0]); };
  EditorMemory m;
  m.rest_mesh = held(s.mesh.positions) + held(s.mesh.normals) + held(s.mesh.triangles);
  m.positions = held(s.positions);
  m.weights = s.deformer.weight_bytes();
  m.deformer = s.deformer.memory_bytes() - m.weights;
  m.markers = held(s.vertex_mark) + held(s.changed_mark) + held(s.point_mark) + held(s.slot_mark) +
              held(s.slot_index);
  auto region_held = [&](const TwistRegion& region) {
    return held(region.vertices) + held(region.t) + held(region.weight);
  };
  m.twist = held(s.twist_source) + region_held(s.twist.region);
  if (s.kept) m.twist += region_held(s.kept->region);
  m.history = history_bytes();
  m.fixed = sizeof(State);
  return m;
}

const TwistRegion& MeshEditor::twist_preview(const TwistCommand& command) {
  State& s = *state_;
  if (s.kept_fits(command)) return s.kept->region;
  if (s.gesture_region_fits(command)) return s.twist.region;
  s.kept =
      State::KeptRegion{s.revision, command.axis, command.options.region, s.region_of(command)};
  return s.kept->region;
}

void MeshEditor::end_gesture() {
  state_->close_entry();
}

// --- state blobs ------------------------------------------------------------------------------
//
// save_state's blob, version 2: little-endian, packed (no padding), in this order:
//   char[8] "DFMDEDIT", u32 version = 3
//   u32 V (vertex count), u32 P (control point count), u64 revision
//   f32 positions[3 V]
//   PointPose poses[P]                  (12 f32 each: position xyz, then the frame row-major)
//   u8 entry_open, u8 gesture_open, u8 twist_active
//   u32 n, char gesture_id[n]           (n = 0 unless gesture_open)
//   u64 U, entry undo[U]                (oldest first; the last is the open one if entry_open)
//   u64 R, entry redo[R]                (the next redo last)
//   twist                               (only if twist_active)
//   u8 has_kept, kept                   (version 3; kept only if has_kept)
// entry:
//   u8 all_vertices
//   all_vertices: f32 values[3 V]   else: u32 k, u32 vertices[k], f32 values[3 k]
//   u32 m, u32 points[m], PointPose poses[m]
//   info (version 2 only): u64 made_revision (2^64 - 1: unknown), u8 op (Entry::op: 0 unknown,
//   1 move, 2 rotate, 3 scale, 4 twist, 5 reset; 5 exactly for all_vertices), u32 commands,
//   u8 has_author, u32 a, char author[a] (a <= max_author_bytes; 0 without an author)
// twist:
//   f64 from[3], f64 to[3], u8 mode, u8 smooth_ramp,
//   f64 paper_distance, start_angle, end_angle, lower_limit, upper_limit, falloff,
//   u32 q, u32 mask_vertices[q], u8 has_sphere, [f64 centre[3], f64 radius],
//   u32 n, u32 region_vertices[n], f64 t[n], f64 weight[n], f32 source[3 n]
//   (source: twist_source at the region's vertices, in region order),
//   u8 made_revision (version 3: its latest step made the state's revision)
// kept (State::kept, saved only when it is of the state's revision):
//   the axis and options as in twist (the angles unused),
//   u32 n, u32 region_vertices[n], f64 t[n], f64 weight[n]
// Nothing follows. Version 2 is the same without has_kept, kept and the twist's made_revision;
// version 1 also without the entries' info (load_state reads all three).

namespace {

constexpr std::string_view state_magic{"DFMDEDIT", 8};
constexpr std::uint32_t state_version = 3;
constexpr std::uint32_t oldest_state_version = 1;  ///< without the entries' info
constexpr std::uint32_t first_kept_version = 3;    ///< with the kept region
constexpr std::size_t pose_bytes = 12 * sizeof(float);
static_assert(sizeof(PointPose) == pose_bytes && std::is_trivially_copyable_v<PointPose>,
              "PointPose is copied as 12 packed floats");
/// The fewest bytes an entry takes (an empty one that is not a reset).
constexpr std::size_t min_entry_bytes = 1 + 4 + 4;
constexpr std::size_t kept_region_bytes_per_vertex = sizeof(std::uint32_t) + 2 * sizeof(double);
constexpr std::size_t twist_region_bytes_per_vertex =
    kept_region_bytes_per_vertex + 3 * sizeof(float);

std::size_t entry_blob_bytes(const Entry& entry) {
  return 1 + (entry.all_vertices ? 0 : 4 + entry.vertices.size() * sizeof(std::uint32_t)) +
         entry.values.size() * sizeof(float) + 4 +
         entry.points.size() * (sizeof(std::uint32_t) + pose_bytes) + 8 + 1 + 4 + 1 + 4 +
         (entry.author ? entry.author->size() : 0);
}

void write_entry(byte_codec::Writer& out, const Entry& entry) {
  out.put<std::uint8_t>(entry.all_vertices);
  if (!entry.all_vertices) {
    out.put(static_cast<std::uint32_t>(entry.vertices.size()));
    out.put_array(entry.vertices.data(), entry.vertices.size());
  }
  out.put_array(entry.values.data(), entry.values.size());
  out.put(static_cast<std::uint32_t>(entry.points.size()));
  out.put_array(entry.points.data(), entry.points.size());
  out.put_array(entry.poses.data(), entry.poses.size());
  out.put(entry.made_revision);
  out.put(entry.op);
  out.put(entry.commands);
  out.put<std::uint8_t>(entry.author.has_value());
  const std::string_view author = entry.author ? *entry.author : std::string_view{};
  out.put(static_cast<std::uint32_t>(author.size()));
  out.put_bytes(author);
}

/// Throws unless every id is < limit and none repeats; `marks` (limit entries) and `epoch` are
/// scratch markers as in next_epoch.
void check_ids(byte_codec::Reader& in, std::span<const std::uint32_t> ids, std::size_t limit,
               std::vector<std::uint32_t>& marks, std::uint32_t& epoch, const char* what) {
  next_epoch(marks, epoch);
  for (const std::uint32_t id : ids) {
    if (id >= limit) {
      in.fail(std::string(what) + ": id " + std::to_string(id) + " out of range (" +
              std::to_string(limit) + ")");
    }
    if (marks[id] == epoch) in.fail(std::string(what) + ": id " + std::to_string(id) + " twice");
    marks[id] = epoch;
  }
}

/// The bytes write_twist_options writes for an axis and options `o`.
std::size_t twist_options_blob_bytes(const TwistRegionOptions& o) {
  return 6 * 8 + 2 + 6 * 8 + 4 + o.mask_vertices.size() * 4 + 1 + (o.mask_sphere ? 4 * 8 : 0);
}

/// The bytes the blob's twist part takes for `twist`: 0 unless active.
std::size_t twist_blob_bytes(const GestureTwist& twist) {
  if (!twist.active) return 0;
  return twist_options_blob_bytes(twist.options.region) + 4 +
         twist.region.vertices.size() * twist_region_bytes_per_vertex + 1;
}

/// Writes a u64 count, then each of `entries` in order (write_entry): the blob's undo history
/// or redo stack. The mirror of read_entries.
template <class Entries>
void write_entries(byte_codec::Writer& out, const Entries& entries) {
  out.put(static_cast<std::uint64_t>(entries.size()));
  for (const Entry& entry : entries) write_entry(out, entry);
}

/// Writes the first part of an active twist or of the kept region: the axis, then the options
/// (mode, smooth_ramp, the six doubles, the mask vertices, the sphere mask). The mirror of
/// read_twist_options.
void write_twist_options(byte_codec::Writer& out, const TwistAxis& axis, const TwistOptions& o) {
  out.put_array(axis.from.data(), 3);
  out.put_array(axis.to.data(), 3);
  out.put(static_cast<std::uint8_t>(o.region.mode));
  out.put<std::uint8_t>(o.region.smooth_ramp);
  for (const double x : {o.region.paper_distance, o.start_angle, o.end_angle, o.region.lower_limit,
                         o.region.upper_limit, o.region.falloff}) {
    out.put(x);
  }
  out.put(static_cast<std::uint32_t>(o.region.mask_vertices.size()));
  out.put_array(o.region.mask_vertices.data(), o.region.mask_vertices.size());
  out.put<std::uint8_t>(o.region.mask_sphere.has_value());
  if (o.region.mask_sphere) {
    out.put_array(o.region.mask_sphere->centre.data(), 3);
    out.put(o.region.mask_sphere->radius);
  }
}

/// Writes a region: its size, vertices, t and weights. The mirror of read_region.
void write_region(byte_codec::Writer& out, const TwistRegion& region) {
  out.put(static_cast<std::uint32_t>(region.vertices.size()));
  out.put_array(region.vertices.data(), region.vertices.size());
  out.put_array(region.t.data(), region.t.size());
  out.put_array(region.weight.data(), region.weight.size());
}

/// Writes the second part of an active twist: its region (write_region), then `twist_source`
/// (3 V floats) at the region's vertices, in region order, then whether its latest step made
/// the current revision. The mirror of read_twist_region.
void write_twist_region(byte_codec::Writer& out, const TwistRegion& region,
                        const std::vector<float>& twist_source, bool made_revision) {
  write_region(out, region);
  for (const std::uint32_t v : region.vertices) {
    out.put_array(twist_source.data() + 3 * std::size_t{v}, 3);
  }
  out.put<std::uint8_t>(made_revision);
}

/// What load_state needs of the editor before its commit: the model's counts, and the scratch
/// markers it may renew (State::changed_mark for vertex ids, State::slot_mark for control point
/// ids; every command renews them before use), as check_ids takes them.
struct LoadContext {
  std::uint32_t version;  ///< the blob's format version (read_header sets it)
  std::size_t vertex_count;
  std::size_t point_count;
  std::vector<std::uint32_t>& vertex_marks;
  std::uint32_t& vertex_epoch;
  std::vector<std::uint32_t>& point_marks;
  std::uint32_t& point_epoch;
};

/// Everything load_state reads and checks, held until its commit (State::commit_load). The
/// positions and the twist's source values are not copied: they point into the blob.
struct LoadedState {
  std::uint64_t revision = 0;
  const char* positions = nullptr;  ///< 3 V floats
  std::vector<PointPose> poses;
  bool entry_open = false;
  bool gesture_open = false;
  bool twist_active = false;
  std::string gesture_id;
  std::deque<Entry> history;
  std::size_t history_bytes = 0;  ///< of the closed entries, as State::history_bytes
  std::vector<Entry> redo;
  std::size_t redo_bytes = 0;
  GestureTwist twist;
  bool twist_made_revision = false;  ///< its latest step made `revision`
  const char* source = nullptr;      ///< 3 floats a vertex of twist.region, in region order
  bool has_kept = false;             ///< then the kept region of `revision`:
  TwistAxis kept_axis;
  TwistOptions kept_options;  ///< its region options (the angles are not used)
  TwistRegion kept_region;
  /// 3 V floats when the editor's twist_source has not that size yet (then swapped in), else
  /// empty: allocated before the commit, which must not allocate.
  std::vector<float> twist_source;
};

/// load_state's first stage (after the magic and version): reads the vertex and control point
/// counts (which must be context's), the revision, the positions (only located: loaded.positions),
/// the poses, the flags entry_open, gesture_open and twist_active, and the gesture id. Checks
/// that an open gesture has an open entry and an active twist an open gesture, and that a
/// gesture id is at most max_saved_gesture_bytes long and only there with an open gesture.
/// Throws std::invalid_argument (byte_codec::Reader::fail).
void read_header(byte_codec::Reader& in, const LoadContext& context, LoadedState& loaded) {
  const std::size_t vertex_count = context.vertex_count;
  const std::size_t point_count = context.point_count;
  const auto stored_vertices = in.get<std::uint32_t>("vertex count");
  const auto stored_points = in.get<std::uint32_t>("control point count");
  if (stored_vertices != vertex_count || stored_points != point_count) {
    in.fail("the state is of a mesh with " + std::to_string(stored_vertices) + " vertices and " +
            std::to_string(stored_points) + " control points; this editor's has " +
            std::to_string(vertex_count) + " and " + std::to_string(point_count));
  }
  loaded.revision = in.get<std::uint64_t>("revision");
  loaded.positions = in.take(3 * vertex_count, sizeof(float), "positions");
  in.get_array(loaded.poses, point_count, "poses");
  loaded.entry_open = in.get_flag("entry_open");
  loaded.gesture_open = in.get_flag("gesture_open");
  loaded.twist_active = in.get_flag("twist_active");
  if (loaded.gesture_open && !loaded.entry_open) in.fail("a gesture is open but no entry");
  if (loaded.twist_active && !loaded.gesture_open) {
    in.fail("a gesture twist is active but no gesture");
  }
  const std::size_t id_bytes = in.get_count<std::uint32_t>("gesture id", 1);
  if (id_bytes > max_saved_gesture_bytes) in.fail("gesture id longer than the bound");
  if (id_bytes != 0 && !loaded.gesture_open) in.fail("a gesture id without an open gesture");
  loaded.gesture_id.assign(in.take(id_bytes, 1, "gesture id"), id_bytes);
}

/// Reads a u64 count (named `what`; each entry takes at least min_entry_bytes), then that many
/// entries, appended to `entries`. Checks every entry's vertex and control point ids in range
/// and each once (check_ids, with context's markers). Returns the bytes the entries read hold
/// (Entry::bytes). Throws std::invalid_argument (byte_codec::Reader::fail).
template <class Entries>
std::size_t read_entries(byte_codec::Reader& in, const LoadContext& context, Entries& entries,
                         const char* what) {
  const std::size_t count = in.get_count<std::uint64_t>(what, min_entry_bytes);
  std::size_t bytes = 0;
  for (std::size_t i = 0; i < count; ++i) {
    Entry& entry = entries.emplace_back();
    entry.all_vertices = in.get_flag("entry kind");
    if (entry.all_vertices) {
      in.get_array(entry.values, 3 * context.vertex_count, "reset entry positions");
    } else {
      const std::size_t k = in.get_count<std::uint32_t>("entry vertex count",
                                                        sizeof(std::uint32_t) + 3 * sizeof(float));
      in.get_array(entry.vertices, k, "entry vertices");
      in.get_array(entry.values, 3 * k, "entry positions");
      check_ids(in, entry.vertices, context.vertex_count, context.vertex_marks,
                context.vertex_epoch, "entry vertices");
    }
    const std::size_t m =
        in.get_count<std::uint32_t>("entry point count", sizeof(std::uint32_t) + pose_bytes);
    in.get_array(entry.points, m, "entry points");
    in.get_array(entry.poses, m, "entry poses");
    check_ids(in, entry.points, context.point_count, context.point_marks, context.point_epoch,
              "entry points");
    if (context.version == oldest_state_version) {
      entry.op = entry.all_vertices ? reset_op : unknown_op;  // the rest is unknown
    } else {
      entry.made_revision = in.get<std::uint64_t>("entry revision");
      entry.op = in.get<std::uint8_t>("entry op");
      if (entry.op > reset_op || (entry.op == reset_op) != entry.all_vertices) {
        in.fail("entry op unknown or not matching its kind");
      }
      entry.commands = in.get<std::uint32_t>("entry command count");
      const bool has_author = in.get_flag("entry has_author");
      const std::size_t a = in.get_count<std::uint32_t>("entry author", 1);
      if (a > max_author_bytes) in.fail("entry author longer than the bound");
      if (a != 0 && !has_author) in.fail("an entry author without has_author");
      if (has_author) entry.author.emplace(in.take(a, 1, "entry author"), a);
    }
    bytes += entry.bytes();
  }
  return bytes;
}

/// load_state's second stage: reads the undo entries, then the redo entries (read_entries),
/// into loaded.history and loaded.redo with their byte counts (the open entry not counted in
/// loaded.history_bytes). Checks that, when loaded.entry_open, the undo history is not empty,
/// its last entry (the open one) is not a reset, and the redo stack is empty. Throws
/// std::invalid_argument (byte_codec::Reader::fail).
void read_history(byte_codec::Reader& in, const LoadContext& context, LoadedState& loaded) {
  loaded.history_bytes = read_entries(in, context, loaded.history, "undo entry count");
  if (loaded.entry_open) {
    if (loaded.history.empty()) in.fail("an entry is open but the undo history is empty");
    if (loaded.history.back().all_vertices) in.fail("the open entry is a reset");
    loaded.history_bytes -= loaded.history.back().bytes();  // the open entry is counted apart
  }
  loaded.redo_bytes = read_entries(in, context, loaded.redo, "redo entry count");
  if (loaded.entry_open && !loaded.redo.empty()) {
    in.fail("an entry is open and the redo stack is not empty");
  }
}

/// load_state's third stage, first part (for an active twist, and for the kept region): reads
/// the axis and the options (mode, smooth_ramp, the six doubles, the mask vertices, the sphere
/// mask) into `axis` and `o`. Checks them as a twist command is checked: a known mode, mask
/// vertices below `vertex_count`, a finite sphere mask of radius >= 0, a finite distance > 0 in
/// paper mode, a finite falloff, then apply_twist's checks of the axis, angles and limits (its
/// message after `what` and a space). Throws std::invalid_argument (byte_codec::Reader::fail).
void read_twist_options(byte_codec::Reader& in, std::size_t vertex_count, TwistAxis& axis,
                        TwistOptions& o, const char* what) {
  for (double& x : axis.from) x = in.get<double>("twist axis");
  for (double& x : axis.to) x = in.get<double>("twist axis");
  const auto mode = in.get<std::uint8_t>("twist mode");
  if (mode > static_cast<std::uint8_t>(TwistRegionMode::paper)) in.fail("unknown twist mode");
  o.region.mode = static_cast<TwistRegionMode>(mode);
  o.region.smooth_ramp = in.get_flag("twist smooth_ramp");
  for (double* x : {&o.region.paper_distance, &o.start_angle, &o.end_angle, &o.region.lower_limit,
                    &o.region.upper_limit, &o.region.falloff}) {
    *x = in.get<double>("twist options");
  }
  const std::size_t masks = in.get_count<std::uint32_t>("twist mask count", 4);
  in.get_array(o.region.mask_vertices, masks, "twist mask vertices");
  for (const std::uint32_t v : o.region.mask_vertices) {
    if (v >= vertex_count) in.fail("twist mask vertex out of range");
  }
  if (in.get_flag("twist has_sphere")) {
    TwistSphereMask& sphere = o.region.mask_sphere.emplace();
    for (double& x : sphere.centre) x = in.get<double>("twist sphere");
    sphere.radius = in.get<double>("twist sphere");
    if (!deformd::finite(sphere.centre) || !std::isfinite(sphere.radius) || !(sphere.radius >= 0)) {
      in.fail("twist sphere mask not finite or of negative radius");
    }
  }
  if (o.region.mode == TwistRegionMode::paper &&
      !(std::isfinite(o.region.paper_distance) && o.region.paper_distance > 0)) {
    in.fail("twist paper mode needs a finite distance > 0");
  }
  if (!std::isfinite(o.region.falloff)) in.fail("twist falloff not finite");
  // apply_twist checks the axis, angles and limits before it turns anything; on an empty
  // region that is all it does: the test a later scrub's apply_twist would make.
  try {
    apply_twist(TwistRegion{}, axis, o, nullptr, nullptr);
  } catch (const std::invalid_argument& error) {
    in.fail(std::string(what) + " " + error.what());
  }
}

/// Reads a region (size, vertices, t, weights) into `region`, its size counted at
/// `bytes_per_vertex` (what the rest of its part takes a vertex). Checks the vertices ascending
/// distinct ids below `vertex_count` (which apply_twist relies on). Throws
/// std::invalid_argument (byte_codec::Reader::fail).
void read_region(byte_codec::Reader& in, std::size_t vertex_count, std::size_t bytes_per_vertex,
                 TwistRegion& region) {
  const std::size_t n = in.get_count<std::uint32_t>("twist region size", bytes_per_vertex);
  in.get_array(region.vertices, n, "twist region vertices");
  in.get_array(region.t, n, "twist region t");
  in.get_array(region.weight, n, "twist region weights");
  for (std::size_t i = 0; i < n; ++i) {
    const std::uint32_t v = region.vertices[i];
    if (v >= vertex_count || (i > 0 && v <= region.vertices[i - 1])) {
      in.fail("twist region vertices not ascending ids in range");
    }
  }
}

/// load_state's third stage, second part: reads the twist region (size, vertices, t, weights)
/// into `region` (read_region) and returns where its source values (3 floats a vertex, in
/// region order) are in the blob; from version 3 on, then reads whether its latest step made
/// the state's revision into `made_revision` (false before). Checks each vertex in `open`, the
/// open entry (whose values undo the twist); uses context's vertex markers. Throws
/// std::invalid_argument (byte_codec::Reader::fail).
const char* read_twist_region(byte_codec::Reader& in, const LoadContext& context, const Entry& open,
                              TwistRegion& region, bool& made_revision) {
  read_region(in, context.vertex_count, twist_region_bytes_per_vertex, region);
  const char* source = in.take(3 * region.vertices.size(), sizeof(float), "twist source positions");
  next_epoch(context.vertex_marks, context.vertex_epoch);
  for (const std::uint32_t v : open.vertices) context.vertex_marks[v] = context.vertex_epoch;
  for (const std::uint32_t v : region.vertices) {
    if (context.vertex_marks[v] != context.vertex_epoch) {
      in.fail("twist region vertex not in the open entry");
    }
  }
  made_revision = context.version >= first_kept_version && in.get_flag("twist made_revision");
  return source;
}

}  // namespace

std::string MeshEditor::save_state() const {
  const State& s = *state_;
  const std::size_t vertex_count = s.mesh.vertex_count();
  const std::size_t point_count = s.deformer.point_count();
  const std::string_view gesture_id = s.gesture_open ? s.gesture_id : std::string_view{};
  if (gesture_id.size() > max_saved_gesture_bytes) {
    throw std::length_error("save_state: the open gesture's id is longer than " +
                            std::to_string(max_saved_gesture_bytes) + " bytes");
  }
  std::size_t size = state_magic.size() + 4 + 4 + 4 + 8 + 3 * vertex_count * sizeof(float) +
                     point_count * pose_bytes + 3 + 4 + gesture_id.size() + 8 + 8;
  for (const Entry& entry : s.history) size += entry_blob_bytes(entry);
  for (const Entry& entry : s.redo) size += entry_blob_bytes(entry);
  size += twist_blob_bytes(s.twist);
  const bool has_kept = s.kept && s.kept->revision == s.revision;
  size += 1 + (has_kept ? twist_options_blob_bytes(s.kept->options) + 4 +
                              s.kept->region.vertices.size() * kept_region_bytes_per_vertex
                        : 0);

  std::string blob;
  blob.reserve(size);
  byte_codec::Writer out(blob);
  out.put_bytes(state_magic);
  out.put(state_version);
  out.put(static_cast<std::uint32_t>(vertex_count));
  out.put(static_cast<std::uint32_t>(point_count));
  out.put(s.revision);
  out.put_array(s.positions.data(), s.positions.size());
  out.put_array(s.deformer.poses().data(), point_count);
  out.put<std::uint8_t>(s.entry_open);
  out.put<std::uint8_t>(s.gesture_open);
  out.put<std::uint8_t>(s.twist.active);
  out.put(static_cast<std::uint32_t>(gesture_id.size()));
  out.put_bytes(gesture_id);
  write_entries(out, s.history);
  write_entries(out, s.redo);
  if (s.twist.active) {
    write_twist_options(out, s.twist.axis, s.twist.options);
    write_twist_region(out, s.twist.region, s.twist_source, s.twist_made_revision());
  }
  out.put<std::uint8_t>(has_kept);
  if (has_kept) {
    TwistOptions options;
    options.region = s.kept->options;
    write_twist_options(out, s.kept->axis, options);
    write_region(out, s.kept->region);
  }
  return blob;
}

void MeshEditor::State::commit_load(LoadedState& loaded) {
  std::memcpy(positions.data(), loaded.positions, 3 * mesh.vertex_count() * sizeof(float));
  deformer.set_poses(std::move(loaded.poses));  // one pose per point: does not throw
  revision = loaded.revision;
  history.swap(loaded.history);
  redo.swap(loaded.redo);
  history_bytes = loaded.history_bytes;
  redo_bytes = loaded.redo_bytes;
  entry_open = loaded.entry_open;
  gesture_open = loaded.gesture_open;
  gesture_id.swap(loaded.gesture_id);
  twist = std::move(loaded.twist);
  twist.revision = loaded.twist_made_revision ? revision : unknown_revision;
  kept.reset();  // of positions this state replaces (its revision may come again)
  if (loaded.has_kept) {
    kept.emplace(KeptRegion{revision, loaded.kept_axis, std::move(loaded.kept_options.region),
                            std::move(loaded.kept_region)});
  }
  if (!loaded.twist_source.empty()) twist_source.swap(loaded.twist_source);
  for (std::size_t i = 0; i < twist.region.vertices.size(); ++i) {
    std::memcpy(twist_source.data() + 3 * std::size_t{twist.region.vertices[i]},
                loaded.source + 3 * i * sizeof(float), 3 * sizeof(float));
  }
  // Which revision each entry showed is not in the blob; the current state's is.
  base_revision = history.empty() ? revision : unknown_revision;
  if (!history.empty()) history.back().revision = revision;
  next_epoch(vertex_mark, vertex_epoch);
  next_epoch(point_mark, point_epoch);
  if (entry_open) {
    for (const std::uint32_t v : history.back().vertices) vertex_mark[v] = vertex_epoch;
    for (const std::uint32_t j : history.back().points) point_mark[j] = point_epoch;
  }
}

void MeshEditor::load_state(std::string_view blob) {
  State& s = *state_;
  byte_codec::Reader in(blob, "load_state");
  const std::uint32_t version = in.expect_header(state_magic, oldest_state_version, state_version);
  const LoadContext context{version,        s.mesh.vertex_count(), s.deformer.point_count(),
                            s.changed_mark, s.changed_epoch,       s.slot_mark,
                            s.slot_epoch};

  // Everything is read and checked into `loaded` first; the scratch markers changed_mark and
  // slot_mark (which every command renews before use) are the only state touched before the
  // commit at the end, which cannot throw.
  LoadedState loaded;
  read_header(in, context, loaded);
  read_history(in, context, loaded);
  if (loaded.twist_active) {
    loaded.twist.active = true;
    read_twist_options(in, context.vertex_count, loaded.twist.axis, loaded.twist.options,
                       "gesture");
    loaded.source = read_twist_region(in, context, loaded.history.back(), loaded.twist.region,
                                      loaded.twist_made_revision);
    if (s.twist_source.size() != 3 * context.vertex_count) {
      loaded.twist_source.resize(3 * context.vertex_count);
    }
  }
  loaded.has_kept = version >= first_kept_version && in.get_flag("has_kept");
  if (loaded.has_kept) {
    read_twist_options(in, context.vertex_count, loaded.kept_axis, loaded.kept_options, "kept");
    read_region(in, context.vertex_count, kept_region_bytes_per_vertex, loaded.kept_region);
  }
  in.expect_end();
  s.commit_load(loaded);
}

}  // namespace deformd
