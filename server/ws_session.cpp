#include "server/ws_session.hpp"

#include <netinet/in.h>
#include <netinet/tcp.h>
#include <sys/socket.h>

#include <boost/asio/post.hpp>

#include "protocol/client_message.hpp"
#include "protocol/frames.hpp"
#include "protocol/messages.hpp"
#include "protocol/server_messages.hpp"
#include "server/cluster.hpp"
#include "server/http_session.hpp"

namespace deformd::server {
namespace {

using nlohmann::json;
namespace beast = boost::beast;
namespace websocket = beast::websocket;
namespace net = boost::asio;

/// Replies waiting for a client that does not read: stop reading its requests past this.
constexpr std::size_t max_queued_replies = 1024;

}  // namespace

protocol::PresenceSession WsSession::presence_entry() const {
  protocol::PresenceSession entry;
  entry.session = id_;
  entry.role = std::string(role_name(role_));
  std::lock_guard lock(name_mutex_);
  entry.name = name_;
  return entry;
}

bool WsSession::set_name(const std::optional<std::string>& name) {
  if (!name) return false;
  std::lock_guard lock(name_mutex_);
  if (name_ == name) return false;
  name_ = name;
  return true;
}

template <class Stream>
WsSessionOn<Stream>::WsSessionOn(ServerContext& context, ConnectionSlot slot, Stream stream,
                                 std::optional<std::string> url_mesh, std::string peer,
                                 WsAccess access)
    : WsSession("s" + std::to_string(context.next_session.fetch_add(1)), access.role),
      context_(context),
      slot_(std::move(slot)),
      ws_(std::move(stream)),
      url_mesh_(std::move(url_mesh)),
      peer_(std::move(peer)),
      access_(std::move(access)) {}

template <class Stream>
WsSessionOn<Stream>::~WsSessionOn() {
  context_.memory.release(MemoryUse::send_queues, queued_bytes_);
  if (open_mesh_) open_mesh_->unsubscribe(this);
  if (accepted_) {
    context_.metrics.connections.fetch_sub(1);
    log_line("connection " + id_ + " closed (" +
             (close_reason_.empty() ? "closed" : close_reason_) + ")");
  }
}

template <class Stream>
void WsSessionOn<Stream>::start(beast::http::request<beast::http::string_body> upgrade) {
  lowest().expires_never();
  websocket::stream_base::timeout timeout{};
  timeout.handshake_timeout = std::chrono::seconds(30);
  timeout.idle_timeout = std::chrono::milliseconds(
      static_cast<std::int64_t>(context_.options.idle_timeout_seconds * 1000));
  timeout.keep_alive_pings = true;
  ws_.set_option(timeout);
  ws_.set_option(websocket::stream_base::decorator(
      [select = access_.select_subprotocol](websocket::response_type& res) {
        res.set(beast::http::field::server, "deformd " DEFORMD_VERSION);
        // Never the token's entry: the answer would repeat the token.
        if (select) res.set(beast::http::field::sec_websocket_protocol, ws_subprotocol);
      }));
  ws_.read_message_max(16 * context_.options.max_message_bytes);
  ws_.write_buffer_bytes(64 * 1024);
  if (const std::size_t unsent = context_.options.max_socket_unsent_bytes; unsent > 0) {
    // Frames the kernel holds are out of reach of the lag bound: keep them few.
    const int bytes = static_cast<int>(unsent);
    if (::setsockopt(lowest().socket().native_handle(), IPPROTO_TCP, TCP_NOTSENT_LOWAT, &bytes,
                     sizeof bytes) != 0) {
      log_line("warning: connection " + id_ + ": TCP_NOTSENT_LOWAT not set");
    }
  }
  context_.track(self());
  ws_.async_accept(upgrade, [self = self()](beast::error_code ec) {
    if (ec) {
      self->fail("handshake: " + ec.message());
      return;
    }
    self->accepted_ = true;
    self->context_.metrics.connections.fetch_add(1);
    self->context_.metrics.connections_total.fetch_add(1);
    log_line("connection " + self->id_ + " from " + self->peer_ + " opened" +
             (self->url_mesh_ ? " (mesh " + *self->url_mesh_ + ")" : std::string()));
    self->read_next();
  });
}

template <class Stream>
void WsSessionOn<Stream>::deliver(Delivery delivery) {
  net::post(ws_.get_executor(), [self = self(), d = std::move(delivery)]() mutable {
    self->on_delivery(std::move(d));
  });
}

template <class Stream>
void WsSessionOn<Stream>::close_for_shutdown(bool hard) {
  net::post(ws_.get_executor(), [self = self(), hard] {
    if (hard) {
      beast::error_code ignored;
      self->lowest().socket().close(ignored);
    }
    if (self->closed_) return;
    self->closed_ = true;
    self->close_reason_ = "server stopping";
    if (!hard)
      self->ws_.async_close(websocket::close_code::going_away, [self](beast::error_code) {});
  });
}

template <class Stream>
void WsSessionOn<Stream>::close_moved() {
  net::post(ws_.get_executor(), [self = self()] {
    if (self->closed_ || !self->accepted_) return;
    self->closed_ = true;
    self->close_reason_ = "its mesh moved to another instance";
    self->ws_.async_close(
        websocket::close_reason(websocket::close_code::service_restart, "mesh moved"),
        [self](beast::error_code) {});
  });
}

template <class Stream>
void WsSessionOn<Stream>::recheck_access() {
  net::post(ws_.get_executor(), [self = self()] {
    if (self->closed_ || !self->accepted_) return;
    if (self->context_.tokens.role_of(self->access_.token) >= self->access_.role) return;
    self->closed_ = true;
    self->close_reason_ = "its token was revoked";
    self->ws_.async_close(
        websocket::close_reason(websocket::close_code::policy_error, "the token was revoked"),
        [self](beast::error_code) {});
  });
}

template <class Stream>
bool WsSessionOn<Stream>::replies_backlogged() const {
  return queued_reply_bytes_ > context_.options.max_send_queue_bytes ||
         queue_.size() > max_queued_replies;
}

template <class Stream>
void WsSessionOn<Stream>::read_next() {
  if (reading_ || awaiting_reply_ || deferred_ || awaiting_store_ || closed_ ||
      replies_backlogged())
    return;
  reading_ = true;
  ws_.async_read_some(buffer_, 64 * 1024, [self = self()](beast::error_code ec, std::size_t bytes) {
    self->on_read(ec, bytes);
  });
}

template <class Stream>
void WsSessionOn<Stream>::on_read(beast::error_code ec, std::size_t) {
  reading_ = false;
  if (ec) {
    if (ec == websocket::error::closed) {
      if (close_reason_.empty()) close_reason_ = "closed by client";
      closed_ = true;
    } else if (ec == beast::error::timeout) {
      fail("idle timeout");
    } else if (ec == websocket::error::message_too_big) {
      fail("message over 16 x --max-message-bytes");
    } else {
      fail(ec.message());
    }
    return;
  }
  const std::size_t limit = context_.options.max_message_bytes;
  if (!message_oversize_) {
    if (message_.size() + buffer_.size() > limit) {
      message_oversize_ = true;
      std::string().swap(message_);
    } else {
      message_.append(static_cast<const char*>(buffer_.data().data()), buffer_.size());
    }
  }
  buffer_.consume(buffer_.size());
  if (ws_.is_message_done()) {
    const bool oversize = message_oversize_;
    const bool binary = ws_.got_binary();
    std::string text = std::move(message_);
    message_.clear();
    message_oversize_ = false;
    if (oversize) {
      reply_error(protocol::error_code::too_large,
                  "message over --max-message-bytes " + std::to_string(limit), nullptr);
    } else if (binary) {
      reply_error(protocol::session_error_code::binary_not_expected,
                  "binary messages are not requests; send JSON text", nullptr);
    } else {
      try {
        handle_message(text);
      } catch (const std::exception& e) {
        // Everything on the wire is answered; nothing a message does may end the server.
        log_line("error: connection " + id_ + ": message failed: " + e.what());
        reply_error(protocol::error_code::internal, "the message could not be handled", nullptr);
      }
    }
  }
  read_next();
}

template <class Stream>
void WsSessionOn<Stream>::handle_message(std::string_view text) {
  const auto received = std::chrono::steady_clock::now();
  protocol::CommandLimits limits;
  limits.max_text_bytes = context_.options.max_message_bytes;
  protocol::ClientMessage message = protocol::parse_client_message(
      text, limits,
      wire_form() == protocol::WireForm::v2 ? protocol::PointField::point
                                            : protocol::PointField::point_or_id);
  if (message.error) {
    reply_error(message.error->code, std::move(message.error->message), message.request_id);
    return;
  }
  if (auto* request = std::get_if<protocol::SessionRequest>(&message.body)) {
    handle_session_request(*request);
  } else {
    handle_command(std::get<protocol::CommandMessage>(std::move(message.body)), received);
  }
}

template <class Stream>
void WsSessionOn<Stream>::handle_session_request(const protocol::SessionRequest& request) {
  const json& request_id = request.request_id;
  const ServerOptions& o = context_.options;
  if (const auto* hello = std::get_if<protocol::HelloRequest>(&request.body)) {
    if (hello->version) {
      form_.store(protocol::wire_form_of(*hello->version), std::memory_order_release);
    }
    const bool renamed = set_name(hello->name);
    const bool asked = hello->presence.value_or(false) && !wants_presence();
    if (hello->presence) presence_.store(*hello->presence, std::memory_order_release);
    if (hello->compact) compact_.store(*hello->compact, std::memory_order_release);
    protocol::HelloReply hello_reply;
    hello_reply.version = wire_form() == protocol::WireForm::v2 ? 2 : 1;
    hello_reply.server = "deformd " DEFORMD_VERSION;
    hello_reply.session = id_;
    hello_reply.role = std::string(role_name(access_.role));
    hello_reply.limits = hello_limits(o);
    reply_now(protocol::hello_reply_json(hello_reply, request_id));
    // After the reply: the others see the new name, this session (if it just asked) the list.
    if (open_mesh_ && (renamed || asked)) open_mesh_->broadcast_presence();
  } else if (std::holds_alternative<protocol::ListRequest>(request.body)) {
    // With a shared store the list is read from it: off this I/O thread.
    struct Listed {
      json meshes;
      std::string failure;
    };
    auto listed = std::make_shared<Listed>();
    auto list = [this, listed] {
      try {
        listed->meshes = mesh_list_json(context_);
      } catch (const std::exception& e) {
        listed->failure = std::string("the shared store failed: ") + e.what();
      }
    };
    auto answer = [this, listed, request_id] {
      if (!listed->failure.empty()) return reply_error(storage_failed, listed->failure, request_id);
      reply_now(protocol::list_reply_json(std::move(listed->meshes), request_id));
    };
    if (!context_.shared_store) {
      list();
      return answer();
    }
    after_store_work(std::move(list), std::move(answer));
  } else if (const auto* open = std::get_if<protocol::OpenRequest>(&request.body)) {
    const std::optional<std::string> name =
        open->mesh.empty() ? url_mesh_ : std::optional<std::string>(open->mesh);
    if (!name) {
      reply_error(protocol::error_code::bad_argument, "mesh: missing", request_id);
      return;
    }
    if (url_mesh_ && *name != *url_mesh_) {
      reply_error(protocol::session_error_code::mesh_mismatch,
                  "this connection is bound to mesh " + *url_mesh_ + " by its URL", request_id);
      return;
    }
    auto found = find_or_claim(
        *name, [this, &request] { return [this, request] { handle_session_request(request); }; });
    if (!found) return;  // handled again once the claim ends
    if (!found->ok()) {
      reply_error(found->error().code, found->error().message, request_id);
      return;
    }
    auto entry = std::move(*found).value();
    if (entry->state() == MeshState::failed) {
      reply_error(protocol::session_error_code::not_ready,
                  "mesh " + *name + " failed to precompute", request_id);
      return;
    }
    if (in_flight_ > 0) {
      // Its reply comes from the mesh: after those of the commands in flight.
      deferred_ = [this, request] { handle_session_request(request); };
      return;
    }
    close_open_mesh();
    open_mesh_ = entry;
    awaiting_reply_ = true;
    entry->open(self(), request_id);
  } else if (const auto* ack = std::get_if<protocol::AckRequest>(&request.body)) {
    handle_ack(*ack);
  } else {
    json name = open_mesh_ ? json(open_mesh_->id()) : json(nullptr);
    close_open_mesh();
    reply_now(protocol::close_reply_json(name, request_id));
  }
}

template <class Stream>
void WsSessionOn<Stream>::handle_command(protocol::CommandMessage message,
                                         std::chrono::steady_clock::time_point received) {
  const json request_id = message.command.request_id;
  if (access_.role != Role::edit) {
    reply_error(protocol::error_code::forbidden, "a read token cannot change anything", request_id);
    return;
  }
  const std::optional<std::string>& name = message.mesh;
  if (name && url_mesh_ && *name != *url_mesh_) {
    reply_error(protocol::session_error_code::mesh_mismatch,
                "this connection is bound to mesh " + *url_mesh_ + " by its URL", request_id);
    return;
  }
  std::shared_ptr<MeshEntry> target = open_mesh_;
  if (name && (!open_mesh_ || open_mesh_->id() != *name)) {
    // The message is copied only when a claim starts.
    auto found = find_or_claim(*name, [this, &message, received] {
      auto waiting = std::make_shared<protocol::CommandMessage>(message);
      return [this, waiting, received] { handle_command(std::move(*waiting), received); };
    });
    if (!found) return;  // handled again once the claim ends
    if (!found->ok()) {
      reply_error(found->error().code, found->error().message, request_id);
      return;
    }
    target = std::move(*found).value();
  }
  if (!target) {
    reply_error(protocol::session_error_code::no_mesh_open,
                "no mesh open: send open first or name the mesh in \"mesh\"", request_id);
    return;
  }
  if (in_flight_ > 0 && target != in_flight_mesh_) {
    // Replies of one mesh come in order; another mesh's could overtake them: wait.
    auto waiting = std::make_shared<protocol::CommandMessage>(std::move(message));
    deferred_ = [this, waiting, received] { handle_command(std::move(*waiting), received); };
    return;
  }
  if (in_flight_ >= context_.options.max_inflight_commands) {
    context_.metrics.commands_error.fetch_add(1);
    context_.metrics.commands_busy.fetch_add(1);
    reply_error(protocol::error_code::busy,
                "this connection has " + std::to_string(in_flight_) +
                    " commands in flight (--max-inflight-commands " +
                    std::to_string(context_.options.max_inflight_commands) + ")",
                request_id);
    return;
  }
  if (target == open_mesh_ && (need_full_state_ || lagging())) {
    // Pushed back: the frames of this connection's earlier edits have not reached it yet.
    context_.metrics.commands_error.fetch_add(1);
    context_.metrics.commands_busy.fetch_add(1);
    reply_error(protocol::error_code::busy,
                "this connection is more than --max-lag-ms (" +
                    std::to_string(static_cast<long long>(context_.options.max_lag_ms)) +
                    " ms) behind on mesh " + target->id() +
                    "'s frames; send again once they arrive",
                request_id);
    return;
  }
  std::vector<protocol::ParsedCommand> commands;
  commands.push_back(std::move(message.command));
  if (auto error = target->submit(std::move(commands), self(), nullptr, received)) {
    context_.metrics.commands_error.fetch_add(1);
    if (error->code == protocol::error_code::busy) context_.metrics.commands_busy.fetch_add(1);
    reply_error(error->code, error->message, request_id);
    return;
  }
  reply_slots_.push_back(ReplySlot{true, {}});
  ++in_flight_;
  in_flight_mesh_ = std::move(target);
}

template <class Stream>
void WsSessionOn<Stream>::reply_now(json reply) {
  Outgoing item{shared_json(protocol::wire_message(std::move(reply), wire_form())), false, false};
  if (reply_slots_.empty()) return enqueue(std::move(item));
  if (reply_slots_.back().command) reply_slots_.push_back(ReplySlot{});
  reply_slots_.back().items.push_back(std::move(item));
}

template <class Stream>
void WsSessionOn<Stream>::flush_ready_replies() {
  while (!reply_slots_.empty() && !reply_slots_.front().command) {
    for (auto& item : reply_slots_.front().items) enqueue(std::move(item));
    reply_slots_.pop_front();
  }
}

template <class Stream>
template <class MakeAgain>
std::optional<typename WsSessionOn<Stream>::Found> WsSessionOn<Stream>::find_or_claim(
    const std::string& name, MakeAgain&& make_again) {
  if (claimed_ && claimed_->first == name) return std::move(claimed_->second);
  if (!claims_from_store(context_, name)) return find_mesh(context_, name);
  auto found = std::make_shared<Found>(
      protocol::make_error(protocol::error_code::internal, "the claim failed"));
  after_store_work([this, name, found] { *found = find_mesh(context_, name); },
                   [this, name, found, again = std::function<void()>(make_again())] {
                     claimed_.emplace(name, std::move(*found));
                     again();
                     claimed_.reset();
                   });
  return std::nullopt;
}

template <class Stream>
void WsSessionOn<Stream>::after_store_work(std::function<void()> work, std::function<void()> then) {
  awaiting_store_ = true;
  net::post(context_.claims, [self = self(), work = std::move(work),
                              then = std::move(then)]() mutable {
    try {
      work();
    } catch (...) {
      log_line("error: connection " + self->id_ + ": a request to the shared store failed");
    }
    net::post(self->ws_.get_executor(), [self, then = std::move(then)]() mutable {
      self->awaiting_store_ = false;
      if (!self->closed_) {
        try {
          then();
        } catch (const std::exception& e) {
          self->claimed_.reset();
          log_line("error: connection " + self->id_ + ": message failed: " + e.what());
          self->reply_error(protocol::error_code::internal, "the message could not be handled",
                            nullptr);
        }
      }
      self->read_next();
    });
  });
}

template <class Stream>
void WsSessionOn<Stream>::run_deferred() {
  if (!deferred_ || in_flight_ > 0 || closed_) return;
  auto next = std::move(deferred_);
  deferred_ = nullptr;
  try {
    next();
  } catch (const std::exception& e) {
    log_line("error: connection " + id_ + ": message failed: " + e.what());
    reply_error(protocol::error_code::internal, "the message could not be handled", nullptr);
  }
}

template <class Stream>
void WsSessionOn<Stream>::handle_ack(const protocol::AckRequest& ack) {
  // An ack of a mesh no longer open is late, not wrong: frames queued before a close may still
  // have arrived.
  if (!open_mesh_ || ack.mesh != open_mesh_->id()) return;
  if (!have_positions_ || ack.revision > frame_revision_) {
    reply_error(protocol::error_code::bad_argument,
                "revision: " + std::to_string(ack.revision) +
                    " is beyond the last frame sent on this connection (" +
                    (have_positions_ ? std::to_string(frame_revision_) : std::string("none")) + ")",
                nullptr);
    return;
  }
  acks_ = true;
  while (!unacked_.empty() && unacked_.front().revision <= ack.revision) unacked_.pop_front();
  maybe_request_full_state();
}

template <class Stream>
void WsSessionOn<Stream>::mark_positions_frame(Delivery& d) {
  for (auto it = d.items.rbegin(); it != d.items.rend(); ++it) {
    if (it->binary) {
      it->positions_frame = true;
      it->revision = d.revision;
      return;
    }
  }
}

template <class Stream>
void WsSessionOn<Stream>::record_written(const Outgoing& item) {
  // Only frames handed to the socket: a frame dropped from the queue is never acknowledged.
  // Before the first ack the client may never send one: keep only the newest few.
  if (!acks_ && unacked_.size() >= 8) unacked_.pop_front();
  unacked_.push_back(Unacked{item.revision, item.queued_at});
}

template <class Stream>
bool WsSessionOn<Stream>::lagging() const {
  const auto oldest = std::chrono::steady_clock::now() -
                      std::chrono::duration<double, std::milli>(context_.options.max_lag_ms);
  if (acks_ && !unacked_.empty() && unacked_.front().queued_at < oldest) return true;
  for (const auto& item : queue_) {
    if (item.droppable) return item.queued_at < oldest;
  }
  return false;
}

template <class Stream>
void WsSessionOn<Stream>::reply_error(std::string_view code, std::string message,
                                      const json& request_id) {
  reply_now(protocol::error_json(protocol::make_error(code, std::move(message)), request_id));
}

template <class Stream>
void WsSessionOn<Stream>::close_open_mesh() {
  if (open_mesh_) open_mesh_->unsubscribe(this);
  open_mesh_.reset();
  have_positions_ = false;
  need_full_state_ = false;
  full_state_requested_ = false;
  unacked_.clear();
  // Frames of the closed mesh still queued are not acknowledged (acks name the open mesh).
  for (auto& item : queue_) item.positions_frame = false;
}

template <class Stream>
void WsSessionOn<Stream>::on_delivery(Delivery d) {
  if (closed_) return;
  const bool about_open = d.mesh && d.mesh == open_mesh_;
  // Replies to commands first, each in its place among the replies decided at once.
  const std::size_t answers = std::min(d.answers, d.items.size());
  for (std::size_t i = 0; i < answers; ++i) {
    flush_ready_replies();
    enqueue(std::move(d.items[i]));
    if (!reply_slots_.empty() && reply_slots_.front().command) {
      reply_slots_.pop_front();
      --in_flight_;
    }
    flush_ready_replies();
  }
  if (answers > 0) {
    d.items.erase(d.items.begin(), d.items.begin() + static_cast<std::ptrdiff_t>(answers));
    if (in_flight_ == 0) in_flight_mesh_.reset();
  }
  switch (d.kind) {
    case Delivery::Kind::plain:
      for (auto& item : d.items) enqueue(std::move(item));
      break;
    case Delivery::Kind::opened:
      if (about_open) {
        have_positions_ = true;
        sent_revision_ = frame_revision_ = d.revision;
        need_full_state_ = full_state_requested_ = false;
        mark_positions_frame(d);
        for (auto& item : d.items) enqueue(std::move(item));
      } else if (d.completes_request && !d.items.empty()) {
        enqueue(std::move(d.items.front()));  // the reply; the mesh was closed meanwhile
      }
      break;
    case Delivery::Kind::change: {
      std::size_t droppable_bytes = 0;
      for (const auto& item : d.items) droppable_bytes += item.droppable ? item.data->size() : 0;
      bool send_droppable = about_open && have_positions_ && !need_full_state_;
      if (send_droppable && d.base_revision != d.revision && d.base_revision != sent_revision_) {
        need_full_state_ = true;  // a gap: never expected, but recover rather than corrupt
        send_droppable = false;
      }
      // Over the connection's queue bound or lag bound, or over the server's memory budget:
      // coalesce.
      if (send_droppable &&
          (queued_bytes_ + droppable_bytes > context_.options.max_send_queue_bytes ||
           droppable_bytes > context_.memory.available() || lagging())) {
        coalesce();
        send_droppable = false;
      }
      if (about_open && need_full_state_) context_.metrics.frames_coalesced.fetch_add(1);
      if (send_droppable) mark_positions_frame(d);
      for (auto& item : d.items) {
        if (!item.droppable || send_droppable) enqueue(std::move(item));
      }
      if (send_droppable) {
        // A COMPACT frame leaves the client's exact positions at its base (PROTOCOL.md 1.2).
        if (!d.compact) sent_revision_ = d.revision;
        frame_revision_ = d.revision;
      }
      break;
    }
    case Delivery::Kind::full_state:
      if (about_open) {
        have_positions_ = true;
        need_full_state_ = full_state_requested_ = false;
        sent_revision_ = frame_revision_ = d.revision;
        mark_positions_frame(d);
        for (auto& item : d.items) enqueue(std::move(item));
      }
      break;
    case Delivery::Kind::presence:
      if (!about_open) break;
      // Only the newest list matters: one still waiting (not being written) gives way.
      for (std::size_t i = writing_ ? 1 : 0; i < queue_.size();) {
        if (!queue_[i].presence) {
          ++i;
          continue;
        }
        const std::size_t size = queue_[i].data->size();
        queued_bytes_ -= size;
        queued_reply_bytes_ -= size;
        context_.memory.release(MemoryUse::send_queues, size);
        queue_.erase(queue_.begin() + static_cast<std::ptrdiff_t>(i));
      }
      for (auto& item : d.items) {
        item.presence = true;
        enqueue(std::move(item));
      }
      break;
    case Delivery::Kind::deleted:
      if (about_open) close_open_mesh();
      for (auto& item : d.items) enqueue(std::move(item));
      break;
  }
  if (d.completes_request) awaiting_reply_ = false;
  maybe_request_full_state();
  run_deferred();
  read_next();
}

template <class Stream>
void WsSessionOn<Stream>::enqueue(Outgoing item) {
  item.queued_at = std::chrono::steady_clock::now();
  queued_bytes_ += item.data->size();
  context_.memory.add(MemoryUse::send_queues, item.data->size());
  if (!item.droppable) queued_reply_bytes_ += item.data->size();
  queue_.push_back(std::move(item));
  write_next();
}

template <class Stream>
void WsSessionOn<Stream>::coalesce() {
  need_full_state_ = true;
  // The front item may be being written: it stays.
  const std::size_t keep = writing_ ? 1 : 0;
  std::deque<Outgoing> kept;
  for (std::size_t i = 0; i < queue_.size(); ++i) {
    if (i < keep || !queue_[i].droppable) {
      kept.push_back(std::move(queue_[i]));
    } else {
      queued_bytes_ -= queue_[i].data->size();
      context_.memory.release(MemoryUse::send_queues, queue_[i].data->size());
      context_.metrics.frames_coalesced.fetch_add(queue_[i].binary ? 1 : 0);
    }
  }
  queue_ = std::move(kept);
}

template <class Stream>
void WsSessionOn<Stream>::maybe_request_full_state() {
  if (!need_full_state_ || full_state_requested_ || !open_mesh_ || closed_) return;
  for (const auto& item : queue_) {
    if (item.droppable) return;  // the socket is still busy with position data
  }
  // A client that acknowledges gets its state once it has applied every frame it was sent:
  // sooner, the state would wait behind them in its own buffers.
  if (acks_ && !unacked_.empty()) return;
  full_state_requested_ = true;
  open_mesh_->request_full_state(self());
}

template <class Stream>
void WsSessionOn<Stream>::write_next() {
  if (writing_ || queue_.empty() || closed_) return;
  writing_ = true;
  const Outgoing& item = queue_.front();
  if (item.positions_frame) record_written(item);
  ws_.binary(item.binary);
  ws_.async_write(
      net::buffer(*item.data),
      [self = self()](beast::error_code ec, std::size_t bytes) { self->on_write(ec, bytes); });
}

template <class Stream>
void WsSessionOn<Stream>::on_write(beast::error_code ec, std::size_t bytes) {
  writing_ = false;
  if (ec) {
    fail("write: " + ec.message());
    return;
  }
  context_.metrics.bytes_sent.fetch_add(bytes);
  const Outgoing& done = queue_.front();
  queued_bytes_ -= done.data->size();
  context_.memory.release(MemoryUse::send_queues, done.data->size());
  if (!done.droppable) queued_reply_bytes_ -= done.data->size();
  queue_.pop_front();
  write_next();
  maybe_request_full_state();
  read_next();
}

template <class Stream>
void WsSessionOn<Stream>::fail(const std::string& why) {
  if (closed_) return;
  closed_ = true;
  close_reason_ = why;
  beast::error_code ignored;
  lowest().socket().close(ignored);
}

template class WsSessionOn<PlainStream>;
template class WsSessionOn<TlsStream>;

}  // namespace deformd::server
