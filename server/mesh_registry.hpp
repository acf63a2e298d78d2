#pragma once
// The meshes a server holds: each with its editor, its place on the compute pool (a strand, so
// that its commands apply one at a time in order) and the WebSocket sessions that have it open.

#include <atomic>
#include <chrono>
#include <cstddef>
#include <cstdint>
#include <functional>
#include <map>
#include <memory>
#include <mutex>
#include <optional>
#include <string>
#include <vector>

#include <boost/asio/steady_timer.hpp>
#include <boost/asio/strand.hpp>
#include <boost/asio/thread_pool.hpp>
#include <nlohmann/json.hpp>

#include "core/editor.hpp"
#include "core/id_set.hpp"
#include "core/mesh_io.hpp"
#include "protocol/command_json.hpp"
#include "protocol/error.hpp"
#include "protocol/server_messages.hpp"
#include "server/mesh_store.hpp"
#include "server/run_command.hpp"

namespace deformd::server {

struct ServerContext;
class WsSession;
class MeshEntry;

using SharedText = std::shared_ptr<const std::string>;

/// `value` serialised once, to be shared by every session it goes to (compact; text that is not
/// UTF-8 is replaced, so it never throws on message content).
SharedText shared_json(const nlohmann::json& value);

/// One message to a WebSocket client, shared by every client it goes to.
struct Outgoing {
  SharedText data;
  bool binary = false;
  bool droppable = false;  ///< an update or position frame: may be replaced by a full state
  std::chrono::steady_clock::time_point queued_at{};  ///< set by the session that queues it
  bool presence = false;  ///< a presence push: a newer one replaces it while it waits
  /// Set by the session: a POSITIONS or DELTA frame of its open mesh, bringing it to `revision`.
  bool positions_frame = false;
  std::uint64_t revision = 0;
};

/// What a mesh hands a session. `mesh` is the mesh it is about (null: about no mesh).
struct Delivery {
  enum class Kind {
    plain,       ///< replies and notices: always sent
    opened,      ///< metadata + triangles + positions: the session now has positions
    change,      ///< a command's result: DELTA (base_revision = revision - 1) or POSITIONS
    full_state,  ///< STATE + POSITIONS answering the session's request
    deleted,     ///< the mesh is gone: the session closes it
    presence,    ///< a presence push: sent if about the open mesh, replacing one still queued
  };
  Kind kind = Kind::plain;
  std::shared_ptr<MeshEntry> mesh;
  std::vector<Outgoing> items;
  std::uint64_t revision = 0;
  std::uint64_t base_revision = 0;
  bool completes_request = false;  ///< answers the session's outstanding open request
  /// The first `answers` items are replies to that many of the session's commands, in the
  /// order it sent them (kinds plain and change).
  std::size_t answers = 0;
  /// kind change: its frame is COMPACT (approximate positions of `revision` relative to the
  /// exact ones of base_revision, which the session keeps: PROTOCOL.md 1.2).
  bool compact = false;
};

enum class MeshState { precomputing, ready, failed };

/// A gesture streamed as COMPACT frames settles (its exact positions are sent) once no step of
/// it came for this long (PROTOCOL.md 1.2).
inline constexpr std::chrono::milliseconds compact_settle_time{150};

/// Where a precompute is: queued in the lane, or running one of its stages.
struct PrecomputeProgress {
  std::string stage = "queued";  ///< "queued", "read", "load", or a PrecomputeStage's name
  double fraction = 0;           ///< of the stage, 0..1
  double overall = 0;            ///< of the whole precompute, 0..1 (the SUMMARY's progress)
};

/// Replies of an HTTP command batch, one per command, in order.
using BatchDone = std::function<void(std::vector<nlohmann::json>)>;

/// The error of a command that could not be stored (HTTP 503): nothing was applied.
inline constexpr std::string_view storage_failed = "storage_failed";
/// The error of a command on a mesh another instance serves now (shared store; HTTP 503): nothing
/// was applied; a retry through the proxy reaches the new owner.
inline constexpr std::string_view mesh_moved = "mesh_moved";

class MeshEntry : public std::enable_shared_from_this<MeshEntry> {
 public:
  /// source: "demo", "file" or "upload"; fingerprint identifies an upload's body and options
  /// (0 for others).
  /// store: the mesh's files in the data directory (null: memory only, --ephemeral).
  MeshEntry(ServerContext& context, std::string id, std::string source, std::uint64_t fingerprint,
            std::size_t vertices, std::size_t faces, std::shared_ptr<MeshStore> store = nullptr);
  /// Gives back what the mesh still holds of the memory budget.
  ~MeshEntry();
  MeshEntry(const MeshEntry&) = delete;
  MeshEntry& operator=(const MeshEntry&) = delete;

