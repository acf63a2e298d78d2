#pragma once
// One headless WebSocket client of `deformd load`: opens a mesh (PROTOCOL.md 1.1), keeps its
// positions from the binary frames it receives (1.2, section 2), and, unless it is a watcher,
// sends edit commands open-loop at a fixed rate and times each one.

#include <atomic>
#include <chrono>
#include <cstddef>
#include <cstdint>
#include <deque>
#include <future>
#include <map>
#include <memory>
#include <optional>
#include <string>
#include <unordered_map>
#include <vector>

#include <boost/asio/io_context.hpp>
#include <boost/asio/ip/tcp.hpp>
#include <boost/asio/steady_timer.hpp>
#include <boost/asio/strand.hpp>
#include <boost/beast/core.hpp>
#include <boost/beast/websocket.hpp>
#include <nlohmann/json.hpp>

#include "load/edit_script.hpp"
#include "load/load_options.hpp"
#include "protocol/frames.hpp"

namespace deformd::load {

using Clock = std::chrono::steady_clock;

/// Commands a client may have unanswered (no reply, or no frame at its revision yet): a tick
/// beyond it sends nothing and counts as throttled, so a stalled server cannot make the tool's
/// memory grow without bound.
inline constexpr std::size_t max_unanswered_commands = 1000;
/// Error messages a client keeps (every error is counted by kind).
inline constexpr std::size_t max_error_samples = 5;

/// The value of the top-level member `key` of the JSON object `text` when it is a string
/// without escapes, found by scanning (nothing is converted or allocated). nullopt when the
/// member is missing or not such a string, or `text` is not an object as far as the scan goes
/// (it does not validate what it skips: a full parse does that).
std::optional<std::string_view> top_level_string(std::string_view text, std::string_view key);

/// What is wrong with a frame for a replica: kind "gap" (a DELTA whose base is not the
/// replica's revision) or "frame" (another mesh, a size that does not fit, a DELTA before any
/// POSITIONS, a revision going back).
struct FrameProblem {
  std::string kind;
  std::string message;
};

/// A client's copy of one mesh's positions: the last POSITIONS frame with every later DELTA
/// applied in order (PROTOCOL.md 1.2), and over them the newest COMPACT frame, if one came
/// after them.
class MeshReplica {
 public:
  explicit MeshReplica(std::string mesh) : mesh_(std::move(mesh)) {}

  /// Applies a decoded frame: POSITIONS replaces the positions (its revision not below the
  /// replica's); DELTA needs base_revision == exact_revision() and the replica's vertex count;
  /// COMPACT the same, and shows its offsets from those exact positions; TRIANGLES changes
  /// nothing (its vertex count must match the positions' once there are any). On a problem the
  /// replica stays as it was.
  std::optional<FrameProblem> apply(const protocol::DecodedFrame& frame);

  bool has_positions() const { return has_positions_; }
  /// The revision of the newest frame applied (a COMPACT one included).
  std::uint64_t revision() const { return revision_; }
  /// The revision of the exact positions (of the last POSITIONS or DELTA).
  std::uint64_t exact_revision() const { return approximate_ ? exact_revision_ : revision_; }
  /// positions() are exact: no COMPACT frame since the last POSITIONS or DELTA.
  bool exact() const { return !approximate_; }
  const std::vector<float>& positions() const { return positions_; }
  const std::string& mesh() const { return mesh_; }

 private:
  std::string mesh_;
  std::vector<float> positions_;
  std::uint64_t revision_ = 0;
  bool has_positions_ = false;
  bool approximate_ = false;  ///< positions_ came from a COMPACT frame over exact_
  std::vector<float> exact_;  ///< while approximate_: the exact positions
  std::uint64_t exact_revision_ = 0;
};

struct ClientConfig {
  std::size_t index = 0;  ///< sending clients 0..N-1 (EditScript's i), then the watchers
  bool watcher = false;   ///< only receives
  EditKind edit = EditKind::drag;
  std::string mesh;
  ServerUrl url;
  std::string token;  ///< Authorization: Bearer on the upgrade ("" none)
  double rate_hz = default_rate_hz;
  /// Acknowledges the frames it applies (PROTOCOL.md 1.2): {"op":"ack","mesh":M,"revision":R}
  /// at most every ack_interval_ms, and that long after the last frame at the latest.
  bool ack = false;
  double ack_interval_ms = default_ack_interval_ms;
  /// Its hello asks for COMPACT frames during gestures (PROTOCOL.md 1.2).
  bool compact = false;
  /// The largest message accepted: METADATA and STATE list every control point, POSITIONS is
  /// 12 bytes a vertex.
  std::size_t read_message_max = std::size_t{64} << 20;
};

/// What a client saw, taken once at the end of the run (LoadClient::result()).
struct ClientResult {
  std::size_t index = 0;
  bool watcher = false;
  std::string mesh;
  bool opened = false;          ///< it received its mesh (METADATA, TRIANGLES, POSITIONS)
  bool connected = false;       ///< its connection was up when the result was taken
  std::uint64_t commands = 0;   ///< commands sent
  std::uint64_t busy = 0;       ///< replies with error code busy
  std::uint64_t errors = 0;     ///< every other error (error_kinds adds up to it)
  std::uint64_t throttled = 0;  ///< ticks with max_unanswered_commands unanswered: not sent
  std::uint64_t late = 0;       ///< ticks skipped: the client's thread fell over 100 ms behind
  std::map<std::string, std::uint64_t> error_kinds;  ///< "gap", "dropped", "reply bad_argument"..
  std::vector<std::string> error_samples;            ///< the first max_error_samples messages
  std::vector<double> latencies_ms;  ///< per command: sent to the first frame at its revision
  std::vector<double> sent_s;  ///< per latencies_ms entry: when it was sent, s after the start
  std::uint64_t frames = 0;    ///< binary frames received since start_sending()
  std::uint64_t bytes = 0;     ///< message bytes (text and binary) since start_sending()
  bool has_positions = false;
  std::uint64_t revision = 0;
  std::vector<float> positions;
};

/// One WebSocket connection to `/ws?mesh=ID`. Everything runs on the client's strand of the
/// io_context it is given (which other threads run); the public functions may be called from
/// any thread. Life cycle: start() -> phase() becomes ready (or failed) -> start_sending() ->
/// sending_done() and unsettled() == 0 -> result() -> close().
///
/// Latency of a command: from the moment it is queued for sending (its tick) to the arrival of
/// the first binary frame whose revision is at least the revision in its reply. Replies with an
/// error are not timed: code busy counts in busy, others in errors. Also errors: a gap, a
/// malformed message or frame, the connection dropping, and (counted by result()) commands
/// still without reply or frame.
class LoadClient : public std::enable_shared_from_this<LoadClient> {
 public:
  enum class Phase { connecting, opening, ready, failed };

