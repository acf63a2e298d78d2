#pragma once
// One mesh's files in the data directory (storage.hpp): its weights cache, its command log and
// snapshots, and recovery from them. Used by MeshEntry on the mesh's strand.

#include <cstdint>
#include <filesystem>
#include <memory>
#include <optional>
#include <string>
#include <vector>

#include "core/editor.hpp"
#include "core/mesh_io.hpp"
#include "core/model.hpp"
#include "server/storage.hpp"

namespace deformd::server {

/// When a mesh's log is folded into a snapshot: after `commands` records, `bytes` of records or
/// `apply_seconds` of time spent applying them since the last snapshot, whichever comes first
/// (so that replaying the tail on a restart stays short however long the edit history is).
struct SnapshotPolicy {
  std::size_t commands = 1000;
  std::size_t bytes = std::size_t{8} << 20;
  double apply_seconds = 2.0;
};

/// What recovery found.
struct RecoveryReport {
  std::uint64_t revision = 0;                 ///< the revision the mesh is served at
  std::uint64_t snapshot_revision = 0;        ///< the snapshot it started from (0: the rest state)
  std::size_t replayed = 0;                   ///< records applied after the snapshot
  std::optional<std::uint64_t> recovered_at;  ///< set when a damaged record stopped the replay
  std::vector<std::string> notes;             ///< what was cut, set aside or skipped, for the log
};

class MeshStore {
 public:
  MeshStore(const DataDir& dir, StoredMesh meta, SnapshotPolicy policy);

  const StoredMesh& meta() const { return meta_; }
  const std::string& id() const { return meta_.id; }

  /// The weights cache, when it is there, intact and made for this mesh and these options;
  /// otherwise nullopt and *why says what was wrong.
  std::optional<DeformationModel> load_model_cache(std::string* why) const;
  /// Writes model.bin durably. Throws StorageError.
  void save_model_cache(const DeformationModel& model) const;
  /// The mesh itself: the stored upload, the --mesh file (its CRC must match) or the demo mesh.
  /// Throws MeshError, StorageError or std::runtime_error naming what is wrong.
  Mesh load_mesh(const MeshLimits& limits) const;

  /// For a mesh whose log is still empty: opens it.
  void open_new_log();
  /// Puts `editor` (fresh from the model, history unbounded) in the state the files record: the
  /// newest snapshot that loads, then every record after it. A torn last record is cut off; a
  /// damaged record before the end stops the replay there (the damaged segment, later segments
  /// and later snapshots are moved to aside/, the good records are kept) and sets
  /// recovered_at. Then opens the log for appending. Throws StorageError when a file cannot be
  /// read or repaired.
  RecoveryReport recover(MeshEditor& editor);
  /// After a storage failure: puts `editor` back in the state of what is durable (reads only:
  /// the newest snapshot and the durable part of the log). Throws StorageError.
  void restore_durable(MeshEditor& editor);

  /// Appends the record of `command` applied as `revision` (it took apply_seconds); returns
  /// the log's generation (CommandLog::append). Throws StorageError.
  std::uint64_t append(std::uint64_t revision, const Command& command, double apply_seconds);
  const std::shared_ptr<CommandLog>& log() const { return log_; }
  /// True when the policy says the log is due to be folded into a snapshot.
  bool snapshot_due() const;
  /// Starts a new segment after `revision` (the editor's revision now). Throws StorageError.
  void begin_snapshot(std::uint64_t revision);
  /// Writes snapshot-`revision`.bin durably (any thread), then removes all but the two newest
  /// snapshots. Throws StorageError.
  void write_snapshot(std::uint64_t revision, std::string_view state) const;
  /// The whole log as JSON lines: every segment, the current one up to what is durable.
  std::string history() const;
  /// Removes the mesh's directory.
  void remove() const;

 private:
  std::uint64_t replay_from(MeshEditor& editor, std::uint64_t snapshot_revision,
                            RecoveryReport& report, bool repair);
  std::uint64_t load_newest_snapshot(MeshEditor& editor, RecoveryReport& report, bool repair);

  const DataDir& dir_;
  StoredMesh meta_;
  SnapshotPolicy policy_;
  std::shared_ptr<CommandLog> log_;
  // Since the last snapshot (strand only).
  std::size_t commands_since_ = 0, bytes_since_ = 0;
  double seconds_since_ = 0;
};

}  // namespace deformd::server