  /// Reserves from the server's memory budget what precomputing this mesh (its vertex and face
  /// counts) with `options` needs (estimate_precompute: the larger of its peak and of the
  /// finished model), before anything is allocated. Error too_large (nothing reserved) when it
  /// does not fit. Call once, before start_precompute.
  std::optional<protocol::Error> reserve_memory(const ModelOptions& options);

  const std::string& id() const { return id_; }
  std::uint64_t fingerprint() const { return fingerprint_; }
  MeshState state() const;
  /// SUMMARY of PROTOCOL.md 3 (thread-safe).
  nlohmann::json summary() const;
  /// What a ready mesh holds, by part, for /metrics (thread-safe): its editor's arrays (as
  /// when the history was last charged to the budget, after every batch) and the frames kept
  /// for new clients and, during a COMPACT epoch, its base positions.
  struct Memory {
    std::size_t vertices = 0;
    EditorMemory editor;
    std::size_t triangles_frame = 0;  ///< the encoded triangles frame every open sends
    std::size_t positions_frame = 0;  ///< reserved for a full positions frame (12 V)
    std::size_t compact_base = 0;     ///< a COMPACT epoch's base positions (12 V), while it lasts
    std::size_t total() const {
      return editor.total() + triangles_frame + positions_frame + compact_base;
    }
  };
  /// Empty unless the mesh is ready.
  std::optional<Memory> memory() const;

  /// Queues precompute_model on the precompute lane (ServerContext::lane), then tells the
  /// sessions that have it open. With a store: writes the weights cache and the first snapshot
  /// before the mesh is ready. Progress is kept for summary() and broadcast_progress().
  void start_precompute(Mesh mesh, const ModelOptions& options, double load_ms);
  /// A stored mesh on a restart (on the precompute lane): the weights cache (or a precompute of the
  /// stored mesh when it is missing or invalid), then the newest snapshot and the log after it.
  /// `parsed`: the stored file's mesh as already read (an upload just stored), which that
  /// precompute takes instead of reading the file from the store again.
  void start_recovery(const ModelOptions& options, std::shared_ptr<Mesh> parsed = nullptr);

  /// Queues commands (they apply in order, on the compute pool, coalesced: PROTOCOL.md 1.2).
  /// origin: the WebSocket session that sent them (its replies go to it, Delivery::answers), or
  /// null for HTTP (the replies, one per command, go to `done`). Returns an error (nothing
  /// queued) when the mesh is not ready, deleted, or its queue is full (busy: more than
  /// --max-pending-commands queued with these; a batch always fits an empty queue).
  std::optional<protocol::Error> submit(std::vector<protocol::ParsedCommand> commands,
                                        std::shared_ptr<WsSession> origin, BatchDone done,
                                        std::chrono::steady_clock::time_point received);

