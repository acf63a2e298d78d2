#include "server/pg_store.hpp"

#include <algorithm>
#include <atomic>
#include <chrono>
#include <cstdio>

#include "protocol/log_record.hpp"

namespace deformd::server {
namespace {

using P = PgParam;

const char* const schema_sql = R"sql(
CREATE SCHEMA IF NOT EXISTS deformd;
CREATE TABLE IF NOT EXISTS deformd.meshes (
  id text PRIMARY KEY,
  meta text NOT NULL,
  file bytea,
  created_at timestamptz NOT NULL DEFAULT now());
CREATE TABLE IF NOT EXISTS deformd.model_cache (
  mesh_id text PRIMARY KEY REFERENCES deformd.meshes ON DELETE CASCADE,
  data bytea NOT NULL);
CREATE TABLE IF NOT EXISTS deformd.snapshots (
  mesh_id text NOT NULL REFERENCES deformd.meshes ON DELETE CASCADE,
  revision bigint NOT NULL,
  parts integer NOT NULL,
  bytes bigint NOT NULL,
  PRIMARY KEY (mesh_id, revision));
CREATE TABLE IF NOT EXISTS deformd.snapshot_parts (
  mesh_id text NOT NULL REFERENCES deformd.meshes ON DELETE CASCADE,
  revision bigint NOT NULL,
  part integer NOT NULL,
  data bytea NOT NULL,
  PRIMARY KEY (mesh_id, revision, part));
CREATE TABLE IF NOT EXISTS deformd.commands (
  mesh_id text NOT NULL REFERENCES deformd.meshes ON DELETE CASCADE,
  revision bigint NOT NULL,
  record text NOT NULL,
  written_by text NOT NULL,
  epoch bigint NOT NULL,
  written_at timestamptz NOT NULL DEFAULT now(),
  PRIMARY KEY (mesh_id, revision));
CREATE TABLE IF NOT EXISTS deformd.commands_aside (
  mesh_id text NOT NULL,
  revision bigint NOT NULL,
  record text NOT NULL,
  written_by text NOT NULL,
  epoch bigint NOT NULL,
  written_at timestamptz NOT NULL,
  set_aside_at timestamptz NOT NULL DEFAULT now(),
  why text NOT NULL);
CREATE TABLE IF NOT EXISTS deformd.leases (
  mesh_id text PRIMARY KEY REFERENCES deformd.meshes ON DELETE CASCADE,
  owner text NOT NULL,
  epoch bigint NOT NULL,
  expires_at timestamptz NOT NULL,
  owner_pid integer NOT NULL,
  owner_started timestamptz NOT NULL,
  state text NOT NULL DEFAULT 'loading',
  wanted_by text);
-- Positions and weights compress poorly: stored out of line as they are, not through pglz
-- (which cost most of a snapshot's write time).
ALTER TABLE deformd.meshes ALTER COLUMN file SET STORAGE EXTERNAL;
ALTER TABLE deformd.model_cache ALTER COLUMN data SET STORAGE EXTERNAL;
ALTER TABLE deformd.snapshot_parts ALTER COLUMN data SET STORAGE EXTERNAL;
)sql";

/// A lease is live when it has not expired and its holder's session is still connected.
const char* const lease_live_sql =
    "(l.expires_at > now() AND EXISTS (SELECT 1 FROM pg_stat_activity a "
    "WHERE a.pid = l.owner_pid AND a.backend_start = l.owner_started))";

std::string seconds_text(double seconds) {
  return std::to_string(seconds);
}

/// The records a sync writes: consecutive revisions from `first`.
struct Pending {
  std::uint64_t first = 0;
  std::string lines;  ///< records without their newline, joined by '\n'
  std::size_t count = 0;
};

/// A mesh's command log in deformd.commands: appends wait in memory; sync() stores them in one
/// transaction that checks the lease first (the fence). A sync refused because the lease is gone
/// marks the log lost: the mesh belongs to another instance now.
class PgCommandLog final : public CommandLog {
 public:
  PgCommandLog(PgStore& store, std::string mesh, std::uint64_t epoch, std::uint64_t durable)
      : store_(store), mesh_(std::move(mesh)), epoch_(std::to_string(epoch)), durable_(durable) {}

