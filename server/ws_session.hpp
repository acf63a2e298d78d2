#pragma once
// One WebSocket connection (PROTOCOL.md section 1): reads requests one at a time, keeps a
// bounded send queue, and coalesces position updates to a full state when the client is slow.

#include <atomic>
#include <cstddef>
#include <cstdint>
#include <deque>
#include <memory>
#include <mutex>
#include <optional>
#include <string>

#include <boost/asio/ip/tcp.hpp>
#include <boost/asio/strand.hpp>
#include <boost/beast/core.hpp>
#include <boost/beast/http.hpp>
#include <boost/beast/ssl.hpp>
#include <boost/beast/websocket.hpp>
#include <boost/beast/websocket/ssl.hpp>
#include <nlohmann/json.hpp>

#include "protocol/client_message.hpp"
#include "protocol/server_messages.hpp"
#include "protocol/wire_form.hpp"
#include "server/context.hpp"

namespace deformd::server {

/// What the upgrade request established about its client.
struct WsAccess {
  Role role = Role::none;  ///< read: may list, open and watch; edit: may also send commands
  std::string token;       ///< the token it presented ("" when none): rechecked on reload
  bool select_subprotocol = false;  ///< it offered "deformd": the answer selects it
};

/// A WebSocket connection as the meshes see it (whatever its transport).
class WsSession : public Closable, public std::enable_shared_from_this<WsSession> {
 public:
  WsSession(std::string id, Role role) : id_(std::move(id)), role_(role) {}
  /// Thread-safe: queues what a mesh sends this session.
  virtual void deliver(Delivery delivery) = 0;
  /// Closes the connection with 1012 (service restart), reason "mesh moved": its mesh is served
  /// by another instance now, which a reconnect through the proxy reaches.
  virtual void close_moved() = 0;
  const std::string& session_id() const { return id_; }
  /// The shapes of the JSON it is sent: its protocol version's (v1 until its hello asks for 2).
  /// Thread-safe.
  protocol::WireForm wire_form() const { return form_.load(std::memory_order_acquire); }
  /// What a presence push (PROTOCOL.md 1.3) shows of it: id, hello's name, role. Thread-safe.
  protocol::PresenceSession presence_entry() const;
  /// Its hello asked for presence pushes. Thread-safe.
  bool wants_presence() const { return presence_.load(std::memory_order_acquire); }
  /// Its hello asked for COMPACT frames during gestures (PROTOCOL.md 1.2). Thread-safe.
  bool wants_compact() const { return compact_.load(std::memory_order_acquire); }

 protected:
  /// Records what a hello set (thread-safe); true when the name changed.
  bool set_name(const std::optional<std::string>& name);

  const std::string id_;
  const Role role_;
  std::atomic<protocol::WireForm> form_{protocol::WireForm::v1};
  std::atomic<bool> presence_{false};
  std::atomic<bool> compact_{false};

 private:
  mutable std::mutex name_mutex_;
  std::optional<std::string> name_;  // guarded by name_mutex_
};

/// One WebSocket connection over `Stream` (PlainStream or TlsStream, as HttpSession).
template <class Stream>
class WsSessionOn : public WsSession {
 public:
  /// url_mesh: the mesh named by /ws?mesh=ID, if any (already validated).
  /// slot: the connection's count, handed over by the HTTP session it upgrades.
  /// stream: the upgraded connection (TLS: its handshake done).
  WsSessionOn(ServerContext& context, ConnectionSlot slot, Stream stream,
              std::optional<std::string> url_mesh, std::string peer, WsAccess access);
  ~WsSessionOn() override;

  /// Accepts the upgrade request and starts reading.
  void start(boost::beast::http::request<boost::beast::http::string_body> upgrade);
  void deliver(Delivery delivery) override;
  void close_for_shutdown(bool hard) override;
  void close_moved() override;
  /// Closes the connection (policy violation) when its token no longer has the role it had.
  void recheck_access() override;

 private:
  std::shared_ptr<WsSessionOn> self() {
    return std::static_pointer_cast<WsSessionOn>(shared_from_this());
  }
  boost::beast::tcp_stream& lowest() { return boost::beast::get_lowest_layer(ws_); }