  /// Subscribes `session` and sends it the open reply, then (when ready) the mesh's state.
  void open(std::shared_ptr<WsSession> session, nlohmann::json request_id);
  /// Unsubscribes `session` (any thread; safe from its destructor), then tells the others.
  void unsubscribe(const WsSession* session);
  /// Sends every session with the mesh open that asked for presence (WsSession::wants_presence)
  /// the list of the sessions that have it open (PROTOCOL.md 1.3), once the strand runs: calls
  /// made before that are sent as one. Any thread.
  void broadcast_presence();
  /// Sends `session` STATE + POSITIONS of the current revision (for a session that coalesced).
  void request_full_state(std::shared_ptr<WsSession> session);
  /// Sends the sessions that have the mesh open a mesh_state with its progress (while it
  /// precomputes; the server's ticker calls it).
  void broadcast_progress();
  /// GET /api/meshes/{id}: the summary plus metadata when ready; `done` runs on the pool.
  void details(std::function<void(nlohmann::json)> done);
  /// The deformed mesh (positions, triangles, vertex normals) as a file made by `write` on the
  /// mesh's strand, and the revision it shows; `done` runs on the pool. `revision`: the mesh
  /// as it was at that revision (MeshEditor::positions_at: one still in its undo history, the
  /// current one included), else the current one. Errors: not_ready; for a revision not in
  /// the history, nothing_to_redo when it is above the current one, else nothing_to_undo.
  struct Export {
    std::string bytes;
    std::uint64_t revision = 0;
  };
  void export_mesh(std::optional<std::uint64_t> revision,
                   std::function<std::string(const Mesh&)> write,
                   std::function<void(protocol::Result<Export>)> done);
  /// Control point `point`'s column of the weights W, encoded as protocol/weight_column.hpp
  /// has it, made on the mesh's strand; `done` runs on the pool. W never changes once the mesh
  /// is ready, so unlike an export the answer is not held back until earlier commands are
  /// durable. Errors: not_ready; unknown_control_point for a point >= the mesh's count.
  void weights(std::uint32_t point, std::function<void(protocol::Result<std::string>)> done);
  /// The region `twist` would twist now (MeshEditor::twist_preview on the current positions,
  /// kept so that the next twist at this revision with the same axis and region options does
  /// not find it again), encoded by protocol::encode_twist_region, and the editor's revision
  /// it was found at; made on the mesh's strand (watched by the watchdog), sent once what was
  /// applied before is durable; `done` runs on the pool. Errors: not_ready; the twist's own
  /// (bad_argument for an axis or options the twist would refuse, too_large).
  void twist_region(TwistCommand twist, std::function<void(protocol::Result<Export>)> done);
  /// The undo and redo history's entries (protocol::history_entries_json: who made each, what
  /// and at which revision), read on the mesh's strand; `done` runs there. Error not_ready.
  void entries(std::function<void(protocol::Result<nlohmann::json>)> done);
  /// The command log as JSON lines (only what is durable); `done` runs on the pool. Error
  /// not_found for a mesh without a store.
  void history(std::function<void(protocol::Result<std::string>)> done);
  /// Marks the mesh deleted: refuses new work, stops its precompute (if any, within a second),
  /// tells its sessions and removes its files; then done (if given) with nullopt or the
  /// storage error.
  void mark_deleted(std::function<void(std::optional<protocol::Error>)> done = {});
  /// This instance stops serving the mesh, which stays stored (a shared store's lease was lost,
  /// or another instance asked for it): refuses new work with mesh_moved, stops a precompute,
  /// closes the WebSocket connections that have it open (1012, "mesh moved": they reconnect),
  /// then gives the lease back once what was applied is stored. The caller has removed it from
  /// the registry.
  void evict(const std::string& why);
  /// Commands this entry applied and answered ok (for /metrics; any thread).
  std::uint64_t commands_ok() const { return commands_ok_.load(); }
  /// True while the store still lets this instance serve the mesh.
  bool owned() const { return !store_ || store_->owned(); }