  std::uint64_t append(std::uint64_t revision, std::string_view record) override {
    std::lock_guard lock(mutex_);
    if (failed_) throw StorageError("the command log of mesh " + mesh_ + " failed earlier");
    const std::uint64_t expected = pending_.count ? pending_.first + pending_.count : durable_ + 1;
    if (revision != expected) {
      failed_ = true;
      throw StorageError("mesh " + mesh_ + ": record of revision " + std::to_string(revision) +
                         " appended after " + std::to_string(expected - 1));
    }
    if (record.size() && record.back() == '\n') record.remove_suffix(1);
    if (!pending_.count) pending_.first = revision;
    if (pending_.count) pending_.lines += '\n';
    pending_.lines += record;
    ++pending_.count;
    return generation_;
  }

  std::uint64_t generation() const override {
    std::lock_guard lock(mutex_);
    return generation_;
  }

  bool sync() override {
    // One sync at a time (the journal's, and a snapshot's on the strand): each stores what the
    // last one left pending.
    std::lock_guard syncing(sync_mutex_);
    Pending batch;
    {
      std::lock_guard lock(mutex_);
      if (failed_) return false;
      if (!pending_.count) return true;
      batch = pending_;
    }
    bool ok = true, fenced = false;
    try {
      // One statement, so one round trip and one commit: the lease row is locked (FOR SHARE)
      // and checked, then the records inserted, or none when the lease is not this epoch's.
      auto db = store_.pool().get();
      const PgResult inserted = db->exec(
          "WITH lease AS (SELECT 1 FROM deformd.leases WHERE mesh_id = $1 AND owner = $2 AND "
          "epoch = $3::bigint AND expires_at > now() FOR SHARE) "
          "INSERT INTO deformd.commands (mesh_id, revision, record, written_by, epoch) "
          "SELECT $1, $4::bigint + u.n - 1, u.line, $2, $3::bigint "
          "FROM unnest(string_to_array($5, E'\\n')) WITH ORDINALITY AS u(line, n) "
          "WHERE EXISTS (SELECT 1 FROM lease)",
          {P::text(mesh_), P::text(store_.options().instance), P::text(epoch_),
           P::text(std::to_string(batch.first)), P::text(batch.lines)});
      if (inserted.affected() != batch.count) fenced = true;
    } catch (const PgError& e) {
      ok = false;
      fenced = e.unique_violation();  // another instance wrote one of these revisions
      error_ = e.what();
    }
    std::lock_guard lock(mutex_);
    if (fenced) {
      lost_ = true;
      error_ = "mesh " + mesh_ + ": another instance holds it now";
    }
    if (!ok || fenced) {
      failed_ = true;
      return false;
    }
    // What was appended meanwhile stays pending.
    pending_.lines.erase(0, std::min(pending_.lines.size(), batch.lines.size() + 1));
    pending_.count -= batch.count;
    pending_.first += batch.count;
    durable_ = batch.first + batch.count - 1;
    return !failed_;
  }

  void rollback() override {
    std::lock_guard lock(mutex_);
    if (lost_) throw StorageError(error_);
    pending_ = Pending{};
    ++generation_;
    failed_ = false;
  }

  bool failed() const override {
    std::lock_guard lock(mutex_);
    return failed_;
  }
  bool lost() const {
    std::lock_guard lock(mutex_);
    return lost_;
  }
  std::uint64_t durable() const {
    std::lock_guard lock(mutex_);
    return durable_;
  }

 private:
  PgStore& store_;
  const std::string mesh_;
  const std::string epoch_;
  std::mutex sync_mutex_;
  mutable std::mutex mutex_;
  Pending pending_;
  std::uint64_t durable_ = 0;  ///< the newest revision stored
  std::uint64_t generation_ = 0;
  bool failed_ = false;
  bool lost_ = false;
  std::string error_;
};

/// A mesh whose lease this instance holds: its rows in the shared store.
class PgMeshStore final : public MeshStore {
 public:
  PgMeshStore(PgStore& store, StoredMesh meta, SnapshotPolicy policy, std::uint64_t epoch)
      : MeshStore(std::move(meta), policy), store_(store), epoch_(epoch) {}

