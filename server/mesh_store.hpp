#pragma once
// Where meshes are stored (MeshStorage: the data directory or the shared store), a mesh's
// stored state (MeshStore) and their data-directory forms (DataDirStorage, DirMeshStore):
// weights cache, command log, snapshots, and recovery from them.

#include <atomic>
#include <chrono>
#include <cstdint>
#include <filesystem>
#include <memory>
#include <optional>
#include <string>
#include <vector>

#include "core/editor.hpp"
#include "core/mesh_io.hpp"
#include "core/model.hpp"
#include "protocol/log_record.hpp"
#include "server/storage.hpp"

namespace deformd::server {

/// When a mesh's log is folded into a snapshot: after `commands` records, `bytes` of records or
/// `apply_seconds` of time spent applying them since the last snapshot, whichever comes first
/// (so that replaying the tail on a restart stays short however long the edit history is).
struct SnapshotPolicy {
  std::size_t commands = 1000;
  std::size_t bytes = std::size_t{8} << 20;
  double apply_seconds = 2.0;
  /// But snapshots (which hold the undo history: up to --max-history-bytes) take at most this
  /// share of the time: none while one is being written, and after one took W seconds to
  /// write, the next one waits W / write_share seconds from its start. Replaying the records
  /// since the last snapshot then takes at most about that long too.
  double write_share = 0.1;
};

/// What recovery found.
struct RecoveryReport {
  std::uint64_t revision = 0;                 ///< the revision the mesh is served at
  std::uint64_t snapshot_revision = 0;        ///< the snapshot it started from (0: the rest state)
  std::size_t replayed = 0;                   ///< records applied after the snapshot
  std::optional<std::uint64_t> recovered_at;  ///< set when a damaged record stopped the replay
  std::vector<std::string> notes;             ///< what was cut, set aside or skipped, for the log
};

/// A mesh's stored state, wherever it is kept: its weights cache, its command log and snapshots,
/// and recovery from them. Used by MeshEntry on the mesh's strand (but where said otherwise).
/// Implementations: DirMeshStore (a data directory, below) and the shared store's
/// (pg_store.hpp). Every operation that fails throws StorageError naming what failed.
class MeshStore {
 public:
  MeshStore(StoredMesh meta, SnapshotPolicy policy) : meta_(std::move(meta)), policy_(policy) {}
  virtual ~MeshStore() = default;
  MeshStore(const MeshStore&) = delete;
  MeshStore& operator=(const MeshStore&) = delete;

  const StoredMesh& meta() const { return meta_; }
  const std::string& id() const { return meta_.id; }

  /// The weights cache, when it is there, intact and made for this mesh and these options;
  /// otherwise nullopt and *why says what was wrong.
  virtual std::optional<DeformationModel> load_model_cache(std::string* why) const = 0;
  /// Stores the weights cache durably.
  virtual void save_model_cache(const DeformationModel& model) const = 0;
  /// The mesh itself: the stored upload, the --mesh file (its CRC must match) or the demo mesh.
  /// Throws MeshError, StorageError or std::runtime_error naming what is wrong.
  virtual Mesh load_mesh(const MeshLimits& limits) const = 0;

  /// For a mesh whose log is still empty: opens it.
  virtual void open_new_log() = 0;
  /// Puts `editor` (fresh from the model, history unbounded) in the state the store records:
  /// the newest snapshot that loads, then every record after it, then opens the log for
  /// appending. What was damaged and how it was repaired is in the report.
  virtual RecoveryReport recover(MeshEditor& editor) = 0;
  /// After a storage failure: puts `editor` back in the state of what is durable (reads only).
  virtual void restore_durable(MeshEditor& editor) = 0;

  /// Appends the record of `command` applied as `revision` by `author`, which took a kept
  /// region when `kept_region` (EditResult::kept_region), in apply_seconds; returns the log's
  /// generation (CommandLog::append).
  std::uint64_t append(std::uint64_t revision, const Command& command,
                       std::optional<std::string_view> author, bool kept_region,
                       double apply_seconds);
  const std::shared_ptr<CommandLog>& log() const { return log_; }
  /// True when the policy says the log is due to be folded into a snapshot.
  bool snapshot_due() const;
  /// Starts counting towards the next snapshot, which will be of `revision` (the editor's
  /// revision now): the records after it go on from here. The snapshot is being written until
  /// snapshot_written().
  void begin_snapshot(std::uint64_t revision);
  /// The snapshot begun last was written (or failed) after `seconds` (any thread).
  void snapshot_written(double seconds);
  /// Stores the snapshot of `revision` durably (any thread), then drops all but the two newest.
  virtual void write_snapshot(std::uint64_t revision, std::string_view state) const = 0;
  /// The whole log as JSON lines (log_record.hpp), only what is durable.
  virtual std::string history() const = 0;
  /// Removes the mesh from the store.
  virtual void remove() const = 0;
  /// False once the store says another instance owns the mesh (a shared store's lease was lost):
  /// the instance must stop serving it. Any thread.
  virtual bool owned() const { return true; }
  /// Tells the store the mesh's state ("ready", "failed") for the mesh list of a shared store.
  /// Never throws (a failure is logged by the store).
  virtual void announce(const std::string& /*state*/) {}
  /// This instance stops serving the mesh (its lease is given back). Never throws.
  virtual void release() {}

 protected:
  /// What begin_snapshot does to the log (a data directory starts a new segment).
  virtual void start_log_after(std::uint64_t revision) = 0;
  /// Recovery replayed `replayed` records: the snapshot policy counts from there.
  void reset_counts(std::size_t replayed);

  StoredMesh meta_;
  SnapshotPolicy policy_;
  std::shared_ptr<CommandLog> log_;