 private:
  /// Replies of one HTTP batch, filled in as its commands are answered.
  struct HttpBatch {
    std::vector<nlohmann::json> replies;
    BatchDone done;
  };
  /// A command waiting in the mesh's inbox.
  struct Queued {
    protocol::ParsedCommand parsed;
    std::shared_ptr<WsSession> origin;  ///< null: HTTP
    std::shared_ptr<HttpBatch> batch;   ///< HTTP: where its reply goes (at `slot`)
    std::size_t slot = 0;
    std::chrono::steady_clock::time_point received;
  };
  /// What one drain() has applied so far (strand).
  struct BatchApplied {
    std::uint64_t generation = 0;  ///< the log generation of the last command appended
    bool appended = false;         ///< a command was appended to the log
    bool storage_broke = false;    ///< an append failed: the batch is undone and refused
    std::vector<std::uint32_t> changed_points;         ///< the points whose poses changed
    nlohmann::json applied = nlohmann::json::array();  ///< the commands applied, for the update
    std::string last_by;  ///< the session id (or "http") of the last command applied
    /// history_entry_json of the entries its undo (redo) commands moved, in order.
    nlohmann::json undone = nlohmann::json::array(), redone = nlohmann::json::array();
    /// The gesture every command applied belongs to; nullopt when one has none, another one,
    /// or is an undo, redo or reset (such a batch is never streamed as COMPACT).
    std::optional<std::string> gesture;
  };
  /// A gesture streamed as COMPACT frames (PROTOCOL.md 1.2, strand only). Its members hold the
  /// exact positions of base_revision; each of its batches sends them the offsets from there,
  /// and its end (another command, or --compact settle time without one) every change exactly.
  struct CompactEpoch {
    std::string gesture;
    std::uint64_t base_revision = 0;
    std::vector<float> base;  ///< the positions at base_revision (charged to meshes)
    /// The vertices changed since base_revision lie in [first, last] (empty: first > last).
    std::uint32_t first = UINT32_MAX, last = 0;
    std::vector<std::string> members;  ///< session ids
    std::uint64_t revision = 0;        ///< of its newest COMPACT frame
  };
  /// Per subscriber, what one batch sends it: its replies, the update, the frame.
  using Deliveries = std::vector<std::pair<std::shared_ptr<WsSession>, Delivery>>;
  /// Applies everything in the inbox as one batch (strand): superseded commands coalesced
  /// (core/coalesce.hpp), each command answered, one update and frame for the batch. Its stages
  /// are the functions below, in order.
  void drain();
  /// The inbox, emptied under the lock; `deleted` tells whether the mesh was deleted.
  std::vector<Queued> take_inbox(bool& deleted);
  /// Answers every command of `items` with `error`, once what was applied before is durable.
  void refuse_batch(std::vector<Queued> items, const protocol::Error& error);
  /// Runs `item`'s command (watched by the watchdog), charges the history, appends it to the
  /// log and records what it changed in changed_ and `batch`. Never throws.
  CommandOutcome apply_queued(const Queued& item, BatchApplied& batch);
  /// Applies `items` in order, each run of superseded commands as its last one (one by one if
  /// that fails); replies[i] answers items[i]. Stops at a storage failure.
  void apply_batch(const std::vector<Queued>& items, std::vector<nlohmann::json>& replies,
                   BatchApplied& batch);
  /// When the batch moved the mesh past `before`: one frame (delta or full) and one update, and
  /// for each subscriber its replies, the update (if others' commands applied) and the frame.
  Deliveries batch_deliveries(const std::vector<Queued>& items,
                              const std::vector<nlohmann::json>& replies, std::uint64_t before,
                              BatchApplied& batch);
  /// The frame an epoch's members get for this batch (revision, the epoch's base): COMPACT
  /// while the gesture goes on, else (it ends here) the exact DELTA or POSITIONS of everything
  /// since the base, ending the epoch. Null when there is no epoch. Then starts an epoch when
  /// this batch is one of a gesture that moved --compact-from-vertices, at least half of the ids
  /// between its lowest and highest (a twist's region, not a drag's scattered vertices), and a
  /// subscriber asked.
  struct EpochFrame {
    SharedText frame;
    bool compact = false;
    std::uint64_t base_revision = 0;
    std::vector<std::string> members;
  };
  EpochFrame epoch_frame(const std::vector<std::shared_ptr<WsSession>>& subs,
                         const BatchApplied& batch);
  /// The exact frame of everything the epoch's gesture changed, for its members: a DELTA from
  /// its base of the vertices that differ from it (bitwise), or POSITIONS when that is smaller.
  SharedText exact_since_base(const CompactEpoch& epoch) const;
  /// Ends the epoch (its base given back to the budget).
  void end_epoch();
  /// Sends the epoch's members the exact frame of everything since its base, once no batch
  /// came for the settle time (PROTOCOL.md 1.2), and ends it (strand).
  void settle_epoch_later();
  /// What to run once the batch is durable: the deliveries, the other replies (answer_only),
  /// the revision and the command metrics.
  std::function<void()> batch_publisher(const std::vector<Queued>& items,
                                        const std::vector<nlohmann::json>& replies, Deliveries out);
  /// Group-commits the log up to `generation`, then publishes; if the commit fails, every
  /// command that applied is refused with storage_failed and the editor restored.
  void commit_batch(std::vector<Queued> items, std::vector<nlohmann::json> replies,
                    std::uint64_t generation, std::function<void()> publish);
  /// Sends the replies `replies[i]` of `items[i]` (no frames): to their sessions and batches.
  void answer_only(std::vector<Queued>& items, std::vector<nlohmann::json>& replies);
  /// The lane job of a precompute: the model (or failure) handed to the strand.
  void run_precompute(Mesh mesh, ModelOptions options, double load_ms);
  /// The lane job of a restart: the weights cache (or a precompute without it), the log
  /// replayed; the editor (or failure) handed to the strand.
  void run_recovery(const ModelOptions& options, std::shared_ptr<Mesh> parsed);
  /// precompute_model in the lane (an arena of --precompute-threads, progress reported, stopped
  /// by a deletion or the server stopping: throws PrecomputeCancelled), weights cache written.
  DeformationModel precompute_in_lane(Mesh mesh, const ModelOptions& options);
  /// A lane job failed in `stage` ("precompute", "load"): the mesh becomes failed (or, when
  /// stopped, is left to its deletion), then lane_done (strand).
  void lane_failed(const std::exception& e, const char* stage);
  /// A lane job made `editor`: become_ready unless deleted meanwhile, then lane_done (strand).
  void lane_succeeded(std::unique_ptr<MeshEditor> editor, double load_ms, std::string how);
  /// Progress callback of a precompute: records it; false when the mesh was deleted or the
  /// server stops.
  bool on_progress(const std::string& stage, double fraction, double overall);
  /// A lane job for this mesh starts: false (do nothing) when the mesh was deleted or the
  /// server stops; else it is running until lane_done().
  bool begin_lane_job(bool stopping);
  /// The lane's job for this mesh ended (strand): a deletion waiting for it goes on.
  void lane_done();
  /// Removes the files and memory of a deleted mesh (strand), then done.
  void finish_delete(std::function<void(std::optional<protocol::Error>)> done);
  /// Runs `send` after every command applied so far is durable (at once without a store), so
  /// that nothing leaves the mesh ahead of an acknowledgement, nor shows an unstored state.
  void send_ordered(std::function<void()> send);
  /// A read of a ready mesh (export, twist region, entries, weights): not_ready at once when it
  /// is not ready, else `work(editor)` on the strand (watched by the watchdog as `what`; not_ready
  /// if the editor is gone by then; an exception becomes internal, logged), its result to `done`,
  /// after what was applied before is durable when `ordered`.
  template <class T>
  void read_on_strand(const char* what, bool ordered,
                      std::function<protocol::Result<T>(MeshEditor&)> work,
                      std::function<void(protocol::Result<T>)> done);
  /// The editor is ready: poses, frames, memory, log line, sessions told.
  void become_ready(std::unique_ptr<MeshEditor> editor, double load_ms, const std::string& how);
  /// The read, precompute or recovery (`stage`: "read", "precompute", "load") failed (strand):
  /// the mesh is failed (too_large when `over`, storage_failed when `storage`, else bad_mesh),
  /// its sessions told.
  void become_failed(const std::string& what, bool over, bool storage, const char* stage);
  /// After a storage failure (strand): the editor back to the durable state (sessions resent
  /// it), then the log cut back to it. Returns false while storage still fails.
  bool restore_durable();
  /// Folds the log into a snapshot when due (strand).
  void maybe_snapshot();
  /// Writes the snapshot begun at `revision` on the background thread, then tells the store
  /// how long it took (SnapshotPolicy::write_share).
  void write_snapshot_later(std::uint64_t revision, std::string state);
  std::vector<std::shared_ptr<WsSession>> subscribers() const;
  /// Charges what commands make the editor hold to the budget: its history (MemoryUse::history)
  /// and its twist state (MemoryUse::meshes: a gesture's source positions and region, the kept
  /// region; EditorMemory::twist). Over the budget, drops the oldest history entries.
  void charge_edit_memory();
  /// Gives back the mesh's reservation and edit charges (the editor is gone).
  void release_memory();
  void send_opened(const std::shared_ptr<WsSession>& session, Delivery reply_first);
  nlohmann::json metadata_json() const;
  nlohmann::json state_json() const;
  /// What summary() and state_json() tell, read under the lock.
  protocol::MeshSummary summary_fields() const;