  std::optional<DeformationModel> load_model_cache(std::string* why) const override {
    try {
      auto db = store_.pool().get();
      const PgResult r = db->exec("SELECT data FROM deformd.model_cache WHERE mesh_id = $1",
                                  {P::text(id())}, true);
      if (r.rows() == 0) {
        *why = "no weights cache";
        return std::nullopt;
      }
      return decode_model_cache(meta_, r.get(0, 0), why);
    } catch (const std::exception& e) {
      *why = e.what();
      return std::nullopt;
    }
  }

  void save_model_cache(const DeformationModel& model) const override {
    const std::string bytes = encode_model_cache(meta_, model);
    auto db = store_.pool().get();
    db->exec(
        "INSERT INTO deformd.model_cache (mesh_id, data) VALUES ($1, $2) "
        "ON CONFLICT (mesh_id) DO UPDATE SET data = excluded.data",
        {P::text(id()), P::bytes(bytes)});
  }

  Mesh load_mesh(const MeshLimits& limits) const override {
    if (meta_.source == "demo") return load_demo_mesh(meta_);
    auto db = store_.pool().get();
    const PgResult r =
        db->exec("SELECT file FROM deformd.meshes WHERE id = $1", {P::text(id())}, true);
    if (r.rows() == 0 || r.is_null(0, 0)) {
      throw StorageError("mesh " + id() + ": its file is not in the store");
    }
    const std::string bytes(r.get(0, 0));
    return read_stored_mesh(meta_, bytes, "mesh " + id() + " (stored)", limits);
  }

  void open_new_log() override { log_ = std::make_shared<PgCommandLog>(store_, id(), epoch_, 0); }

  RecoveryReport recover(MeshEditor& editor) override {
    RecoveryReport report;
    report.snapshot_revision = load_newest_snapshot(editor, report);
    auto db = store_.pool().get();
    const PgResult rows = db->exec(
        "SELECT revision, record FROM deformd.commands WHERE mesh_id = $1 AND revision > $2 "
        "ORDER BY revision",
        {P::text(id()), P::text(std::to_string(report.snapshot_revision))});
    for (int i = 0; i < rows.rows(); ++i) {
      const auto revision = static_cast<std::uint64_t>(rows.integer(i, 0));
      const auto record = protocol::decode_log_record(rows.get(i, 1));
      // The row's key must be the record's own revision.
      const std::string damage =
          record.ok() && record.value().revision != revision
              ? "row " + std::to_string(revision) + " holds the record of revision " +
                    std::to_string(record.value().revision)
              : replay_record(editor, record, report);
      if (damage.empty()) continue;
      set_aside_from(*db, revision, damage);
      report.notes.push_back("the record of revision " + std::to_string(revision) + " (" + damage +
                             ") and those after it were moved to deformd.commands_aside");
      report.recovered_at = editor.revision();
      break;
    }
    report.revision = editor.revision();
    log_ = std::make_shared<PgCommandLog>(store_, id(), epoch_, editor.revision());
    reset_counts(report.replayed);
    return report;
  }

  void restore_durable(MeshEditor& editor) override {
    RecoveryReport report;
    const std::uint64_t snapshot = load_newest_snapshot(editor, report);
    const std::uint64_t durable = log_ ? static_cast<PgCommandLog&>(*log_).durable() : 0;
    auto db = store_.pool().get();
    const PgResult rows = db->exec(
        "SELECT record FROM deformd.commands WHERE mesh_id = $1 AND revision > $2 AND "
        "revision <= $3 ORDER BY revision",
        {P::text(id()), P::text(std::to_string(snapshot)), P::text(std::to_string(durable))});
    for (int i = 0; i < rows.rows(); ++i) {
      const std::string damage =
          replay_record(editor, protocol::decode_log_record(rows.get(i, 0)), report);
      if (!damage.empty()) throw StorageError("mesh " + id() + ": " + damage);
    }
  }

