#include "server/mesh_registry.hpp"

#include <algorithm>
#include <cstdio>
#include <new>
#include <random>
#include <stdexcept>
#include <thread>
#include <utility>

#include <malloc.h>

#include <tbb/task_arena.h>
#include <boost/asio/post.hpp>

#include "core/coalesce.hpp"
#include "protocol/frames.hpp"
#include "protocol/messages.hpp"
#include "protocol/weight_column.hpp"
#include "protocol/wire_form.hpp"
#include "server/context.hpp"
#include "server/run_command.hpp"
#include "server/ws_session.hpp"

namespace deformd::server {
namespace {

using nlohmann::json;
namespace net = boost::asio;

const char* state_name(MeshState state) {
  switch (state) {
    case MeshState::precomputing:
      return "precomputing";
    case MeshState::ready:
      return "ready";
    case MeshState::failed:
      return "failed";
  }
  return "failed";
}

/// Gives the heap's free memory back to the system (glibc malloc_trim). Not under
/// AddressSanitizer, whose allocator replaces glibc's: there malloc_trim reads arenas that were
/// never set up and crashes.
void trim_heap() {
#if defined(__SANITIZE_ADDRESS__)
#elif defined(__has_feature)
#if !__has_feature(address_sanitizer)
  malloc_trim(0);
#endif
#else
  malloc_trim(0);
#endif
}

SharedText shared_bytes(std::string bytes) {
  return std::make_shared<const std::string>(std::move(bytes));
}

/// `message` (in the version 2 shape) as a session of `form` is sent it.
SharedText shared_message(const json& message, protocol::WireForm form) {
  return shared_json(protocol::wire_message(message, form));
}

/// A message for many sessions, serialised once for each form a session wants.
class SharedMessage {
 public:
  explicit SharedMessage(json message) : message_(std::move(message)) {}
  const SharedText& text(protocol::WireForm form) {
    SharedText& text = form == protocol::WireForm::v2 ? v2_ : v1_;
    if (!text) text = shared_message(message_, form);
    return text;
  }