  ServerContext& context_;
  const std::string id_;
  const std::string source_;
  const std::uint64_t fingerprint_;
  boost::asio::strand<boost::asio::thread_pool::executor_type> strand_;

  mutable std::mutex mutex_;  // guards the fields below up to the strand-only ones
  MeshState state_ = MeshState::precomputing;
  bool deleted_ = false;
  bool moved_ = false;  ///< evicted: deleted_ is set too, but the store keeps the mesh
  std::atomic<std::uint64_t> commands_ok_{0};
  std::size_t vertices_ = 0, faces_ = 0, control_points_ = 0;
  std::uint64_t revision_ = 0;
  std::size_t pending_ = 0;  ///< commands in the inbox
  std::vector<Queued> inbox_;
  bool drain_posted_ = false;
  bool presence_posted_ = false;  ///< a broadcast_presence waits for the strand
  PrecomputeProgress progress_;
  bool in_lane_ = false;  ///< a lane job for this mesh is running
  std::function<void(std::optional<protocol::Error>)> delete_after_lane_;
  bool delete_waits_for_lane_ = false;
  std::optional<protocol::Error> failure_;
  std::optional<std::uint64_t> recovered_at_;  ///< a damaged log stopped the replay here
  Memory memory_;  ///< of a ready mesh: set when it becomes ready, the editor's on each charge
  /// The connections with the mesh open. Under mutex_ a session is never turned into a strong
  /// reference that could be its last: its destructor unsubscribes, under the same lock. So
  /// `key` (the address, never dereferenced) finds it and `session.expired()` prunes.
  struct Subscriber {
    const WsSession* key;
    std::weak_ptr<WsSession> session;
  };
  std::vector<Subscriber> sessions_;