  void write_snapshot(std::uint64_t revision, std::string_view state) const override {
    const std::string bytes = encode_snapshot(revision, state);
    const std::string rev = std::to_string(revision);
    auto db = store_.pool().get();
    // Parts first, each its own commit: commands' commits wait for the WAL written before
    // them, so a snapshot of many megabytes written at once would hold them up that long.
    db->exec("DELETE FROM deformd.snapshot_parts WHERE mesh_id = $1 AND revision = $2",
             {P::text(id()), P::text(rev)});
    const std::size_t part_bytes = std::max<std::size_t>(1, store_.options().snapshot_part_bytes);
    const std::size_t parts = (bytes.size() + part_bytes - 1) / part_bytes;
    for (std::size_t k = 0; k < parts; ++k) {
      const std::string_view part = std::string_view(bytes).substr(k * part_bytes, part_bytes);
      db->exec(
          "INSERT INTO deformd.snapshot_parts (mesh_id, revision, part, data) "
          "VALUES ($1, $2, $3, $4)",
          {P::text(id()), P::text(rev), P::text(std::to_string(k)), P::bytes(part)});
    }
    // Then its head, which makes it count: only the owner's, and only of a revision that is
    // stored (the log was flushed first).
    PgTransaction transaction(*db);
    const PgResult lease = db->exec(
        "SELECT 1 FROM deformd.leases WHERE mesh_id = $1 AND owner = $2 AND epoch = $3 "
        "AND expires_at > now() AND ($4::bigint = 0 OR EXISTS (SELECT 1 FROM deformd.commands "
        "WHERE mesh_id = $1 AND revision = $4::bigint)) FOR SHARE",
        {P::text(id()), P::text(store_.options().instance), P::text(std::to_string(epoch_)),
         P::text(rev)});
    if (lease.rows() != 1) {
      throw StorageError("mesh " + id() + ": snapshot of revision " + rev +
                         " not written: the lease is gone or the revision is not stored");
    }
    db->exec(
        "INSERT INTO deformd.snapshots (mesh_id, revision, parts, bytes) VALUES ($1, $2, $3, $4) "
        "ON CONFLICT (mesh_id, revision) DO UPDATE SET parts = excluded.parts, bytes = "
        "excluded.bytes",
        {P::text(id()), P::text(rev), P::text(std::to_string(parts)),
         P::text(std::to_string(bytes.size()))});
    db->exec(
        "DELETE FROM deformd.snapshots WHERE mesh_id = $1 AND revision NOT IN (SELECT revision "
        "FROM deformd.snapshots WHERE mesh_id = $1 ORDER BY revision DESC LIMIT $2)",
        {P::text(id()), P::text(std::to_string(kept_snapshots))});
    // The parts of dropped snapshots, and of older ones whose head never came.
    db->exec(
        "DELETE FROM deformd.snapshot_parts p WHERE p.mesh_id = $1 AND p.revision < $2 AND NOT "
        "EXISTS (SELECT 1 FROM deformd.snapshots s WHERE s.mesh_id = p.mesh_id AND s.revision "
        "= p.revision)",
        {P::text(id()), P::text(rev)});
    transaction.commit();
  }

  std::string history() const override {
    auto db = store_.pool().get();
    const PgResult rows = db->exec(
        "SELECT record FROM deformd.commands WHERE mesh_id = $1 ORDER BY revision",
        {P::text(id())});
    std::string out;
    for (int i = 0; i < rows.rows(); ++i) {
      out += rows.get(i, 0);
      out += '\n';
    }
    return out;
  }

  void remove() const override { store_.remove_mesh(id()); }

  void announce(const std::string& state) override {
    try {
      store_.set_state(id(), epoch_, state);
    } catch (const std::exception& e) {
      std::fprintf(stderr, "deformd: error: mesh %s: state not recorded: %s\n", id().c_str(),
                   e.what());
    }
  }

  void release() override {
    try {
      store_.release(id(), epoch_);
    } catch (const std::exception& e) {
      // It expires by itself.
      std::fprintf(stderr, "deformd: error: mesh %s: lease not given back: %s\n", id().c_str(),
                   e.what());
    }
  }