  LoadClient(boost::asio::io_context& io, ClientConfig config);

  /// Connects, upgrades, sends open and waits for METADATA, TRIANGLES and POSITIONS.
  void start();

  /// Counts frames and bytes from now on and, for a ready sending client, sends one command at
  /// begin, begin + 1/rate, ... while before `end` (the script's time counts from begin) (a late
  /// tick sends at once; more than 100 ms behind, the schedule restarts from now and the ticks
  /// skipped count as late).
  void start_sending(Clock::time_point begin, Clock::time_point end);

  /// Fails a client that has not received its mesh yet (open timed out): error kind "open".
  void fail_unless_ready(std::string reason);

  /// The client's results; counts every command still unanswered as an error ("no_reply", or
  /// "no_frame" for a reply whose frame did not come). Call once, after the sending ended.
  std::future<ClientResult> result();

  /// Closes the connection (close code 1000); closed() once done.
  void close();

  const ClientConfig& config() const { return config_; }
  Phase phase() const { return phase_.load(); }
  /// No more commands will be sent (the end passed, a watcher, or failed).
  bool sending_done() const { return sending_done_.load(); }
  /// Commands without their reply, or their frame, yet.
  std::size_t unsettled() const { return unsettled_.load(); }
  /// The replica's revision.
  std::uint64_t revision() const { return revision_.load(); }
  /// The replica's positions are exact (no COMPACT frame waits for its settling frame).
  bool exact() const { return exact_.load(); }
  bool closed() const { return closed_.load(); }

 private:
  using Stream = boost::beast::websocket::stream<boost::beast::tcp_stream>;

  void on_resolved(boost::beast::error_code ec,
                   const boost::asio::ip::tcp::resolver::results_type& results);
  void on_connected(boost::beast::error_code ec);
  void on_handshake(boost::beast::error_code ec);
  void read_next();
  void on_read(boost::beast::error_code ec, std::size_t bytes);
  void on_text(std::string_view text);
  void on_binary(std::string_view bytes);
  void on_command_reply(std::uint64_t id, const nlohmann::json& reply);
  void on_open_reply(const nlohmann::json& reply);
  void on_metadata(const nlohmann::json& metadata);
  void maybe_ready();
  void settle(Clock::time_point now);
  void send(std::string text);
  void write_next();
  void schedule_tick();
  void on_tick();
  /// Acknowledges the replica's revision now when the interval has passed, else arms ack_timer_.
  void acknowledge(Clock::time_point now);
  void send_ack(Clock::time_point now);
  void error(const std::string& kind, const std::string& message);
  void fail(const std::string& kind, const std::string& message);
  void publish();

  ClientConfig config_;
  boost::asio::strand<boost::asio::io_context::executor_type> strand_;
  boost::asio::ip::tcp::resolver resolver_;
  Stream ws_;
  boost::asio::steady_timer timer_;
  boost::asio::steady_timer ack_timer_;
  bool ack_timer_armed_ = false;
  std::uint64_t acked_revision_ = 0;
  Clock::time_point last_ack_{};
  boost::beast::websocket::response_type upgrade_response_;
  boost::beast::flat_buffer buffer_;
  std::deque<std::string> outbox_;
  bool writing_ = false;
  bool closing_ = false;

  MeshReplica replica_;
  bool metadata_seen_ = false;
  bool triangles_seen_ = false;
  std::optional<EditScript> script_;

  // Sending.
  bool counting_ = false;
  Clock::time_point begin_{};
  Clock::time_point end_{};
  Clock::time_point next_{};
  std::uint64_t sequence_ = 0;
  std::unordered_map<std::uint64_t, Clock::time_point> pending_;  ///< id -> sent, no reply yet
  /// Replied commands waiting for a frame at their revision, by revision (ascending).
  std::deque<std::pair<std::uint64_t, Clock::time_point>> awaiting_;

  ClientResult result_;

  std::atomic<Phase> phase_{Phase::connecting};
  std::atomic<bool> sending_done_{false};
  std::atomic<std::size_t> unsettled_{0};
  std::atomic<std::uint64_t> revision_{0};
  std::atomic<bool> exact_{true};
  std::atomic<bool> closed_{false};
};

}  // namespace deformd::load