  // The memory budget: the mesh's reservation (precompute estimate, then what the finished
  // model holds) and the charges of the history and the twist state; set before the
  // precompute, then on strand_ only.
  std::size_t reserved_bytes_ = 0;
  std::size_t history_charged_ = 0, twist_charged_ = 0;
  std::size_t max_weights_ = 0;

  const std::shared_ptr<MeshStore> store_;

  // Touched on strand_ only.
  std::unique_ptr<MeshEditor> editor_;
  bool needs_restore_ = false;  ///< the editor may hold commands that were not stored
  std::vector<PointPose> last_poses_;
  IdSet changed_;  // drain(): the vertices a batch changed (strand)
  double load_ms_ = 0;
  SharedText triangles_frame_;
  SharedText full_frame_;  ///< POSITIONS of full_frame_revision_, built on demand
  std::uint64_t full_frame_revision_ = 0;
  std::optional<CompactEpoch> epoch_;
  boost::asio::steady_timer settle_timer_;
};

/// The meshes by id (thread-safe).
class MeshRegistry {
 public:
  explicit MeshRegistry(std::size_t max_meshes) : max_meshes_(max_meshes) {}
  std::shared_ptr<MeshEntry> find(const std::string& id) const;
  std::vector<std::shared_ptr<MeshEntry>> list() const;
  /// Adds `entry`; fails with mesh_exists / too_many_meshes.
  std::optional<protocol::Error> insert(std::shared_ptr<MeshEntry> entry);
  std::shared_ptr<MeshEntry> remove(const std::string& id);
  /// Removes `id` when it is `entry`; false when it is not (gone, or another entry now).
  bool remove_if(const std::string& id, const MeshEntry* entry);
  /// An id not in use, e.g. "m-3fa91c2b0d11".
  std::string new_id() const;
  std::map<std::string, std::size_t> count_by_state() const;

 private:
  const std::size_t max_meshes_;
  mutable std::mutex mutex_;
  std::map<std::string, std::shared_ptr<MeshEntry>> meshes_;
};

}  // namespace deformd::server
