#include "editor.hpp"

#include <algorithm>
#include <cmath>
#include <deque>
#include <optional>
#include <span>
#include <utility>

namespace deformd {
namespace {

/// One undoable step: the before and after values of what it touched.
struct Entry {
  /// reset: `before` holds every vertex (vertex order), the after state is the rest mesh.
  bool all_vertices = false;
  std::vector<std::uint32_t> vertices;  ///< each once, in order of first touch
  std::vector<float> before;            ///< 3 floats per entry of `vertices`
  std::vector<float> after;             ///< filled when the entry closes
  std::vector<std::uint32_t> points;    ///< control points whose pose changed, each once
  std::vector<PointPose> poses_before;
  std::vector<PointPose> poses_after;  ///< filled when the entry closes

  std::size_t bytes() const {
    return sizeof(Entry) + vertices.size() * sizeof(std::uint32_t) +
           (before.size() + after.size()) * sizeof(float) + points.size() * sizeof(std::uint32_t) +
           (poses_before.size() + poses_after.size()) * sizeof(PointPose);
  }
};

/// The twist of the open gesture: later twists of the gesture restart from the positions the
/// region's vertices had before the gesture's first twist (State::twist_source).
struct GestureTwist {
  bool active = false;
  TwistAxis axis;
  TwistOptions options;
  TwistRegion region;
};

bool same_region_options(const TwistOptions& a, const TwistOptions& b) {
  const bool same_sphere = a.mask_sphere.has_value() == b.mask_sphere.has_value() &&
                           (!a.mask_sphere || (a.mask_sphere->centre == b.mask_sphere->centre &&
                                               a.mask_sphere->radius == b.mask_sphere->radius));
  return a.mode == b.mode && a.paper_distance == b.paper_distance &&
         a.lower_limit == b.lower_limit && a.upper_limit == b.upper_limit &&
         a.smooth_ramp == b.smooth_ramp && a.falloff == b.falloff &&
         a.mask_vertices == b.mask_vertices && same_sphere;
}

bool same_axis(const TwistAxis& a, const TwistAxis& b) {
  return a.from == b.from && a.to == b.to;
}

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

  std::deque<Entry> history;      ///< oldest first; back() is the open entry while entry_open
  std::size_t history_bytes = 0;  ///< of the closed entries in `history`
  std::size_t redo_bytes = 0;     ///< of the entries in `redo`
  std::vector<Entry> redo;        ///< next redo at back()

  bool entry_open = false;    ///< history.back() is still collecting changes
  bool gesture_open = false;  ///< ... and belongs to the gesture `gesture_id`
  std::string gesture_id;
  GestureTwist twist;
  std::vector<float> twist_source;  ///< 3V floats, valid at twist.region's vertices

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
    history.emplace_back();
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

  /// Closes the open entry, if any: records its after values and trims the history (never
  /// dropping the newest entry).
  void close_entry() {
    if (!entry_open) return;
    Entry& entry = history.back();
    if (!entry.all_vertices) {
      entry.after.resize(entry.before.size());
      for (std::size_t i = 0; i < entry.vertices.size(); ++i) {
        std::copy_n(positions.begin() + 3 * std::size_t{entry.vertices[i]}, 3,
                    entry.after.begin() + 3 * i);
      }
    }
    entry.poses_after.resize(entry.points.size());
    for (std::size_t i = 0; i < entry.points.size(); ++i) {
      entry.poses_after[i] = deformer.pose(entry.points[i]);
    }
    history_bytes += entry.bytes();
    while (history.size() > 1 && (history.size() > options.max_history_entries ||
                                  history_bytes > options.max_history_bytes)) {
      history_bytes -= history.front().bytes();
      history.pop_front();
    }
    entry_open = false;
    gesture_open = false;
    twist.active = false;
  }

  void record_point(Entry& entry, std::uint32_t point) {
    if (point_mark[point] == point_epoch) return;
    point_mark[point] = point_epoch;
    entry.points.push_back(point);
    entry.poses_before.push_back(deformer.pose(point));
  }

  /// record_vertex with the value v had before the command (`before`: 3 floats).
  void record_vertex_value(Entry& entry, std::uint32_t v, const float* before) {
    if (vertex_mark[v] == vertex_epoch) return;
    vertex_mark[v] = vertex_epoch;
    entry.vertices.push_back(v);
    entry.before.insert(entry.before.end(), before, before + 3);
  }

  void record_point_pose(Entry& entry, std::uint32_t point, const PointPose& before) {
    if (point_mark[point] == point_epoch) return;
    point_mark[point] = point_epoch;
    entry.points.push_back(point);
    entry.poses_before.push_back(before);
  }