 private:
  json message_;
  SharedText v1_, v2_;
};

Delivery plain(std::shared_ptr<MeshEntry> mesh, const json& message, protocol::WireForm form,
               bool completes) {
  Delivery d;
  d.kind = Delivery::Kind::plain;
  d.mesh = std::move(mesh);
  d.items.push_back({shared_message(message, form), false, false});
  d.completes_request = completes;
  return d;
}

EditorOptions history_options(const ServerOptions& o) {
  EditorOptions options;
  options.max_history_entries = o.max_history_entries;
  options.max_history_bytes = o.max_history_bytes;
  return options;
}

/// `reply` with `request_id` as its "id" (none when null): one outcome answering each command of
/// a coalesced group.
json reply_with_id(const json& reply, const json& request_id) {
  json r = reply;
  if (request_id.is_null()) {
    r.erase("id");
  } else {
    r["id"] = request_id;
  }
  return r;
}

double seconds_since(std::chrono::steady_clock::time_point start) {
  return std::chrono::duration<double>(std::chrono::steady_clock::now() - start).count();
}

}  // namespace

SharedText shared_json(const json& value) {
  return std::make_shared<const std::string>(
      value.dump(-1, ' ', false, json::error_handler_t::replace));
}

MeshEntry::MeshEntry(ServerContext& context, std::string id, std::string source,
                     std::uint64_t fingerprint, std::size_t vertices, std::size_t faces,
                     std::shared_ptr<MeshStore> store)
    : context_(context),
      id_(std::move(id)),
      source_(std::move(source)),
      fingerprint_(fingerprint),
      strand_(net::make_strand(context.compute.get_executor())),
      vertices_(vertices),
      faces_(faces),
      store_(std::move(store)),
      settle_timer_(strand_) {}

MeshEntry::~MeshEntry() {
  end_epoch();
  release_memory();
}

std::optional<protocol::Error> MeshEntry::reserve_memory(const ModelOptions& options) {
  const PrecomputeEstimate estimate = estimate_precompute(vertices_, faces_, options);
  const std::size_t bytes = std::max(estimate.peak_bytes, estimate.model_bytes);
  if (!context_.memory.try_reserve(MemoryUse::meshes, bytes)) {
    constexpr double mib = 1 << 20;
    char text[256];
    std::snprintf(text, sizeof text,
                  "mesh %s: precomputing %zu vertices with these options needs about %.0f MiB; "
                  "%.0f MiB of --max-memory %.0f MiB are free",
                  id_.c_str(), vertices_, static_cast<double>(bytes) / mib,
                  static_cast<double>(context_.memory.available()) / mib,
                  static_cast<double>(context_.memory.limit()) / mib);
    return protocol::make_error(protocol::error_code::too_large, text);
  }
  reserved_bytes_ = bytes;
  max_weights_ = estimate.weights;
  return std::nullopt;
}

void MeshEntry::release_memory() {
  context_.memory.release(MemoryUse::meshes, std::exchange(reserved_bytes_, 0));
  context_.memory.release(MemoryUse::history, std::exchange(history_charged_, 0));
  context_.memory.release(MemoryUse::meshes, std::exchange(twist_charged_, 0));
}

namespace {

/// Moves the charge of `use` from `charged` to `bytes`.
void recharge(MemoryBudget& budget, MemoryUse use, std::size_t& charged, std::size_t bytes) {
  if (bytes > charged) {
    budget.add(use, bytes - charged);
  } else {
    budget.release(use, charged - bytes);
  }
  charged = bytes;
}

}  // namespace

void MeshEntry::charge_edit_memory() {
  if (!editor_) return;
  auto charge = [&] {
    const EditorMemory memory = editor_->memory();
    recharge(context_.memory, MemoryUse::history, history_charged_, memory.history);
    recharge(context_.memory, MemoryUse::meshes, twist_charged_, memory.twist);
    std::lock_guard lock(mutex_);
    memory_.editor = memory;
  };
  charge();
  // Over the memory budget, or the history of all meshes over --max-history-total-bytes.
  const std::size_t used = context_.memory.used();
  if (used > context_.memory.limit()) {
    editor_->drop_oldest_history(used - context_.memory.limit());
    charge();
  }
  const std::size_t history = context_.memory.used(MemoryUse::history);
  if (history > context_.options.max_history_total_bytes) {
    editor_->drop_oldest_history(history - context_.options.max_history_total_bytes);
    charge();
  }
}

std::optional<MeshEntry::Memory> MeshEntry::memory() const {
  std::lock_guard lock(mutex_);
  if (state_ != MeshState::ready) return std::nullopt;
  return memory_;
}

MeshState MeshEntry::state() const {
  std::lock_guard lock(mutex_);
  return state_;
}

protocol::MeshSummary MeshEntry::summary_fields() const {
  std::lock_guard lock(mutex_);
  protocol::MeshSummary m;
  m.id = id_;
  m.state = state_name(state_);
  m.progress = state_ == MeshState::precomputing ? progress_.overall : 1.0;
  m.vertices = vertices_;
  m.faces = faces_;
  m.control_points = control_points_;
  m.revision = revision_;
  for (const auto& s : sessions_) m.clients += s.session.expired() ? 0 : 1;
  m.source = source_;
  m.stored = store_ != nullptr;
  if (state_ == MeshState::precomputing) {
    m.stage = progress_.stage;
    m.stage_progress = progress_.fraction;
    // A job the lane has just taken is out of the queue before its first stage is reported:
    // it is still "queued" but has no position (documented minimum 1), so none is given.
    if (progress_.stage == "queued") {
      if (const std::size_t position = context_.lane.queue_position(id_); position > 0) {
        m.queue_position = position;
      }
    }
  }
  m.recovered_at_revision = recovered_at_;
  if (failure_) m.error = *failure_;
  return m;
}

json MeshEntry::summary() const {
  return protocol::mesh_summary_json(summary_fields());
}

json MeshEntry::state_json() const {
  return protocol::mesh_state_json(summary_fields());
}

std::vector<std::shared_ptr<WsSession>> MeshEntry::subscribers() const {
  // Declared before the lock: the references are dropped after it is released.
  std::vector<std::shared_ptr<WsSession>> live;
  std::lock_guard lock(mutex_);
  for (const auto& s : sessions_) {
    if (auto strong = s.session.lock()) live.push_back(std::move(strong));
  }
  return live;
}

void MeshEntry::become_failed(const std::string& what, bool over, bool storage, const char* stage) {
  editor_.reset();
  release_memory();
  trim_heap();  // give what the failed precompute freed back to the system
  bool deleted;
  {
    std::lock_guard lock(mutex_);
    deleted = deleted_;
    state_ = MeshState::failed;
    // Over the estimate (weights) or out of memory: too_large; else the mesh is at fault.
    failure_ = protocol::make_error(over      ? std::string_view(protocol::error_code::too_large)
                                    : storage ? storage_failed
                                              : protocol::session_error_code::bad_mesh,
                                    what);
  }
  if (deleted) return;
  if (store_) store_->announce("failed");
  log_line("error: mesh " + id_ + " failed to " + stage + ": " + what);
  const json notice = state_json();
  const auto subs = subscribers();
  {
    std::lock_guard lock(mutex_);
    sessions_.clear();
  }
  for (const auto& s : subs) {
    Delivery d = plain(shared_from_this(), notice, s->wire_form(), false);
    d.kind = Delivery::Kind::deleted;  // the session no longer has it open
    s->deliver(std::move(d));
  }
}

void MeshEntry::become_ready(std::unique_ptr<MeshEditor> editor, double load_ms,
                             const std::string& how) {
  trim_heap();  // the precompute's temporary arrays, back to the system
  editor_ = std::move(editor);
  MeshEditor& e = *editor_;
  load_ms_ = load_ms;
  const ControlPoints& points = e.control_points();
  last_poses_.clear();
  for (std::uint32_t j = 0; j < points.size(); ++j) last_poses_.push_back(e.pose(j));
  const Mesh& rest = e.rest_mesh();
  triangles_frame_ = shared_bytes(protocol::encode_triangles_frame(
      id_, 0, static_cast<std::uint32_t>(rest.vertex_count()), rest.triangles));
  // From the estimate to what the model holds (and a full frame, built on demand).
  Memory memory{rest.vertex_count(), e.memory(), triangles_frame_->size(),
                12 * rest.vertex_count()};
  const std::size_t held = memory.total() - memory.editor.history - memory.editor.twist;
  recharge(context_.memory, MemoryUse::meshes, reserved_bytes_, held);
  charge_edit_memory();
  {
    std::lock_guard lock(mutex_);
    memory_ = memory;
    memory_.editor = e.memory();  // after charge_edit_memory, which may have dropped history
    state_ = MeshState::ready;
    control_points_ = points.size();
    vertices_ = rest.vertex_count();
    faces_ = rest.face_count();
    revision_ = e.revision();
  }
  const PrecomputeTimings& t = e.timings();
  char line[640];
  if (!how.empty()) {
    // Restored: the weights came from the cache (or a precompute named in `how`); the model's
    // own timings are those of the precompute that made it.
    std::snprintf(line, sizeof line,
                  "mesh %s ready%s: %zu vertices, %zu faces, %zu control points, %zu weights; "
                  "loaded in %.1f ms (its precompute took %.1f ms)",
                  id_.c_str(), how.c_str(), rest.vertex_count(), rest.face_count(), points.size(),
                  e.weight_count(), load_ms, t.total_ms());
    log_line(line);
  } else {
    std::snprintf(line, sizeof line,
                  "mesh %s ready%s: %zu vertices, %zu faces, %zu control points (%zu inner, %zu "
                  "outer), %zu weights; load %.1f ms, voronoi %.1f ms, inside %.1f ms, prune "
                  "%.1f ms, weights %.1f ms, total %.1f ms",
                  id_.c_str(), how.c_str(), rest.vertex_count(), rest.face_count(), points.size(),
                  points.count(ControlPointKind::inner), points.count(ControlPointKind::outer),
                  e.weight_count(), load_ms, t.voronoi_ms, t.inside_ms, t.prune_ms, t.weights_ms,
                  load_ms + t.total_ms());
    log_line(line);
  }
  if (store_) store_->announce("ready");
  const json notice = state_json();
  for (const auto& s : subscribers()) {
    s->deliver(plain(shared_from_this(), notice, s->wire_form(), false));
    send_opened(s, Delivery{});
  }
}

namespace {

/// Shares of the whole precompute by stage, for the overall progress (an estimate: on the
/// meshes measured the Voronoi vertices and the inside test take most of the time).
double overall_progress(const std::string& stage, double fraction) {
  struct Share {
    const char* stage;
    double start, size;
  };
  static constexpr Share shares[] = {{"read", 0.0, 0.05},     {"load", 0.0, 0.05},
                                     {"voronoi", 0.05, 0.35}, {"inside", 0.40, 0.30},
                                     {"prune", 0.70, 0.05},   {"weights", 0.75, 0.25}};
  for (const Share& s : shares) {
    if (stage == s.stage) return s.start + s.size * std::clamp(fraction, 0.0, 1.0);
  }
  return 0;
}

}  // namespace

bool MeshEntry::on_progress(const std::string& stage, double fraction, double overall) {
  std::lock_guard lock(mutex_);
  progress_.stage = stage;
  progress_.fraction = fraction;
  progress_.overall = std::max(progress_.overall, overall);
  return !deleted_ && !context_.stopping;
}

void MeshEntry::broadcast_progress() {
  if (state() != MeshState::precomputing) return;
  const auto subs = subscribers();
  if (subs.empty()) return;
  SharedMessage message(state_json());
  for (const auto& s : subs) {
    Delivery d;
    d.mesh = shared_from_this();
    d.items.push_back({message.text(s->wire_form()), false, false});
    s->deliver(std::move(d));
  }
}

void MeshEntry::lane_done() {
  std::function<void(std::optional<protocol::Error>)> done;
  bool waits;
  {
    std::lock_guard lock(mutex_);
    in_lane_ = false;
    waits = std::exchange(delete_waits_for_lane_, false);
    done = std::move(delete_after_lane_);
  }
  if (waits) finish_delete(std::move(done));
}

DeformationModel MeshEntry::precompute_in_lane(Mesh mesh, const ModelOptions& options) {
  PrecomputeControl control;
  control.progress = [this](PrecomputeStage stage, double fraction) {
    const std::string name = stage_name(stage);
    return on_progress(name, fraction, overall_progress(name, fraction));
  };
  on_progress("voronoi", 0, overall_progress("voronoi", 0));
  tbb::task_arena arena(static_cast<int>(context_.options.precompute_threads));
  DeformationModel model = arena.execute(
      [&] { return precompute_model(std::move(mesh), options, max_weights_, control); });
  if (store_) {
    // A cache only: a restart without it precomputes again.
    try {
      store_->save_model_cache(model);
    } catch (const StorageError& e) {
      log_line(std::string("warning: mesh ") + id_ + ": weights cache not written: " + e.what());
    }
  }
  return model;
}

void MeshEntry::lane_failed(const std::exception& e, const char* stage) {
  if (dynamic_cast<const PrecomputeCancelled*>(&e) != nullptr) {
    log_line("mesh " + id_ + ": precompute stopped (" +
             (context_.stopping ? std::string("the server stops") : "deleted") + ")");
    net::post(strand_, [self = shared_from_this()] { self->lane_done(); });
    return;
  }
  const std::string what = e.what();
  const bool over = dynamic_cast<const std::length_error*>(&e) != nullptr ||
                    dynamic_cast<const std::bad_alloc*>(&e) != nullptr;
  const bool storage = dynamic_cast<const StorageError*>(&e) != nullptr;
  net::post(strand_, [self = shared_from_this(), what, over, storage, stage] {
    self->become_failed(what, over, storage, stage);
    self->lane_done();
  });
}

void MeshEntry::lane_succeeded(std::unique_ptr<MeshEditor> editor, double load_ms,
                               std::string how) {
  net::post(strand_,
            [self = shared_from_this(), editor = std::shared_ptr<MeshEditor>(std::move(editor)),
             load_ms, how = std::move(how)]() mutable {
              bool deleted;
              {
                std::lock_guard lock(self->mutex_);
                deleted = self->deleted_;
              }
              if (!deleted) {
                self->become_ready(std::unique_ptr<MeshEditor>(new MeshEditor(std::move(*editor))),
                                   load_ms, how);
              }
              self->lane_done();
            });
}

void MeshEntry::run_precompute(Mesh mesh, ModelOptions options, double load_ms) {
  std::unique_ptr<MeshEditor> editor;
  try {
    editor = std::make_unique<MeshEditor>(precompute_in_lane(std::move(mesh), options),
                                          history_options(context_.options));
    if (store_) {
      // The state to go back to after a storage failure, and a restart's starting point.
      store_->open_new_log();
      store_->write_snapshot(0, editor->save_state());
    }
  } catch (const std::exception& e) {
    return lane_failed(e, "precompute");
  }
  lane_succeeded(std::move(editor), load_ms, "");
}

bool MeshEntry::begin_lane_job(bool stopping) {
  std::lock_guard lock(mutex_);
  if (stopping || deleted_ || context_.stopping) return false;
  in_lane_ = true;
  return true;
}

void MeshEntry::start_precompute(Mesh mesh, const ModelOptions& options, double load_ms) {
  context_.lane.post(id_, [self = shared_from_this(), mesh = std::move(mesh), options,
                           load_ms](bool stopping) mutable {
    if (!self->begin_lane_job(stopping)) return;  // deleted while queued: nothing to do
    self->run_precompute(std::move(mesh), options, load_ms);
  });
}

void MeshEntry::start_recovery(const ModelOptions& options, std::shared_ptr<Mesh> parsed) {
  context_.lane.post(id_, [self = shared_from_this(), options, parsed](bool stopping) {
    if (!self->begin_lane_job(stopping)) return;
    self->run_recovery(options, parsed);
  });
}

void MeshEntry::run_recovery(const ModelOptions& options, std::shared_ptr<Mesh> parsed) {
  on_progress("load", 0, 0);
  const auto start = std::chrono::steady_clock::now();
  MeshStore& store = *store_;
  std::unique_ptr<MeshEditor> editor;
  std::string how;
  try {
    std::string why;
    std::optional<DeformationModel> model = store.load_model_cache(&why);
    if (!model) {
      log_line("mesh " + id_ + ": " + why + "; precomputing");
      MeshLimits limits;
      limits.max_vertices = context_.options.max_vertices;
      limits.max_coordinate = max_model_coordinate;
      if (parsed) {
        model = precompute_in_lane(std::move(*parsed), options);
        parsed.reset();
        how = ", precomputed from the upload";
      } else {
        model = precompute_in_lane(store.load_mesh(limits), options);
        how = ", precomputed";
      }
    }
    editor = std::make_unique<MeshEditor>(std::move(*model), history_options(context_.options));
    const RecoveryReport report = store.recover(*editor);
    for (const std::string& note : report.notes) {
      log_line((report.recovered_at ? "error: mesh " : "warning: mesh ") + id_ + ": " + note);
    }
    if (report.replayed > 0 || report.recovered_at) {
      // Start the next restart from here (written in the background: the mesh is served
      // meanwhile).
      store.begin_snapshot(report.revision);
      write_snapshot_later(report.revision, editor->save_state());
    }
    {
      std::lock_guard lock(mutex_);
      recovered_at_ = report.recovered_at;
    }
    how += " at revision " + std::to_string(report.revision) + " (snapshot " +
           std::to_string(report.snapshot_revision) + " + " + std::to_string(report.replayed) +
           " records" + (report.recovered_at ? ", log damaged: recovered_at_revision" : "") + ")";
  } catch (const std::exception& e) {
    return lane_failed(e, "load");
  }
  lane_succeeded(std::move(editor), 1000 * seconds_since(start), " (restored" + how + ")");
}

void MeshEntry::send_ordered(std::function<void()> send) {
  if (store_) {
    context_.journal.then(std::move(send));
  } else {
    send();
  }
}

bool MeshEntry::restore_durable() {
  if (!store_ || !editor_) return true;
  if (store_->log()->failed()) needs_restore_ = true;
  if (needs_restore_) {
    try {
      store_->restore_durable(*editor_);
    } catch (const std::exception& e) {
      log_line(std::string("error: mesh ") + id_ +
               ": cannot read back the stored state: " + e.what());
      return false;
    }
    needs_restore_ = false;
    for (std::uint32_t j = 0; j < last_poses_.size(); ++j) last_poses_[j] = editor_->pose(j);
    full_frame_.reset();
    end_epoch();  // every session gets the stored state below
    {
      std::lock_guard lock(mutex_);
      revision_ = editor_->revision();
    }
    charge_edit_memory();
    log_line("mesh " + id_ + ": storage failed; back at the stored revision " +
             std::to_string(editor_->revision()));
    // Sessions were never sent what is undone now; they get the stored state anyway, in case.
    for (const auto& s : subscribers()) request_full_state(s);
  }
  if (!store_->log()->failed()) return true;
  try {
    store_->log()->rollback();
  } catch (const std::exception& e) {
    log_line(std::string("error: mesh ") + id_ + ": storage still fails: " + e.what());
    return false;
  }
  return true;
}

void MeshEntry::write_snapshot_later(std::uint64_t revision, std::string state) {
  net::post(context_.background, [store = store_, revision, state = std::move(state)] {
    const auto start = std::chrono::steady_clock::now();
    try {
      store->write_snapshot(revision, state);
    } catch (const std::exception& e) {
      log_line(std::string("error: mesh ") + store->id() + ": snapshot " +
               std::to_string(revision) + " not written: " + e.what());
    }
    store->snapshot_written(seconds_since(start));
  });
}

void MeshEntry::maybe_snapshot() {
  if (!store_ || !store_->snapshot_due()) return;
  const std::uint64_t revision = editor_->revision();
  try {
    std::string state = editor_->save_state();
    store_->begin_snapshot(revision);
    write_snapshot_later(revision, std::move(state));
  } catch (const std::exception& e) {
    log_line(std::string("error: mesh ") + id_ + ": snapshot not started: " + e.what());
  }
}

json MeshEntry::metadata_json() const {
  // The editor's revision, which the poses are of (it may be ahead of the last one published:
  // what sends this orders it after that revision's commit).
  json j =
      protocol::mesh_metadata_json(editor_->rest_mesh(), editor_->control_points(), last_poses_,
                                   editor_->timings(), load_ms_, editor_->revision());
  j["type"] = "metadata";
  j["mesh"] = id_;
  return j;
}

void MeshEntry::send_opened(const std::shared_ptr<WsSession>& session, Delivery reply_first) {
  // The editor's state now, delivered after its commit: the batches applied before the session
  // subscribed have no frame for it, those after it start from here.
  const std::uint64_t revision = editor_->revision();
  if (!full_frame_ || full_frame_revision_ != revision) {
    full_frame_ =
        shared_bytes(protocol::encode_positions_frame(id_, revision, editor_->positions()));
    full_frame_revision_ = revision;
  }
  Delivery d = std::move(reply_first);
  d.kind = Delivery::Kind::opened;
  d.mesh = shared_from_this();
  d.revision = d.base_revision = revision;
  d.items.push_back({shared_message(metadata_json(), session->wire_form()), false, false});
  d.items.push_back({triangles_frame_, true, false});
  d.items.push_back({full_frame_, true, false});
  send_ordered([session, d = std::move(d)]() mutable { session->deliver(std::move(d)); });
}

void MeshEntry::open(std::shared_ptr<WsSession> session, json request_id) {
  net::post(strand_, [self = shared_from_this(), session = std::move(session),
                      request_id = std::move(request_id)] {
    MeshState state;
    bool deleted;
    {
      std::lock_guard lock(self->mutex_);
      state = self->state_;
      deleted = self->deleted_;
      if (!deleted && state != MeshState::failed) {
        const bool known = std::any_of(
            self->sessions_.begin(), self->sessions_.end(),
            [&](const Subscriber& s) { return s.key == session.get() && !s.session.expired(); });
        if (!known) self->sessions_.push_back({session.get(), session});
      }
    }
    if (deleted || state == MeshState::failed) {
      Delivery d =
          plain(self,
                protocol::error_json(
                    deleted ? protocol::make_error(protocol::error_code::unknown_mesh,
                                                   "mesh " + self->id_ + " was deleted")
                            : protocol::make_error(protocol::session_error_code::not_ready,
                                                   "mesh " + self->id_ + " failed to precompute"),
                    request_id),
                session->wire_form(), true);
      d.kind = Delivery::Kind::deleted;
      session->deliver(std::move(d));
      return;
    }
    const json reply = protocol::open_reply_json(self->id_, state_name(state), request_id);
    Delivery first = plain(self, reply, session->wire_form(), true);
    if (state == MeshState::ready) {
      self->send_opened(session, std::move(first));
    } else {
      // Precomputing: where it is now; the server's ticker sends the next (broadcast_progress).
      first.items.push_back(
          {shared_message(self->state_json(), session->wire_form()), false, false});
      session->deliver(std::move(first));
    }
    self->broadcast_presence();
  });
}

void MeshEntry::unsubscribe(const WsSession* session) {
  // No weak_ptr::lock() here: the strong reference it makes could be a closing session's last
  // one, and its destructor would then unsubscribe on this thread, under this lock.
  {
    std::lock_guard lock(mutex_);
    std::erase_if(sessions_,
                  [&](const Subscriber& s) { return s.key == session || s.session.expired(); });
  }
  broadcast_presence();
}

void MeshEntry::broadcast_presence() {
  {
    std::lock_guard lock(mutex_);
    if (presence_posted_ || deleted_) return;
    presence_posted_ = true;
  }
  net::post(strand_, [self = shared_from_this()] {
    {
      std::lock_guard lock(self->mutex_);
      self->presence_posted_ = false;
    }
    const auto subs = self->subscribers();
    std::vector<protocol::PresenceSession> list;
    list.reserve(subs.size());
    bool anyone = false;
    for (const auto& s : subs) {
      list.push_back(s->presence_entry());
      anyone = anyone || s->wants_presence();
    }
    if (!anyone) return;
    SharedMessage message(protocol::presence_json(self->id_, list));
    for (const auto& s : subs) {
      if (!s->wants_presence()) continue;
      Delivery d;
      d.kind = Delivery::Kind::presence;
      d.mesh = self;
      d.items.push_back({message.text(s->wire_form()), false, false});
      // After the open's reply and state, which wait for earlier commands to be durable.
      self->send_ordered([s, d = std::move(d)]() mutable { s->deliver(std::move(d)); });
    }
  });
}

void MeshEntry::request_full_state(std::shared_ptr<WsSession> session) {
  net::post(strand_, [self = shared_from_this(), session = std::move(session)] {
    if (!self->editor_) return;
    if (self->epoch_) std::erase(self->epoch_->members, session->session_id());
    // The editor's state now: its revision may be ahead of the last one published (commands
    // applied, their commit queued). send_ordered delivers it after that commit and after the
    // frames of the revisions before it, so the session goes on from here with the next delta.
    const std::uint64_t revision = self->editor_->revision();
    if (!self->full_frame_ || self->full_frame_revision_ != revision) {
      self->full_frame_ = shared_bytes(
          protocol::encode_positions_frame(self->id_, revision, self->editor_->positions()));
      self->full_frame_revision_ = revision;
    }
    json points = json::array();
    for (std::uint32_t j = 0; j < self->last_poses_.size(); ++j) {
      points.push_back(protocol::pose_json(j, self->last_poses_[j]));
    }
    Delivery d;
    d.kind = Delivery::Kind::full_state;
    d.mesh = self;
    d.revision = d.base_revision = revision;
    d.items.push_back(
        {shared_message(protocol::state_message_json(self->id_, revision, std::move(points)),
                        session->wire_form()),
         false, true});
    d.items.push_back({self->full_frame_, true, true});
    self->send_ordered([session, d = std::move(d)]() mutable { session->deliver(std::move(d)); });
  });
}

std::optional<protocol::Error> MeshEntry::submit(std::vector<protocol::ParsedCommand> commands,
                                                 std::shared_ptr<WsSession> origin, BatchDone done,
                                                 std::chrono::steady_clock::time_point received) {
  std::lock_guard lock(mutex_);
  if (moved_) return protocol::make_error(mesh_moved, "mesh " + id_ + " is served elsewhere now");
  if (deleted_) {
    return protocol::make_error(protocol::error_code::unknown_mesh, "mesh " + id_ + " was deleted");
  }
  if (context_.stopping)
    return protocol::make_error(protocol::error_code::busy, "the server is stopping");
  if (state_ != MeshState::ready) {
    return protocol::make_error(protocol::session_error_code::not_ready,
                                "mesh " + id_ +
                                    (state_ == MeshState::precomputing ? " is still precomputing"
                                                                       : " failed to precompute"));
  }
  // A batch counts as its commands; one always fits an empty queue.
  if (pending_ > 0 && pending_ + commands.size() > context_.options.max_pending_commands) {
    return protocol::make_error(protocol::error_code::busy,
                                "mesh " + id_ + " has " + std::to_string(pending_) +
                                    " commands queued (limit " +
                                    std::to_string(context_.options.max_pending_commands) + ")");
  }
  pending_ += commands.size();
  std::shared_ptr<HttpBatch> batch;
  if (done) {
    batch = std::make_shared<HttpBatch>();
    batch->replies.resize(commands.size());
    batch->done = std::move(done);
  }
  for (std::size_t i = 0; i < commands.size(); ++i) {
    inbox_.push_back(Queued{std::move(commands[i]), origin, batch, i, received});
  }
  if (!std::exchange(drain_posted_, true)) {
    net::post(strand_, [self = shared_from_this()] { self->drain(); });
  }
  return std::nullopt;
}

void MeshEntry::answer_only(std::vector<Queued>& items, std::vector<json>& replies) {
  const auto self = shared_from_this();
  // One delivery per session, its replies in order.
  std::vector<std::pair<WsSession*, Delivery>> out;
  std::vector<std::shared_ptr<HttpBatch>> batches;
  for (std::size_t i = 0; i < items.size(); ++i) {
    Queued& q = items[i];
    if (replies[i].contains("error")) {
      context_.metrics.commands_error.fetch_add(1);
    } else {
      context_.metrics.commands_ok.fetch_add(1);
      commands_ok_.fetch_add(1);
      context_.metrics.observe_command(seconds_since(q.received));
    }
    if (q.origin) {
      auto it = std::find_if(out.begin(), out.end(),
                             [&](const auto& p) { return p.first == q.origin.get(); });
      if (it == out.end()) {
        Delivery d;
        d.mesh = self;
        out.emplace_back(q.origin.get(), std::move(d));
        it = std::prev(out.end());
      }
      it->second.items.push_back({shared_message(replies[i], q.origin->wire_form()), false, false});
      ++it->second.answers;
    }
    if (q.batch) {
      q.batch->replies[q.slot] = replies[i];
      if (batches.empty() || batches.back() != q.batch) batches.push_back(q.batch);
    }
  }
  for (auto& [raw, d] : out) {
    for (const Queued& q : items) {
      if (q.origin.get() == raw) {
        q.origin->deliver(std::move(d));
        break;
      }
    }
  }
  for (const auto& batch : batches) batch->done(std::move(batch->replies));
}

std::vector<MeshEntry::Queued> MeshEntry::take_inbox(bool& deleted) {
  std::vector<Queued> items;
  std::lock_guard lock(mutex_);
  items.swap(inbox_);
  drain_posted_ = false;
  pending_ -= items.size();
  deleted = deleted_;
  return items;
}

void MeshEntry::refuse_batch(std::vector<Queued> items, const protocol::Error& error) {
  std::vector<json> replies(items.size());
  for (std::size_t i = 0; i < items.size(); ++i) {
    replies[i] = protocol::error_json(error, items[i].parsed.request_id);
  }
  send_ordered([self = shared_from_this(), items = std::move(items),
                replies = std::move(replies)]() mutable { self->answer_only(items, replies); });
}

CommandOutcome MeshEntry::apply_queued(const Queued& item, BatchApplied& batch) {
  const protocol::ParsedCommand& parsed = item.parsed;
  const Watchdog::Scope watching(context_.watchdog,
                                 "mesh " + id_ + ": " + op_name(parsed.command.body));
  if (context_.test_command_delay_ms > 0) {
    std::this_thread::sleep_for(std::chrono::milliseconds(context_.test_command_delay_ms));
  }
  const auto applying = std::chrono::steady_clock::now();
  const std::string author = item.origin ? item.origin->session_id() : std::string("http");
  CommandOutcome outcome = run_command(*editor_, parsed, id_, last_poses_, author);
  const double apply_seconds = seconds_since(applying);
  charge_edit_memory();
  if (!outcome.ok) {
    if (outcome.reply["error"]["code"] == protocol::error_code::internal) {
      log_line("error: mesh " + id_ + ": " + outcome.reply["error"]["message"].get<std::string>());
    }
    return outcome;
  }
  if (store_) {
    try {
      batch.generation = store_->append(editor_->revision(), parsed.command, author,
                                        outcome.result.kept_region, apply_seconds);
      batch.appended = true;
    } catch (const std::exception& e) {
      log_line(std::string("error: mesh ") + id_ + ": " + e.what());
      batch.storage_broke = true;
      return outcome;
    }
  }
  if (outcome.result.all_changed) {
    changed_.add_all();
  } else {
    changed_.add(outcome.result.changed);
  }
  for (const json& pose : outcome.points)
    batch.changed_points.push_back(pose["point"].get<std::uint32_t>());
  batch.applied.push_back(protocol::command_json(parsed.command));
  const bool gesture_kind = std::holds_alternative<MoveCommand>(parsed.command.body) ||
                            std::holds_alternative<RotateCommand>(parsed.command.body) ||
                            std::holds_alternative<ScaleCommand>(parsed.command.body) ||
                            std::holds_alternative<TwistCommand>(parsed.command.body);
  const std::optional<std::string> gesture =
      gesture_kind ? parsed.command.gesture : std::optional<std::string>();
  if (batch.applied.size() == 1) {
    batch.gesture = gesture;
  } else if (batch.gesture != gesture) {
    batch.gesture.reset();
  }
  batch.last_by = author;
  if (outcome.result.undone) {
    batch.undone.push_back(protocol::history_entry_json(*outcome.result.undone));
  }
  if (outcome.result.redone) {
    batch.redone.push_back(protocol::history_entry_json(*outcome.result.redone));
  }
  return outcome;
}

void MeshEntry::apply_batch(const std::vector<Queued>& items, std::vector<json>& replies,
                            BatchApplied& batch) {
  for (std::size_t i = 0; i < items.size() && !batch.storage_broke;) {
    // The group [i, j]: each command superseded by the next one.
    std::size_t j = i;
    while (j + 1 < items.size() &&
           supersedes(items[j + 1].parsed.command, items[j].parsed.command)) {
      ++j;
    }
    CommandOutcome outcome = apply_queued(items[j], batch);
    if (!outcome.ok && j > i) {
      // The last one failed alone (it changed nothing): apply them one by one instead, as if
      // nothing were coalesced.
      for (std::size_t k = i; k <= j && !batch.storage_broke; ++k) {
        replies[k] = apply_queued(items[k], batch).reply;
      }
    } else {
      for (std::size_t k = i; k <= j; ++k) {
        replies[k] = reply_with_id(outcome.reply, items[k].parsed.request_id);
      }
      context_.metrics.commands_coalesced.fetch_add(j - i);
    }
    i = j + 1;
  }
}

MeshEntry::Deliveries MeshEntry::batch_deliveries(const std::vector<Queued>& items,
                                                  const std::vector<json>& replies,
                                                  std::uint64_t before, BatchApplied& batch) {
  const std::uint64_t revision = editor_->revision();
  auto subs = subscribers();
  Deliveries out;
  if (revision <= before) return out;
  const std::size_t vertex_count = editor_->positions().size() / 3;
  const bool all_changed = changed_.all();
  const std::size_t changed = changed_.size();
  const std::vector<float>& positions = editor_->positions();
  SharedText frame;
  std::optional<SharedMessage> update;
  const bool delta = !all_changed && protocol::delta_is_smaller(changed, vertex_count);
  EpochFrame epoch = epoch_frame(subs, batch);
  const auto member = [&](const std::shared_ptr<WsSession>& s) {
    return epoch.frame && std::find(epoch.members.begin(), epoch.members.end(), s->session_id()) !=
                              epoch.members.end();
  };
  // The batch's own frame, for everyone the epoch's frame is not for.
  const bool others_need_frame =
      std::any_of(subs.begin(), subs.end(), [&](const auto& s) { return !member(s); });
  if (!subs.empty()) {
    if (!others_need_frame) {
      // Only the epoch's frame goes out.
    } else if (delta) {
      frame = shared_bytes(
          protocol::encode_delta_frame(id_, revision, before, positions, changed_.sorted()));
    } else {
      frame = shared_bytes(protocol::encode_positions_frame(id_, revision, positions));
      full_frame_ = frame;
      full_frame_revision_ = revision;
    }
    std::vector<std::uint32_t>& points_changed = batch.changed_points;
    std::sort(points_changed.begin(), points_changed.end());
    points_changed.erase(std::unique(points_changed.begin(), points_changed.end()),
                         points_changed.end());
    json points = json::array();
    for (const std::uint32_t j : points_changed) {
      if (j < last_poses_.size()) points.push_back(protocol::pose_json(j, last_poses_[j]));
    }
    update.emplace(protocol::update_json({id_, revision, before, batch.last_by,
                                          std::move(batch.applied), changed, std::move(points),
                                          std::move(batch.undone), std::move(batch.redone)}));
  }
  const auto self = shared_from_this();
  for (auto& s : subs) {
    Delivery d;
    d.kind = Delivery::Kind::change;
    d.mesh = self;
    d.revision = revision;
    d.base_revision = delta ? before : revision;
    const bool in_epoch = member(s);
    if (in_epoch) {
      d.base_revision = epoch.base_revision;
      d.compact = epoch.compact;
    }
    bool others = false;
    for (std::size_t k = 0; k < items.size(); ++k) {
      if (items[k].origin == s) {
        d.items.push_back({shared_message(replies[k], s->wire_form()), false, false});
        ++d.answers;
      } else if (!replies[k].contains("error")) {
        others = true;
      }
    }
    if (others) d.items.push_back({update->text(s->wire_form()), false, true});
    d.items.push_back({in_epoch ? epoch.frame : frame, true, true});
    out.emplace_back(std::move(s), std::move(d));
  }
  return out;
}

MeshEntry::EpochFrame MeshEntry::epoch_frame(const std::vector<std::shared_ptr<WsSession>>& subs,
                                             const BatchApplied& batch) {
  const std::uint64_t revision = editor_->revision();
  const std::vector<float>& positions = editor_->positions();
  EpochFrame out;
  if (epoch_) {
    // Members that closed the mesh are gone; an epoch without members ends unseen.
    std::erase_if(epoch_->members, [&](const std::string& id) {
      return std::none_of(subs.begin(), subs.end(),
                          [&](const auto& s) { return s->session_id() == id; });
    });
    if (epoch_->members.empty()) end_epoch();
  }
  if (epoch_) {
    CompactEpoch& e = *epoch_;
    if (changed_.size() > 0) {
      const std::vector<std::uint32_t>& ids = changed_.sorted();
      e.first = std::min(e.first, ids.front());
      e.last = std::max(e.last, ids.back());
    }
    out.base_revision = e.base_revision;
    out.members = e.members;
    std::optional<std::string> compact;
    if (batch.gesture == e.gesture && e.first <= e.last) {
      compact = protocol::encode_compact_frame(id_, revision, e.base_revision, e.base, positions,
                                               e.first, e.last - e.first + 1);
    }
    if (compact) {
      out.frame = shared_bytes(std::move(*compact));
      out.compact = true;
      e.revision = revision;
      settle_epoch_later();
      return out;
    }
    // The gesture ends here (or cannot be carried): everything since the base, exactly.
    out.frame = exact_since_base(e);
    end_epoch();
  }
  // A new epoch from this revision: every subscriber is (or, for the old members, will be) at
  // its exact positions once this batch's frames are out. A COMPACT frame covers a range of
  // vertex ids: worth it when the changed ones fill at least half of theirs (a twist's region);
  // a drag's scattered ones go as DELTAs.
  const std::size_t from = context_.options.compact_from_vertices;
  if (!batch.gesture || from == 0 || changed_.size() < from) return out;
  const std::vector<std::uint32_t>& ids = changed_.sorted();
  if (2 * ids.size() < std::size_t{ids.back()} - ids.front() + 1) return out;
  CompactEpoch e;
  for (const auto& s : subs) {
    if (s->wants_compact()) e.members.push_back(s->session_id());
  }
  const std::size_t bytes = positions.size() * sizeof(float);
  if (e.members.empty() || !context_.memory.try_reserve(MemoryUse::meshes, bytes)) return out;
  e.gesture = *batch.gesture;
  e.base_revision = e.revision = revision;
  e.base = positions;
  epoch_ = std::move(e);
  std::lock_guard lock(mutex_);
  memory_.compact_base = bytes;
  return out;
}

SharedText MeshEntry::exact_since_base(const CompactEpoch& epoch) const {
  const std::vector<float>& positions = editor_->positions();
  const std::size_t vertex_count = positions.size() / 3;
  std::vector<std::uint32_t> ids;
  for (std::size_t i = epoch.first; i <= epoch.last && i < vertex_count; ++i) {
    if (std::memcmp(&positions[3 * i], &epoch.base[3 * i], 3 * sizeof(float)) != 0) {
      ids.push_back(static_cast<std::uint32_t>(i));
    }
  }
  const std::uint64_t revision = editor_->revision();
  if (protocol::delta_is_smaller(ids.size(), vertex_count)) {
    return shared_bytes(
        protocol::encode_delta_frame(id_, revision, epoch.base_revision, positions, ids));
  }
  return shared_bytes(protocol::encode_positions_frame(id_, revision, positions));
}

void MeshEntry::end_epoch() {
  if (!epoch_) return;
  context_.memory.release(MemoryUse::meshes, epoch_->base.size() * sizeof(float));
  epoch_.reset();
  settle_timer_.cancel();
  std::lock_guard lock(mutex_);
  memory_.compact_base = 0;
}

void MeshEntry::settle_epoch_later() {
  settle_timer_.expires_after(compact_settle_time);
  settle_timer_.async_wait([weak = weak_from_this()](const boost::system::error_code& ec) {
    const auto self = weak.lock();
    if (ec || !self || !self->epoch_ || !self->editor_) return;
    CompactEpoch& e = *self->epoch_;
    // A batch applied since (its commit still queued) ends or goes on with the epoch itself.
    if (e.revision != self->editor_->revision()) return;
    const SharedText frame = self->exact_since_base(e);
    Deliveries out;
    for (auto& s : self->subscribers()) {
      if (std::find(e.members.begin(), e.members.end(), s->session_id()) == e.members.end()) {
        continue;
      }
      Delivery d;
      d.kind = Delivery::Kind::change;
      d.mesh = self;
      d.revision = e.revision;
      d.base_revision = e.base_revision;
      d.items.push_back({frame, true, true});
      out.emplace_back(std::move(s), std::move(d));
    }
    self->end_epoch();
    self->send_ordered([out = std::move(out)]() mutable {
      for (auto& [s, d] : out) s->deliver(std::move(d));
    });
  });
}

std::function<void()> MeshEntry::batch_publisher(const std::vector<Queued>& items,
                                                 const std::vector<json>& replies, Deliveries out) {
  // Senders without the mesh open and HTTP batches are answered by answer_only; the
  // subscribed senders' replies are in their deliveries (counted here).
  std::vector<Queued> rest;
  std::vector<json> rest_replies;
  std::size_t subscribed_ok = 0, subscribed_error = 0;
  std::vector<std::chrono::steady_clock::time_point> subscribed_received;
  for (std::size_t k = 0; k < items.size(); ++k) {
    const bool delivered =
        items[k].origin && std::any_of(out.begin(), out.end(),
                                       [&](const auto& p) { return p.first == items[k].origin; });
    if (!delivered) {
      rest.push_back(items[k]);
      rest_replies.push_back(replies[k]);
    } else if (replies[k].contains("error")) {
      ++subscribed_error;
    } else {
      ++subscribed_ok;
      subscribed_received.push_back(items[k].received);
    }
  }
  return [this, self = shared_from_this(), out = std::move(out), rest = std::move(rest),
          rest_replies = std::move(rest_replies), revision = editor_->revision(), subscribed_ok,
          subscribed_error, subscribed_received = std::move(subscribed_received)]() mutable {
    {
      std::lock_guard lock(mutex_);
      revision_ = std::max(revision_, revision);
    }
    for (auto& [s, d] : out) s->deliver(std::move(d));
    context_.metrics.commands_ok.fetch_add(subscribed_ok);
    commands_ok_.fetch_add(subscribed_ok);
    context_.metrics.commands_error.fetch_add(subscribed_error);
    for (const auto& received : subscribed_received) {
      context_.metrics.observe_command(seconds_since(received));
    }
    answer_only(rest, rest_replies);
  };
}

void MeshEntry::commit_batch(std::vector<Queued> items, std::vector<json> replies,
                             std::uint64_t generation, std::function<void()> publish) {
  maybe_snapshot();
  context_.journal.commit(
      store_->log(), generation,
      [this, self = shared_from_this(), publish = std::move(publish), items = std::move(items),
       replies = std::move(replies)](bool stored) mutable {
        if (stored) return publish();
        // Nothing of the batch is stored: every command that applied is refused.
        const bool moved = !store_->owned();
        for (std::size_t k = 0; k < items.size(); ++k) {
          if (!replies[k].contains("error")) {
            replies[k] = protocol::error_json(
                moved ? protocol::make_error(mesh_moved, "mesh " + id_ +
                                                             " is served by another instance "
                                                             "now; nothing was applied")
                      : protocol::make_error(storage_failed, "mesh " + id_ +
                                                                 ": the command could not be "
                                                                 "stored; nothing was applied"),
                items[k].parsed.request_id);
          }
        }
        answer_only(items, replies);
        if (moved) {
          log_line("mesh " + id_ +
                   ": another instance holds its lease; it is no longer served here");
          if (context_.registry.remove_if(id_, self.get())) self->evict("its lease was lost");
          return;
        }
        log_line("error: mesh " + id_ + ": commands could not be stored");
        net::post(strand_, [self] {
          self->needs_restore_ = true;
          self->restore_durable();
        });
      });
}

void MeshEntry::drain() {
  bool deleted = false;
  std::vector<Queued> items = take_inbox(deleted);
  if (items.empty()) return;
  if (deleted || !editor_) {
    bool moved;
    {
      std::lock_guard lock(mutex_);
      moved = moved_;
    }
    return refuse_batch(
        std::move(items),
        moved ? protocol::make_error(mesh_moved, "mesh " + id_ + " is served elsewhere now")
              : protocol::make_error(protocol::error_code::unknown_mesh,
                                     "mesh " + id_ + " was deleted"));
  }
  if (!restore_durable()) {
    return refuse_batch(
        std::move(items),
        protocol::make_error(storage_failed, "mesh " + id_ +
                                                 ": the command log cannot be written; nothing "
                                                 "was applied"));
  }
  const std::uint64_t before = editor_->revision();
  changed_.reset(editor_->positions().size() / 3);
  std::vector<json> replies(items.size());
  BatchApplied batch;
  apply_batch(items, replies, batch);
  if (batch.storage_broke) {
    // What this batch applied is not stored: back to the durable state, every command refused.
    needs_restore_ = true;
    restore_durable();
    return refuse_batch(
        std::move(items),
        protocol::make_error(storage_failed, "mesh " + id_ +
                                                 ": the command could not be stored; nothing was "
                                                 "applied"));
  }
  // One frame and one update for the batch (the positions are this revision's).
  Deliveries out = batch_deliveries(items, replies, before, batch);
  auto publish = batch_publisher(items, replies, std::move(out));
  if (!store_ || !batch.appended) return send_ordered(std::move(publish));
  commit_batch(std::move(items), std::move(replies), batch.generation, std::move(publish));
}

void MeshEntry::details(std::function<void(json)> done) {
  // Not ready: the summary at once (its progress), never behind the precompute.
  if (state() != MeshState::ready) return done(summary());
  net::post(strand_, [self = shared_from_this(), done = std::move(done)] {
    json j = self->summary();
    try {
      if (self->editor_ && j["state"] == "ready") {
        json meta = self->metadata_json();
        meta.erase("type");
        meta.erase("mesh");
        j.update(protocol::http_body(std::move(meta)));
        j["revision"] = self->editor_->revision();  // sent once it is stored, as its poses
      }
    } catch (const std::exception& e) {
      log_line("error: mesh " + self->id_ + ": details failed: " + e.what());
    }
    self->send_ordered([done, j = std::move(j)]() mutable { done(std::move(j)); });
  });
}

template <class T>
void MeshEntry::read_on_strand(const char* what, bool ordered,
                               std::function<protocol::Result<T>(MeshEditor&)> work,
                               std::function<void(protocol::Result<T>)> done) {
  const auto not_ready = [this] {
    return protocol::make_error(protocol::session_error_code::not_ready,
                                "mesh " + id_ + " is not ready");
  };
  if (state() != MeshState::ready) return done(not_ready());
  net::post(strand_, [self = shared_from_this(), what, ordered, not_ready, work = std::move(work),
                      done = std::move(done)]() mutable {
    protocol::Result<T> result = not_ready();
    if (self->editor_) {
      try {
        const Watchdog::Scope watching(self->context_.watchdog, "mesh " + self->id_ + ": " + what);
        result = work(*self->editor_);
      } catch (const std::exception& e) {
        log_line("error: mesh " + self->id_ + ": " + what + " failed: " + e.what());
        result = protocol::make_error(protocol::error_code::internal, e.what());
      }
    }
    if (!ordered) return done(std::move(result));
    self->send_ordered([done = std::move(done), result = std::move(result)]() mutable {
      done(std::move(result));
    });
  });
}

void MeshEntry::export_mesh(std::optional<std::uint64_t> revision,
                            std::function<std::string(const Mesh&)> write,
                            std::function<void(protocol::Result<Export>)> done) {
  read_on_strand<Export>(
      "export", true,
      [this, revision, write = std::move(write)](MeshEditor& editor) -> protocol::Result<Export> {
        std::optional<std::vector<float>> positions;
        if (revision) positions = editor.positions_at(*revision);
        if (revision && !positions) {
          const std::uint64_t current = editor.revision();
          return *revision > current
                     ? protocol::make_error(protocol::error_code::nothing_to_redo,
                                            "revision " + std::to_string(*revision) +
                                                " is above the current revision " +
                                                std::to_string(current))
                     : protocol::make_error(protocol::error_code::nothing_to_undo,
                                            "revision " + std::to_string(*revision) +
                                                " is not in the undo history (current " +
                                                std::to_string(current) + ")");
        }
        Mesh mesh;
        mesh.positions = positions ? std::move(*positions) : editor.positions();
        mesh.triangles = editor.rest_mesh().triangles;
        compute_vertex_normals(mesh);
        return Export{write(mesh), revision ? *revision : revision_};
      },
      std::move(done));
}

void MeshEntry::twist_region(TwistCommand twist,
                             std::function<void(protocol::Result<Export>)> done) {
  read_on_strand<Export>(
      "twist region", true,
      [this, twist = std::move(twist)](MeshEditor& editor) -> protocol::Result<Export> {
        try {
          const TwistRegion& region = editor.twist_preview(twist);
          Export answer{protocol::encode_twist_region(region.vertices, region.weight),
                        editor.revision()};
          charge_edit_memory();  // the region is kept for the next twist
          return answer;
        } catch (const CommandError& e) {
          return protocol::make_error(e.code(), e.what());
        }
      },
      std::move(done));
}

void MeshEntry::entries(std::function<void(protocol::Result<json>)> done) {
  read_on_strand<json>(
      "entries", false,
      [this](MeshEditor& editor) -> protocol::Result<json> {
        return protocol::history_entries_json(id_, editor.revision(), editor.undo_entries(),
                                              editor.redo_entries());
      },
      std::move(done));
}

void MeshEntry::weights(std::uint32_t point,
                        std::function<void(protocol::Result<std::string>)> done) {
  read_on_strand<std::string>(
      "weights", false,
      [point](MeshEditor& editor) -> protocol::Result<std::string> {
        const ControlPointDeformer::Columns columns = editor.weight_columns();
        const std::size_t count = editor.control_points().size();
        if (point >= count) {
          return protocol::make_error(protocol::error_code::unknown_control_point,
                                      "point: no control point " + std::to_string(point) +
                                          " (mesh has " + std::to_string(count) + ")");
        }
        const std::uint32_t begin = columns.offsets[point], end = columns.offsets[point + 1];
        return protocol::encode_weight_column(point, columns.vertices.subspan(begin, end - begin),
                                              columns.weights.subspan(begin, end - begin));
      },
      std::move(done));
}

void MeshEntry::history(std::function<void(protocol::Result<std::string>)> done) {
  if (!store_) {
    return done(protocol::make_error(protocol::session_error_code::not_found,
                                     "mesh " + id_ + " is not stored (--ephemeral)"));
  }
  if (state() != MeshState::ready) {
    return done(protocol::make_error(protocol::session_error_code::not_ready,
                                     "mesh " + id_ + " is not ready"));
  }
  // Read on the strand so that the log's current segment and its durable size agree.
  net::post(strand_, [self = shared_from_this(), done = std::move(done)] {
    protocol::Result<std::string> text = std::string();
    try {
      text = self->store_->history();
    } catch (const std::exception& e) {
      log_line("error: mesh " + self->id_ + ": history: " + e.what());
      text = protocol::make_error(storage_failed, e.what());
    }
    done(std::move(text));
  });
}

void MeshEntry::mark_deleted(std::function<void(std::optional<protocol::Error>)> done) {
  {
    std::lock_guard lock(mutex_);
    deleted_ = true;
  }
  net::post(strand_, [self = shared_from_this(), done = std::move(done)] {
    const auto subs = self->subscribers();
    {
      std::lock_guard lock(self->mutex_);
      self->sessions_.clear();
    }
    const json notice = protocol::mesh_deleted_json(self->id_);
    for (const auto& s : subs) {
      Delivery d = plain(self, notice, s->wire_form(), false);
      d.kind = Delivery::Kind::deleted;
      self->send_ordered([s, d = std::move(d)]() mutable { s->deliver(std::move(d)); });
    }
    {
      // A precompute or restore running: it stops at its next progress report, then
      // lane_done() removes the files (nothing writes them afterwards). A queued one never
      // starts (begin_lane_job).
      std::lock_guard lock(self->mutex_);
      if (self->in_lane_) {
        self->delete_waits_for_lane_ = true;
        self->delete_after_lane_ = std::move(done);
        return;
      }
    }
    self->finish_delete(std::move(done));
  });
}

void MeshEntry::evict(const std::string& why) {
  {
    std::lock_guard lock(mutex_);
    if (moved_) return;
    deleted_ = true;
    moved_ = true;
  }
  log_line("mesh " + id_ + " no longer served here: " + why);
  net::post(strand_, [self = shared_from_this()] {
    const auto subs = self->subscribers();
    {
      std::lock_guard lock(self->mutex_);
      self->sessions_.clear();
    }
    for (const auto& s : subs) self->send_ordered([s] { s->close_moved(); });
    {
      std::lock_guard lock(self->mutex_);
      if (self->in_lane_) {
        self->delete_waits_for_lane_ = true;
        self->delete_after_lane_ = [](std::optional<protocol::Error>) {};
        return;
      }
    }
    self->finish_delete({});
  });
}

void MeshEntry::finish_delete(std::function<void(std::optional<protocol::Error>)> done) {
  {
    // A precompute that was stopped (or never started) ends here: no longer precomputing.
    std::lock_guard lock(mutex_);
    if (state_ == MeshState::precomputing) {
      state_ = MeshState::failed;
      failure_ =
          protocol::make_error(protocol::error_code::unknown_mesh, "mesh " + id_ + " was deleted");
    }
  }
  std::optional<protocol::Error> error;
  bool moved;
  {
    std::lock_guard lock(mutex_);
    moved = moved_;
  }
  if (store_ && moved) {
    // Evicted: the store keeps the mesh; the lease goes back once what was applied is stored.
    send_ordered([store = store_] { store->release(); });
  } else if (store_) {
    try {
      store_->remove();
    } catch (const std::exception& e) {
      log_line("error: mesh " + id_ + ": files not removed: " + e.what());
      error = protocol::make_error(storage_failed, e.what());
    }
  }
  editor_.reset();
  full_frame_.reset();
  triangles_frame_.reset();
  release_memory();
  trim_heap();
  if (done) send_ordered([done, error] { done(error); });
}

bool MeshRegistry::remove_if(const std::string& id, const MeshEntry* entry) {
  std::lock_guard lock(mutex_);
  const auto it = meshes_.find(id);
  if (it == meshes_.end() || it->second.get() != entry) return false;
  meshes_.erase(it);
  return true;
}

std::shared_ptr<MeshEntry> MeshRegistry::find(const std::string& id) const {
  std::lock_guard lock(mutex_);
  const auto it = meshes_.find(id);
  return it == meshes_.end() ? nullptr : it->second;
}

std::vector<std::shared_ptr<MeshEntry>> MeshRegistry::list() const {
  std::lock_guard lock(mutex_);
  std::vector<std::shared_ptr<MeshEntry>> out;
  for (const auto& [id, entry] : meshes_) out.push_back(entry);
  return out;
}

std::optional<protocol::Error> MeshRegistry::insert(std::shared_ptr<MeshEntry> entry) {
  std::lock_guard lock(mutex_);
  if (meshes_.count(entry->id())) {
    return protocol::make_error(protocol::session_error_code::mesh_exists,
                                "mesh " + entry->id() + " exists");
  }
  if (meshes_.size() >= max_meshes_) {
    return protocol::make_error(protocol::session_error_code::too_many_meshes,
                                "the server holds " + std::to_string(meshes_.size()) +
                                    " meshes (--max-meshes " + std::to_string(max_meshes_) + ")");
  }
  meshes_.emplace(entry->id(), std::move(entry));
  return std::nullopt;
}

std::shared_ptr<MeshEntry> MeshRegistry::remove(const std::string& id) {
  std::lock_guard lock(mutex_);
  const auto it = meshes_.find(id);
  if (it == meshes_.end()) return nullptr;
  auto entry = std::move(it->second);
  meshes_.erase(it);
  return entry;
}

std::string MeshRegistry::new_id() const {
  static std::mutex rng_mutex;
  static std::mt19937_64 rng{std::random_device{}()};
  for (;;) {
    std::uint64_t bits;
    {
      std::lock_guard lock(rng_mutex);
      bits = rng();
    }
    char id[32];
    std::snprintf(id, sizeof id, "m-%012llx",
                  static_cast<unsigned long long>(bits & 0xffffffffffffULL));
    std::lock_guard lock(mutex_);
    if (!meshes_.count(id)) return id;
  }
}

std::map<std::string, std::size_t> MeshRegistry::count_by_state() const {
  std::map<std::string, std::size_t> counts;
  for (const auto& entry : list()) ++counts[state_name(entry->state())];
  return counts;
}

}  // namespace deformd::server
