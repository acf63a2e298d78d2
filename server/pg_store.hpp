#pragma once
// The shared store (--store-url): PostgreSQL holds every mesh, its weights cache, snapshots and
// command log, and the leases that say which instance serves which mesh (docs/SCALING.md).
//
//   deformd.meshes       (id, meta, file)                    meta as meta.json; the mesh file
//   deformd.model_cache  (mesh_id, data)                     the weights cache (model.bin's bytes)
//   deformd.snapshots    (mesh_id, revision, parts, bytes)   the two newest snapshots' heads
//   deformd.snapshot_parts (mesh_id, revision, part, data)   their bytes (snapshot-R.bin's), in
//                                                            parts (snapshot_part_bytes)
//   deformd.commands     (mesh_id, revision, record, ...)    PRIMARY KEY (mesh_id, revision)
//   deformd.commands_aside                                   records a recovery could not apply
//   deformd.leases       (mesh_id, owner, epoch, expires_at, owner_pid, owner_started, state,
//                         wanted_by)
//
// Fencing: a command is stored by a transaction that first locks the mesh's lease row (FOR
// SHARE) and checks that this instance holds it under the same epoch and that it has not
// expired; the primary key then refuses a second write of any revision. A takeover updates the
// same row, so it either waits for such a transaction or makes it see the new owner.
// A lease is free when it has expired or when the database session of its holder (owner_pid,
// owner_started: the holder's renewal connection) has ended, as it does at once when the holder
// process dies.

#include <condition_variable>
#include <cstdint>
#include <functional>
#include <map>
#include <memory>
#include <mutex>
#include <optional>
#include <string>
#include <thread>
#include <vector>

#include "server/mesh_store.hpp"
#include "server/pg_connection.hpp"

namespace deformd::server {

struct SharedStoreOptions {
  std::string url;       ///< libpq connection string or URI
  std::string instance;  ///< this instance's name in leases and records
  /// A lease not renewed for this long may be taken by another instance. Renewals run every
  /// quarter of it (at most every second).
  double lease_seconds = 10;
  /// A snapshot is stored in parts of this many bytes, each its own commit (commands' commits
  /// wait for the WAL written before them: one part at most, not the whole snapshot).
  std::size_t snapshot_part_bytes = std::size_t{1} << 20;
};

/// What the mesh list shows of a stored mesh: the same through every instance.
struct StoredListing {
  StoredMesh meta;
  std::uint64_t revision = 0;  ///< the newest stored revision
  std::string owner;           ///< the instance holding a live lease, or empty
  std::string state;           ///< the owner's word ("loading", "ready", "failed"), or "stored"
};

/// A lease this instance took: the epoch its writes must carry.
struct Claim {
  bool taken = false;
  std::uint64_t epoch = 0;
  std::string holder;  ///< when not taken: the instance that holds it
};

/// Called by the renewals for a lease this instance must stop using: lost (another instance took
/// it, or it expired) with wanted false; asked for by another instance with wanted true.
using LostLease =
    std::function<void(const std::string& id, std::uint64_t epoch, bool wanted)>;

/// MeshStorage shared by the instances of a cluster, with the leases that say which one serves
/// a mesh.
class PgStore final : public MeshStorage {
 public:
  /// Connects (the renewal connection, whose session identifies this instance's leases) and
  /// creates the schema when missing. Throws PgError.
  explicit PgStore(SharedStoreOptions options);
  /// Stops the renewals and gives back every lease still held.
  ~PgStore();
  PgStore(const PgStore&) = delete;
  PgStore& operator=(const PgStore&) = delete;

  const SharedStoreOptions& options() const { return options_; }
  bool shared() const override { return true; }

  /// Every stored mesh, by id.
  std::vector<StoredListing> list();
  /// The stored mesh `id`, or nullopt.
  std::optional<StoredMesh> find(const std::string& id) override;
  /// In one transaction.
  bool create_mesh(const StoredMesh& meta, std::string_view file, StoredMesh* existing) override;
  void remove_mesh(const std::string& id) override;

  /// Takes the lease of `id` when it is free, expired, its holder's session ended, or already
  /// this instance's (a new epoch each time). When another live instance holds it, asks it to
  /// hand the mesh over (wanted_by: it lets go at its next renewal) and says who holds it.
  Claim acquire(const std::string& id);
  /// Gives the lease back (when it is still this epoch's).
  void release(const std::string& id, std::uint64_t epoch);
  /// Records the held mesh's state for the list ("loading", "ready", "failed").
  void set_state(const std::string& id, std::uint64_t epoch, const std::string& state);
  /// Whether this instance still holds `id` under `epoch` as far as the last renewal knows.
  bool holds(const std::string& id, std::uint64_t epoch) const;

  /// Starts the renewal thread; `lost` runs on it (each renewal again while a wanted lease is
  /// still held): this instance must stop serving the mesh, and release a wanted lease.
  void start_renewals(LostLease lost);

  /// The stored state of a mesh whose lease this instance holds under `epoch`.
  std::shared_ptr<MeshStore> open(StoredMesh meta, SnapshotPolicy policy,
                                  std::uint64_t epoch) override;

  PgPool& pool() { return pool_; }

 private:
  void create_schema();
  /// One renewal: every held lease extended; the lost and the wanted reported.
  void renew(const LostLease& lost);
  void run_renewals(LostLease lost);
  /// The renewal connection (made again when it broke), with its session's identity.
  PgConnection& owner_connection();

  const SharedStoreOptions options_;
  PgPool pool_;
  std::unique_ptr<PgConnection> owner_;  ///< renewal thread only (and the constructor)
  std::string owner_pid_, owner_started_;
  mutable std::mutex mutex_;  // guards the fields below
  std::map<std::string, std::uint64_t> held_;  ///< lease epochs by mesh id
  std::condition_variable wake_;
  bool stopping_ = false;
  std::thread renewals_;
};

}  // namespace deformd::server