  void read_next();
  using Found = protocol::Result<std::shared_ptr<MeshEntry>>;
  /// find_mesh for a request of this connection: at once when no claim is needed; otherwise
  /// the claim runs on the claims thread (no message is read meanwhile), then `again` runs on
  /// this connection's strand and this gives the claim's result. nullopt: the claim started.
  /// `make_again()` gives `again`; it is called only when a claim starts.
  template <class MakeAgain>
  std::optional<Found> find_or_claim(const std::string& name, MakeAgain&& make_again);
  /// Runs `work` (a round trip to the shared store) on the claims thread, then `then` on this
  /// connection's strand; no message is read in between, so replies keep their order.
  void after_store_work(std::function<void()> work, std::function<void()> then);
  void on_read(boost::beast::error_code ec, std::size_t bytes);
  void handle_message(std::string_view text);
  void handle_session_request(const protocol::SessionRequest& request);
  void handle_command(protocol::CommandMessage message,
                      std::chrono::steady_clock::time_point received);
  /// Sends `reply` after the replies of every earlier request (at once when none waits).
  void reply_now(nlohmann::json reply);
  /// Queues what waits behind the oldest command's reply once nothing earlier waits.
  void flush_ready_replies();
  /// Runs the message that waited for the commands in flight to be answered.
  void run_deferred();
  /// True when a queued position frame or update is older than --max-lag-ms.
  bool lagging() const;
  void reply_error(std::string_view code, std::string message, const nlohmann::json& request_id);
  void close_open_mesh();

  void on_delivery(Delivery delivery);
  void enqueue(Outgoing item);
  void coalesce();
  void maybe_request_full_state();
  void write_next();
  void on_write(boost::beast::error_code ec, std::size_t bytes);
  bool replies_backlogged() const;
  void fail(const std::string& why);

  ServerContext& context_;
  ConnectionSlot slot_;
  boost::beast::websocket::stream<Stream> ws_;
  const std::optional<std::string> url_mesh_;
  const std::string peer_;
  const WsAccess access_;

  boost::beast::flat_buffer buffer_;
  std::string message_;  // the text message being read
  bool message_oversize_ = false;
  bool reading_ = false;
  bool awaiting_reply_ = false;  // an open went to a mesh; read the next after its reply
  // Requests answered in order: one slot per request whose reply cannot go out yet. A command
  // slot waits for its mesh; a ready slot holds a reply decided at once behind earlier ones.
  struct ReplySlot {
    bool command = false;
    std::vector<Outgoing> items;  // ready slots
  };
  std::deque<ReplySlot> reply_slots_;
  std::size_t in_flight_ = 0;                  // command slots (--max-inflight-commands)
  std::shared_ptr<MeshEntry> in_flight_mesh_;  // the mesh they went to
  // A message that must wait until in_flight_ is 0 (an open, a command to another mesh):
  // reading stops until it ran.
  std::function<void()> deferred_;
  // after_store_work runs (a claim, a list): reading stops until it ends.
  bool awaiting_store_ = false;
  std::optional<std::pair<std::string, Found>> claimed_;  // a claim's result, for `again`
  bool closed_ = false;
  bool accepted_ = false;
  std::string close_reason_;

  std::deque<Outgoing> queue_;
  std::size_t queued_bytes_ = 0;
  std::size_t queued_reply_bytes_ = 0;  // non-droppable bytes queued
  bool writing_ = false;

  std::shared_ptr<MeshEntry> open_mesh_;
  bool have_positions_ = false;  // the client has the open mesh's positions
  // Revision of the exact positions the queue brings it to: a COMPACT frame's base must be it.
  std::uint64_t sent_revision_ = 0;
  std::uint64_t frame_revision_ = 0;  // of its newest position frame, COMPACT ones included
  bool need_full_state_ = false;      // position frames were dropped
  bool full_state_requested_ = false;
  // Acknowledgements (PROTOCOL.md 1.2): from the first `ack` on, the frames sent and not yet
  // acknowledged count toward the lag bound, wherever they wait (the client's buffers too).
  struct Unacked {
    std::uint64_t revision = 0;
    std::chrono::steady_clock::time_point queued_at;
  };
  /// Marks the frame of `d` that carries positions (its last binary item) for record_written.
  void mark_positions_frame(Delivery& d);
  void record_written(const Outgoing& item);
  void handle_ack(const protocol::AckRequest& ack);
  bool acks_ = false;
  std::deque<Unacked> unacked_;  // oldest first; at most a few before the first ack
};

}  // namespace deformd::server