  bool owned() const override {
    if (log_ && static_cast<const PgCommandLog&>(*log_).lost()) return false;
    return store_.holds(id(), epoch_);
  }

 private:
  void start_log_after(std::uint64_t) override {
    // Records up to the snapshot's revision are stored before the snapshot is written.
    if (log_ && !log_->sync()) {
      throw StorageError("mesh " + id() + ": the command log could not be stored");
    }
  }

  /// The newest snapshot that loads, or 0 (the rest state) when none does.
  std::uint64_t load_newest_snapshot(MeshEditor& editor, RecoveryReport& report) const {
    auto db = store_.pool().get();
    const PgResult revisions = db->exec(
        "SELECT revision, parts FROM deformd.snapshots WHERE mesh_id = $1 ORDER BY revision DESC",
        {P::text(id())});
    for (int i = 0; i < revisions.rows(); ++i) {
      const auto revision = static_cast<std::uint64_t>(revisions.integer(i, 0));
      const auto parts = revisions.integer(i, 1);
      const PgResult r = db->exec(
          "SELECT data FROM deformd.snapshot_parts WHERE mesh_id = $1 AND revision = $2 "
          "ORDER BY part",
          {P::text(id()), P::text(std::to_string(revision))}, true);
      std::string why = "parts missing";
      if (r.rows() == parts) {
        std::string bytes;
        for (int k = 0; k < r.rows(); ++k) bytes += r.get(k, 0);
        try {
          if (const auto state = decode_snapshot(bytes, revision, &why)) {
            editor.load_state(*state);
            if (editor.revision() == revision) return revision;
            why = "its state is at revision " + std::to_string(editor.revision());
          }
        } catch (const std::exception& e) {
          why = e.what();
        }
      }
      report.notes.push_back("snapshot " + std::to_string(revision) + " not used: " + why);
    }
    return 0;
  }

  void set_aside_from(PgConnection& db, std::uint64_t revision, const std::string& why) {
    db.exec(
        "WITH moved AS (DELETE FROM deformd.commands WHERE mesh_id = $1 AND revision >= $2 "
        "RETURNING *) INSERT INTO deformd.commands_aside (mesh_id, revision, record, written_by, "
        "epoch, written_at, why) SELECT mesh_id, revision, record, written_by, epoch, written_at, "
        "$3 FROM moved",
        {P::text(id()), P::text(std::to_string(revision)), P::text(why)});
  }