  void save(std::span<const std::uint32_t> vertices, Saved& saved) const {
    for (const std::uint32_t v : vertices) {
      saved.vertices.push_back(v);
      saved.values.insert(saved.values.end(), positions.begin() + 3 * std::size_t{v},
                          positions.begin() + 3 * std::size_t{v} + 3);
    }
  }

  void restore(const Saved& saved) {
    write_positions(saved.vertices, saved.values);
  }

  /// Swaps the saved values with the positions (forward), or back (reverse order, so that a
  /// vertex saved twice ends where it was).
  void swap_saved(Saved& saved, bool back) {
    const std::size_t n = saved.vertices.size();
    for (std::size_t k = 0; k < n; ++k) {
      const std::size_t i = back ? n - 1 - k : k;
      float* p = positions.data() + 3 * std::size_t{saved.vertices[i]};
      std::swap_ranges(p, p + 3, saved.values.begin() + 3 * i);
    }
  }

  /// begin_entry for a command already applied, whose vertices' earlier values are in `saved`:
  /// an entry it closes records its after values as they were before the command.
  Entry& begin_entry_after(const std::optional<std::string>& gesture, Saved& saved) {
    const bool joins = gesture_open && gesture && *gesture == gesture_id;
    if (!entry_open || joins) return begin_entry(gesture);
    swap_saved(saved, false);
    close_entry();
    swap_saved(saved, true);
    return begin_entry(gesture);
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

  /// Sets the poses of `points` to `poses` without touching positions.
  void set_poses(std::span<const std::uint32_t> points, std::span<const PointPose> poses) {
    std::vector<PointPose> all = deformer.poses();
    for (std::size_t i = 0; i < points.size(); ++i) all[points[i]] = poses[i];
    deformer.set_poses(std::move(all));
  }

  EditResult changed(std::vector<std::uint32_t> vertices) {
    ++revision;
    return EditResult{revision, false, std::move(vertices)};
  }

  EditResult all_changed() {
    ++revision;
    return EditResult{revision, true, {}};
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
      save(columns.vertices.subspan(columns.offsets[change.point],
                                    columns.offsets[change.point + 1] -
                                        columns.offsets[change.point]),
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
    Entry& entry = begin_entry_after(gesture, saved_first);
    twist.active = false;  // a later twist of the gesture starts from the moved positions
    for (const PoseChange& old : saved_poses) record_point_pose(entry, old.point, old.pose);
    for (std::size_t i = 0; i < saved_first.vertices.size(); ++i) {
      record_vertex_value(entry, saved_first.vertices[i], saved_first.values.data() + 3 * i);
    }
    finish_command(gesture);
    return changed(std::move(touched));
  }

  EditResult move(const MoveCommand& move, const std::optional<std::string>& gesture) {
    for (std::size_t i = 0; i < move.points.size(); ++i) {
      if (move.points[i].id >= deformer.point_count()) {
        unknown_point("points[" + std::to_string(i) + "].id", move.points[i].id);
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

  EditResult rotate(const RotateCommand& rotate, const std::optional<std::string>& gesture) {
    if (rotate.id >= deformer.point_count()) unknown_point("id", rotate.id);
    const double scale =
        std::max({std::abs(rotate.axis[0]), std::abs(rotate.axis[1]), std::abs(rotate.axis[2])});
    if (!std::isfinite(scale) || scale == 0 || !std::isfinite(rotate.angle)) {
      throw CommandError("bad_argument",
                         "rotate: the axis must be finite and not zero, the "
                         "angle finite");
    }
    Vec3d u{rotate.axis[0] / scale, rotate.axis[1] / scale, rotate.axis[2] / scale};
    const double length = std::sqrt(u[0] * u[0] + u[1] * u[1] + u[2] * u[2]);
    for (double& c : u) c /= length;
    start_changes();
    PointPose& pose = pending_pose(rotate.id);
    pose.frame = multiply(rotation(u, rotate.angle), pose.frame);
    return apply_changes(gesture);
  }

  EditResult scale(const ScaleCommand& scale, const std::optional<std::string>& gesture) {
    if (scale.id >= deformer.point_count()) unknown_point("id", scale.id);
    for (const double f : scale.factors) {
      if (!std::isfinite(f) || !(f > 0)) {
        throw CommandError("bad_argument", "scale: the factors must be finite and > 0");
      }
    }
    start_changes();
    PointPose& pose = pending_pose(scale.id);
    const auto& f = scale.factors;
    pose.frame = multiply({f[0], 0, 0, 0, f[1], 0, 0, 0, f[2]}, pose.frame);
    return apply_changes(gesture);
  }

  TwistRegion region_of(const TwistCommand& command) const {
    try {
      return twist_region(positions.data(), mesh.vertex_count(), mesh.triangles, command.axis,
                          command.options);
    } catch (const std::invalid_argument& error) {
      throw CommandError("bad_argument", std::string("twist: ") + error.what());
    } catch (const std::length_error& error) {
      throw CommandError("too_large", std::string("twist: ") + error.what());
    }
  }

  EditResult twist_command(const TwistCommand& command, const std::optional<std::string>& gesture) {
    if (!std::isfinite(command.options.start_angle) || !std::isfinite(command.options.end_angle)) {
      throw CommandError("bad_argument", "twist: the angles must be finite");
    }
    const bool joins = gesture_open && gesture && *gesture == gesture_id && twist.active;
    if (joins && same_axis(command.axis, twist.axis) &&
        same_region_options(command.options, twist.options)) {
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
      return changed(twist.region.vertices);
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
    auto put_back = [&] {
      restore(saved_second);
      restore(saved_first);
      if (joins) twist.region.vertices = std::move(restored);
    };
    TwistRegion region;
    try {
      region = region_of(command);
    } catch (const CommandError&) {
      put_back();
      throw;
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
    Entry& entry = begin_entry_after(gesture, saved_second);
    for (std::size_t i = 0; i < saved_second.vertices.size(); ++i) {
      record_vertex_value(entry, saved_second.vertices[i], saved_second.values.data() + 3 * i);
    }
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
    return changed(std::move(changed_vertices));
  }

  EditResult undo() {
    if (history.empty()) throw CommandError("nothing_to_undo", "undo: nothing to undo");
    close_entry();
    Entry entry = std::move(history.back());
    history.pop_back();
    history_bytes -= entry.bytes();
    if (entry.all_vertices) {
      positions = entry.before;
    } else {
      write_positions(entry.vertices, entry.before);
    }
    set_poses(entry.points, entry.poses_before);
    redo_bytes += entry.bytes();
    redo.push_back(std::move(entry));
    return redo.back().all_vertices ? all_changed() : changed(redo.back().vertices);
  }

  EditResult redo_command() {
    // An open entry means an empty redo stack, so a refused redo leaves the gesture open.
    if (redo.empty()) throw CommandError("nothing_to_redo", "redo: nothing to redo");
    close_entry();
    Entry entry = std::move(redo.back());
    redo.pop_back();
    redo_bytes -= entry.bytes();
    if (entry.all_vertices) {
      positions = deformer.rest_positions();
    } else {
      write_positions(entry.vertices, entry.after);
    }
    set_poses(entry.points, entry.poses_after);
    history_bytes += entry.bytes();
    history.push_back(std::move(entry));
    return history.back().all_vertices ? all_changed() : changed(history.back().vertices);
  }

  EditResult reset() {
    Entry& entry = begin_entry(std::nullopt);
    entry.all_vertices = true;
    entry.before = positions;
    const std::vector<float>& rest_points = deformer.rest_points().positions;
    for (std::uint32_t j = 0; j < deformer.point_count(); ++j) {
      if (!is_rest(deformer.pose(j), rest_points.data() + 3 * std::size_t{j})) {
        record_point(entry, j);
      }
    }
    positions = deformer.rest_positions();
    deformer.reset_poses();
    close_entry();
    return all_changed();
  }

  void write_positions(std::span<const std::uint32_t> vertices, std::span<const float> values) {
    for (std::size_t i = 0; i < vertices.size(); ++i) {
      std::copy_n(values.begin() + 3 * i, 3, positions.begin() + 3 * std::size_t{vertices[i]});
    }
  }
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

EditResult MeshEditor::apply(const Command& command) {
  State& s = *state_;
  const auto& gesture = command.gesture;
  if (const auto* move = std::get_if<MoveCommand>(&command.body)) return s.move(*move, gesture);
  if (const auto* rotate = std::get_if<RotateCommand>(&command.body)) {
    return s.rotate(*rotate, gesture);
  }
  if (const auto* scale = std::get_if<ScaleCommand>(&command.body)) {
    return s.scale(*scale, gesture);
  }
  if (const auto* twist = std::get_if<TwistCommand>(&command.body)) {
    return s.twist_command(*twist, gesture);
  }
  if (std::holds_alternative<UndoCommand>(command.body)) return s.undo();
  if (std::holds_alternative<RedoCommand>(command.body)) return s.redo_command();
  return s.reset();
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
    s.history.pop_front();
  }
  return freed;
}

std::size_t MeshEditor::memory_bytes() const {
  const State& s = *state_;
  auto held = [](const auto& v) { return v.capacity() * sizeof(v[0]); };
  return sizeof(State) + held(s.mesh.positions) + held(s.mesh.normals) +
         held(s.mesh.triangles) + held(s.positions) + held(s.twist_source) +
         held(s.vertex_mark) + held(s.changed_mark) + held(s.point_mark) + held(s.slot_mark) +
         held(s.slot_index) + s.deformer.memory_bytes() + history_bytes();
}

void MeshEditor::end_gesture() {
  state_->close_entry();
}

}  // namespace deformd