 private:
  // Since the last snapshot (strand only).
  std::size_t commands_since_ = 0, bytes_since_ = 0;
  double seconds_since_ = 0;
  std::chrono::steady_clock::time_point begun_{};  ///< of the last snapshot (strand only)
  std::atomic<bool> writing_{false};
  std::atomic<double> min_gap_seconds_{0};  ///< between two snapshots' starts (write_share)
};

/// How many snapshots a mesh keeps (the newest, and one to fall back on).
inline constexpr std::size_t kept_snapshots = 2;

/// The weights cache as stored (model.bin): the frame of storage.hpp around the key `meta`'s
/// model_key() and core's encode_model.
std::string encode_model_cache(const StoredMesh& meta, const DeformationModel& model);
/// The model in `bytes`, when they are intact and made for `meta`; else nullopt with *why.
std::optional<DeformationModel> decode_model_cache(const StoredMesh& meta, std::string_view bytes,
                                                   std::string* why);
/// A snapshot as stored (snapshot-R.bin): the frame around the revision and the editor's state.
std::string encode_snapshot(std::uint64_t revision, std::string_view state);
/// The editor's state in `bytes` when they are an intact snapshot of `revision`; else nullopt
/// with *why. The view points into `bytes`.
std::optional<std::string_view> decode_snapshot(std::string_view bytes, std::uint64_t revision,
                                                std::string* why);

/// Replays one decoded log record (or its decoding error) on `editor`: it must be the record of
/// the revision after the editor's, and apply. Returns "" when it applied (and counts it in
/// report.replayed), else what was wrong with it.
std::string replay_record(MeshEditor& editor, const protocol::Result<protocol::LogRecord>& record,
                          RecoveryReport& report);

/// The demo mesh `meta` names (source "demo"). Throws std::runtime_error when this build has none.
Mesh load_demo_mesh(const StoredMesh& meta);
/// Reads a stored mesh file's `bytes` (named `name` in errors) after checking they are the bytes
/// `meta` was stored from (size and CRC-32C). Throws MeshError or std::runtime_error.
Mesh read_stored_mesh(const StoredMesh& meta, const std::string& bytes, const std::string& name,
                      const MeshLimits& limits);

/// One mesh's files in the data directory (storage.hpp).
class DirMeshStore final : public MeshStore {
 public:
  DirMeshStore(const DataDir& dir, StoredMesh meta, SnapshotPolicy policy);

  std::optional<DeformationModel> load_model_cache(std::string* why) const override;
  void save_model_cache(const DeformationModel& model) const override;
  Mesh load_mesh(const MeshLimits& limits) const override;
  void open_new_log() override;
  /// A torn last record is cut off; a damaged record before the end stops the replay there
  /// (the damaged segment, later segments and later snapshots are moved to aside/, the good
  /// records are kept) and sets recovered_at. Throws StorageError when a file cannot be read or
  /// repaired.
  RecoveryReport recover(MeshEditor& editor) override;
  /// Reads only: the newest snapshot and the durable part of the log.
  void restore_durable(MeshEditor& editor) override;
  /// Writes snapshot-`revision`.bin durably, then removes all but the two newest snapshots.
  void write_snapshot(std::uint64_t revision, std::string_view state) const override;
  /// Every segment, the current one up to what is durable.
  std::string history() const override;
  /// Removes the mesh's directory.
  void remove() const override;

 private:
  void start_log_after(std::uint64_t revision) override;
  SegmentLog& segments() const { return static_cast<SegmentLog&>(*log_); }
  std::uint64_t replay_from(MeshEditor& editor, std::uint64_t snapshot_revision,
                            RecoveryReport& report, bool repair);
  std::uint64_t load_newest_snapshot(MeshEditor& editor, RecoveryReport& report, bool repair);

  const DataDir& dir_;
};

/// The store of every mesh, as the server's API, its start and its claims use it, with two
/// implementations: the data directory of one instance (DataDirStorage, below) and the shared
/// store of a cluster (PgStore, pg_store.hpp). Thread-safe. Every operation that fails throws
/// StorageError naming what failed.
class MeshStorage {
 public:
  virtual ~MeshStorage() = default;
  /// True when other instances reach it too: a mesh is then served under a lease (cluster.hpp).
  virtual bool shared() const = 0;
  /// The stored mesh `id`, or nullopt when there is none.
  virtual std::optional<StoredMesh> find(const std::string& id) = 0;
  /// Stores a new mesh and its file (`file` empty: none, a demo mesh) durably. False when the
  /// id is taken: nothing written, and *existing (when given) holds the stored mesh's meta.
  virtual bool create_mesh(const StoredMesh& meta, std::string_view file, StoredMesh* existing) = 0;
  /// Removes a mesh with everything stored of it.
  virtual void remove_mesh(const std::string& id) = 0;
  /// The stored state of the mesh `meta`, for the MeshEntry that serves it; `epoch`: the lease
  /// its writes carry (a shared store's; 0 for one that is not shared).
  virtual std::shared_ptr<MeshStore> open(StoredMesh meta, SnapshotPolicy policy,
                                          std::uint64_t epoch) = 0;
};

/// MeshStorage in a data directory (one instance): meshes are DataDir's directories.
class DataDirStorage final : public MeshStorage {
 public:
  explicit DataDirStorage(const DataDir& dir) : dir_(dir) {}
  bool shared() const override { return false; }
  std::optional<StoredMesh> find(const std::string& id) override;
  bool create_mesh(const StoredMesh& meta, std::string_view file, StoredMesh* existing) override;
  void remove_mesh(const std::string& id) override;
  std::shared_ptr<MeshStore> open(StoredMesh meta, SnapshotPolicy policy,
                                  std::uint64_t epoch) override;

 private:
  const DataDir& dir_;
};

}  // namespace deformd::server