  PgStore& store_;
  const std::uint64_t epoch_;
};

}  // namespace

PgStore::PgStore(SharedStoreOptions options) : options_(std::move(options)), pool_(options_.url) {
  owner_connection();
  create_schema();
}

PgStore::~PgStore() {
  {
    std::lock_guard lock(mutex_);
    stopping_ = true;
  }
  wake_.notify_all();
  if (renewals_.joinable()) renewals_.join();
  std::map<std::string, std::uint64_t> held;
  {
    std::lock_guard lock(mutex_);
    held.swap(held_);
  }
  for (const auto& [id, epoch] : held) {
    try {
      release(id, epoch);
    } catch (...) {
      // The leases expire by themselves, and end with this instance's session.
    }
  }
}

PgConnection& PgStore::owner_connection() {
  if (owner_ && !owner_->broken()) return *owner_;
  auto connection = std::make_unique<PgConnection>(options_.url);
  const PgResult r = connection->exec(
      "SELECT pid, backend_start::text FROM pg_stat_activity WHERE pid = pg_backend_pid()");
  if (r.rows() != 1) throw PgError("PostgreSQL: this session is not in pg_stat_activity", "");
  std::lock_guard lock(mutex_);
  owner_pid_ = r.text(0, 0);
  owner_started_ = r.text(0, 1);
  owner_ = std::move(connection);
  return *owner_;
}

void PgStore::create_schema() {
  auto db = pool_.get();
  // Instances starting together: one creates the tables, the others wait for it.
  PgTransaction transaction(*db);
  db->exec("SELECT pg_advisory_xact_lock(7301911)");
  db->exec_script(schema_sql);
  transaction.commit();
}

std::vector<StoredListing> PgStore::list() {
  auto db = pool_.get();
  const PgResult r = db->exec(std::string(
      "SELECT m.id, m.meta, COALESCE((SELECT max(revision) FROM deformd.commands c "
      "WHERE c.mesh_id = m.id), 0), CASE WHEN ") + lease_live_sql +
      " THEN l.owner ELSE '' END, CASE WHEN " + lease_live_sql +
      " THEN l.state ELSE 'stored' END FROM deformd.meshes m LEFT JOIN deformd.leases l ON "
      "l.mesh_id = m.id ORDER BY m.id");
  std::vector<StoredListing> out;
  for (int i = 0; i < r.rows(); ++i) {
    StoredListing listing;
    try {
      listing.meta = parse_stored_mesh(r.get(i, 1), r.text(i, 0));
    } catch (const std::exception& e) {
      throw StorageError("mesh " + r.text(i, 0) + ": stored meta: " + e.what());
    }
    listing.revision = static_cast<std::uint64_t>(r.integer(i, 2));
    listing.owner = r.text(i, 3);
    listing.state = r.text(i, 4);
    out.push_back(std::move(listing));
  }
  return out;
}

std::optional<StoredMesh> PgStore::find(const std::string& id) {
  auto db = pool_.get();
  const PgResult r = db->exec("SELECT meta FROM deformd.meshes WHERE id = $1", {P::text(id)});
  if (r.rows() == 0) return std::nullopt;
  try {
    return parse_stored_mesh(r.get(0, 0), id);
  } catch (const std::exception& e) {
    throw StorageError("mesh " + id + ": stored meta: " + e.what());
  }
}

bool PgStore::create_mesh(const StoredMesh& meta, std::string_view file, StoredMesh* existing) {
  auto db = pool_.get();
  const PgResult r = db->exec(
      "INSERT INTO deformd.meshes (id, meta, file) VALUES ($1, $2, $3) "
      "ON CONFLICT (id) DO NOTHING RETURNING id",
      {P::text(meta.id), P::text(stored_mesh_json(meta)),
       meta.source == "demo" ? P::null() : P::bytes(file)});
  if (r.rows() == 1) return true;
  if (existing) {
    if (auto stored = find(meta.id)) *existing = *stored;
  }
  return false;
}

void PgStore::remove_mesh(const std::string& id) {
  auto db = pool_.get();
  db->exec("DELETE FROM deformd.meshes WHERE id = $1", {P::text(id)});
  std::lock_guard lock(mutex_);
  held_.erase(id);
}

Claim PgStore::acquire(const std::string& id) {
  std::string pid, started;
  {
    std::lock_guard lock(mutex_);
    pid = owner_pid_;
    started = owner_started_;
  }
  const std::string& me = options_.instance;
  const std::string ttl = seconds_text(options_.lease_seconds);
  auto db = pool_.get();
  PgTransaction transaction(*db);
  const PgResult current = db->exec(
      std::string("SELECT l.owner, l.epoch, ") + lease_live_sql +
          " FROM deformd.leases l WHERE l.mesh_id = $1 FOR UPDATE",
      {P::text(id)});
  Claim claim;
  if (current.rows() == 1 && current.get(0, 0) != me && current.get(0, 2) == "t") {
    db->exec("UPDATE deformd.leases SET wanted_by = $2 WHERE mesh_id = $1",
             {P::text(id), P::text(me)});
    transaction.commit();
    claim.holder = current.text(0, 0);
    return claim;
  }
  const PgResult taken = db->exec(
      "INSERT INTO deformd.leases AS l (mesh_id, owner, epoch, expires_at, owner_pid, "
      "owner_started, state) VALUES ($1, $2, 1, now() + make_interval(secs => $3::float8), "
      "$4::integer, $5::timestamptz, 'loading') ON CONFLICT (mesh_id) DO UPDATE SET owner = "
      "excluded.owner, epoch = l.epoch + 1, expires_at = excluded.expires_at, owner_pid = "
      "excluded.owner_pid, owner_started = excluded.owner_started, state = 'loading', "
      "wanted_by = NULL RETURNING epoch",
      {P::text(id), P::text(me), P::text(ttl), P::text(pid), P::text(started)});
  transaction.commit();
  claim.taken = true;
  claim.epoch = static_cast<std::uint64_t>(taken.integer(0, 0));
  std::lock_guard lock(mutex_);
  held_[id] = claim.epoch;
  return claim;
}

void PgStore::release(const std::string& id, std::uint64_t epoch) {
  {
    std::lock_guard lock(mutex_);
    const auto it = held_.find(id);
    if (it != held_.end() && it->second == epoch) held_.erase(it);
  }
  auto db = pool_.get();
  // Expired at once, not deleted: the next owner's epoch follows this one.
  db->exec(
      "UPDATE deformd.leases SET expires_at = now() - interval '1 second', wanted_by = NULL "
      "WHERE mesh_id = $1 AND owner = $2 AND epoch = $3",
      {P::text(id), P::text(options_.instance), P::text(std::to_string(epoch))});
}

void PgStore::set_state(const std::string& id, std::uint64_t epoch, const std::string& state) {
  auto db = pool_.get();
  db->exec("UPDATE deformd.leases SET state = $4 WHERE mesh_id = $1 AND owner = $2 AND epoch = $3",
           {P::text(id), P::text(options_.instance), P::text(std::to_string(epoch)),
            P::text(state)});
}

bool PgStore::holds(const std::string& id, std::uint64_t epoch) const {
  std::lock_guard lock(mutex_);
  const auto it = held_.find(id);
  return it != held_.end() && it->second == epoch;
}

void PgStore::start_renewals(LostLease lost) {
  renewals_ = std::thread([this, lost = std::move(lost)] { run_renewals(lost); });
}

void PgStore::run_renewals(LostLease lost) {
  const auto period = std::chrono::duration<double>(
      std::clamp(options_.lease_seconds / 4, 0.05, 1.0));
  std::unique_lock lock(mutex_);
  while (!stopping_) {
    wake_.wait_for(lock, period, [this] { return stopping_; });
    if (stopping_) break;
    lock.unlock();
    try {
      renew(lost);
    } catch (const std::exception& e) {
      // The database is unreachable: the leases run out unless a later renewal gets through.
      static std::atomic<int> reported{0};
      if (reported.fetch_add(1) < 3) {
        std::fprintf(stderr, "deformd: error: lease renewal: %s\n", e.what());
      }
    }
    lock.lock();
  }
}

void PgStore::renew(const LostLease& lost) {
  std::map<std::string, std::uint64_t> held;
  std::string pid, started;
  PgConnection& db = owner_connection();
  {
    std::lock_guard lock(mutex_);
    held = held_;
    pid = owner_pid_;
    started = owner_started_;
  }
  if (held.empty()) return;
  const PgResult r = db.exec(
      "UPDATE deformd.leases SET expires_at = now() + make_interval(secs => $2::float8), "
      "owner_pid = $3::integer, owner_started = $4::timestamptz WHERE owner = $1 AND "
      "expires_at > now() RETURNING mesh_id, epoch, wanted_by IS NOT NULL",
      {P::text(options_.instance), P::text(seconds_text(options_.lease_seconds)), P::text(pid),
       P::text(started)});
  std::map<std::string, std::pair<std::uint64_t, bool>> renewed;
  for (int i = 0; i < r.rows(); ++i) {
    renewed[r.text(i, 0)] = {static_cast<std::uint64_t>(r.integer(i, 1)), r.get(i, 2) == "t"};
  }
  for (const auto& [id, epoch] : held) {
    const auto it = renewed.find(id);
    const bool kept = it != renewed.end() && it->second.first == epoch;
    if (kept && !it->second.second) continue;
    {
      std::lock_guard lock(mutex_);
      const auto h = held_.find(id);
      if (h == held_.end() || h->second != epoch) continue;  // released meanwhile
      if (!kept) held_.erase(h);
    }
    lost(id, epoch, kept);
  }
}

std::shared_ptr<MeshStore> PgStore::open(StoredMesh meta, SnapshotPolicy policy,
                                         std::uint64_t epoch) {
  return std::make_shared<PgMeshStore>(*this, std::move(meta), policy, epoch);
}

}  // namespace deformd::server
