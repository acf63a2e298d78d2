#include "load/load_client.hpp"

#include <algorithm>
#include <utility>

#include <boost/asio/connect.hpp>
#include <boost/asio/post.hpp>

namespace deformd::load {
namespace {

namespace net = boost::asio;
namespace beast = boost::beast;
namespace websocket = beast::websocket;
using nlohmann::json;

/// Request ids: client i's k-th command is i * id_stride + k (unique in the run, exact in JSON).
constexpr std::uint64_t id_stride = 1'000'000'000;

/// A string field of `object`, "" when missing or not a string.
std::string string_field(const json& object, const char* name) {
  const auto it = object.find(name);
  return it != object.end() && it->is_string() ? it->get<std::string>() : std::string();
}

/// True when `object` has the member `name` and it is the JSON literal true.
bool is_true(const json& object, const char* name) {
  const auto it = object.find(name);
  return it != object.end() && it->is_boolean() && it->get<bool>();
}

/// "CODE: message" of a reply's error object.
std::string error_text(const json& reply) {
  const auto it = reply.find("error");
  if (it == reply.end() || !it->is_object()) return "an error without an error object";
  const std::string code = string_field(*it, "code");
  const std::string message = string_field(*it, "message");
  return (code.empty() ? std::string("(no code)") : code) +
         (message.empty() ? std::string() : ": " + message);
}

/// The end of the JSON string starting at text[at] == '"' (the index after its closing quote),
/// and whether it holds an escape; npos when it does not end.
std::size_t string_end(std::string_view text, std::size_t at, bool& escaped) {
  escaped = false;
  for (std::size_t i = at + 1; i < text.size(); ++i) {
    if (text[i] == '\\') {
      escaped = true;
      ++i;
    } else if (text[i] == '"') {
      return i + 1;
    }
  }
  return std::string_view::npos;
}

bool is_blank(char c) {
  return c == ' ' || c == '\t' || c == '\n' || c == '\r';
}

}  // namespace

std::optional<std::string_view> top_level_string(std::string_view text, std::string_view key) {
  std::size_t at = 0;
  const auto skip_blanks = [&] {
    while (at < text.size() && is_blank(text[at])) ++at;
  };
  skip_blanks();
  if (at >= text.size() || text[at] != '{') return std::nullopt;
  ++at;
  for (;;) {
    skip_blanks();
    if (at >= text.size() || text[at] != '"') return std::nullopt;  // '}' too: not found
    bool key_escaped = false;
    const std::size_t key_end = string_end(text, at, key_escaped);
    if (key_end == std::string_view::npos) return std::nullopt;
    const std::string_view name = text.substr(at + 1, key_end - at - 2);
    at = key_end;
    skip_blanks();
    if (at >= text.size() || text[at] != ':') return std::nullopt;
    ++at;
    skip_blanks();
    if (at >= text.size()) return std::nullopt;
    if (text[at] == '"') {
      bool escaped = false;
      const std::size_t end = string_end(text, at, escaped);
      if (end == std::string_view::npos) return std::nullopt;
      if (!key_escaped && name == key) {
        if (escaped) return std::nullopt;
        return text.substr(at + 1, end - at - 2);
      }
      at = end;
    } else {
      if (!key_escaped && name == key) return std::nullopt;  // not a string
      // Skip a number, literal, object or array (strings in it included).
      std::size_t depth = 0;
      while (at < text.size()) {
        const char c = text[at];
        if (c == '"') {
          bool escaped = false;
          at = string_end(text, at, escaped);
          if (at == std::string_view::npos) return std::nullopt;
          continue;
        }
        if (c == '{' || c == '[') {
          ++depth;
        } else if (c == '}' || c == ']') {
          if (depth == 0) break;
          --depth;
        } else if (c == ',' && depth == 0) {
          break;
        }
        ++at;
      }
    }
    skip_blanks();
    if (at >= text.size() || text[at] != ',') return std::nullopt;  // '}': the end
    ++at;
  }
}

std::optional<FrameProblem> MeshReplica::apply(const protocol::DecodedFrame& frame) {
  if (frame.mesh != mesh_) {
    return FrameProblem{"frame", "a frame of mesh " + frame.mesh + " on a connection to " + mesh_};
  }
  switch (frame.type) {
    case protocol::FrameType::triangles:
      if (has_positions_ && positions_.size() != 3 * std::size_t{frame.vertex_count}) {
        return FrameProblem{"frame", "TRIANGLES of " + std::to_string(frame.vertex_count) +
                                         " vertices, the positions have " +
                                         std::to_string(positions_.size() / 3)};
      }
      return std::nullopt;
    case protocol::FrameType::positions:
      if (has_positions_ && frame.revision < revision_) {
        return FrameProblem{"frame", "POSITIONS at revision " + std::to_string(frame.revision) +
                                         " after revision " + std::to_string(revision_)};
      }
      positions_ = frame.positions;
      revision_ = frame.revision;
      has_positions_ = true;
      approximate_ = false;
      return std::nullopt;
    case protocol::FrameType::delta:
    case protocol::FrameType::compact: {
      const char* type = frame.type == protocol::FrameType::delta ? "DELTA" : "COMPACT";
      if (!has_positions_)
        return FrameProblem{"frame", std::string("a ") + type + " before any POSITIONS"};
      if (frame.base_revision != exact_revision()) {
        return FrameProblem{"gap", type + (" " + std::to_string(frame.base_revision)) + " -> " +
                                       std::to_string(frame.revision) + " at exact revision " +
                                       std::to_string(exact_revision())};
      }
      if (positions_.size() != 3 * std::size_t{frame.vertex_count}) {
        return FrameProblem{"frame", type + (" of a " + std::to_string(frame.vertex_count)) +
                                         "-vertex mesh, the positions have " +
                                         std::to_string(positions_.size() / 3)};
      }
      if (frame.type == protocol::FrameType::compact) {
        if (!approximate_) {
          exact_ = positions_;
          exact_revision_ = revision_;
        }
        if (!protocol::apply_compact(frame, exact_, positions_)) {
          return FrameProblem{"frame", "a COMPACT frame whose positions are not finite"};
        }
        approximate_ = true;
        revision_ = frame.revision;
        return std::nullopt;
      }
      if (approximate_) {
        positions_.swap(exact_);
        approximate_ = false;
      }
      // decode_frame checked: ids ascending, each < vertex_count, 3 floats each.
      for (std::size_t k = 0; k < frame.indices.size(); ++k) {
        const std::size_t at = 3 * std::size_t{frame.indices[k]};
        for (std::size_t c = 0; c < 3; ++c) positions_[at + c] = frame.positions[3 * k + c];
      }
      revision_ = frame.revision;
      return std::nullopt;
    }
  }
  return FrameProblem{"frame", "an unknown frame type"};
}

LoadClient::LoadClient(net::io_context& io, ClientConfig config)
    : config_(std::move(config)),
      strand_(net::make_strand(io)),
      resolver_(strand_),
      ws_(strand_),
      timer_(strand_),
      ack_timer_(strand_),
      replica_(config_.mesh) {
  result_.index = config_.index;
  result_.watcher = config_.watcher;
  result_.mesh = config_.mesh;
  if (config_.watcher) sending_done_ = true;
}

void LoadClient::start() {
  net::post(strand_, [self = shared_from_this()] {
    self->resolver_.async_resolve(
        self->config_.url.host, std::to_string(self->config_.url.port),
        [self](beast::error_code ec, const net::ip::tcp::resolver::results_type& results) {
          self->on_resolved(ec, results);
        });
  });
}

void LoadClient::on_resolved(beast::error_code ec,
                             const net::ip::tcp::resolver::results_type& results) {
  if (closing_) return;
  if (ec) return fail("connect", "cannot resolve " + config_.url.host + ": " + ec.message());
  auto& stream = beast::get_lowest_layer(ws_);
  stream.expires_after(std::chrono::seconds(10));
  stream.async_connect(
      results, [self = shared_from_this()](beast::error_code ec, const net::ip::tcp::endpoint&) {
        self->on_connected(ec);
      });
}

void LoadClient::on_connected(beast::error_code ec) {
  if (closing_) return;
  if (ec) {
    return fail("connect", "cannot connect to " + config_.url.host_header() + ": " + ec.message());
  }
  auto& stream = beast::get_lowest_layer(ws_);
  stream.socket().set_option(net::ip::tcp::no_delay(true), ec);
  // From here the WebSocket's own timeouts apply (the handshake's; no idle limit: the server
  // pings, Beast answers).
  stream.expires_never();
  ws_.set_option(websocket::stream_base::timeout::suggested(beast::role_type::client));
  ws_.read_message_max(config_.read_message_max);
  ws_.set_option(
      websocket::stream_base::decorator([token = config_.token](websocket::request_type& req) {
        req.set(beast::http::field::user_agent, "deformd-load");
        if (!token.empty()) req.set(beast::http::field::authorization, "Bearer " + token);
      }));
  ws_.async_handshake(
      upgrade_response_, config_.url.host_header(), config_.url.ws_target + "?mesh=" + config_.mesh,
      [self = shared_from_this()](beast::error_code ec) { self->on_handshake(ec); });
}

void LoadClient::on_handshake(beast::error_code ec) {
  if (closing_) return;
  if (ec) {
    std::string why = "WebSocket upgrade refused: " + ec.message();
    if (upgrade_response_.result_int() != 0) {
      why += " (HTTP " + std::to_string(upgrade_response_.result_int());
      const auto parsed = json::parse(upgrade_response_.body(), nullptr, false);
      if (parsed.is_object()) why += " " + error_text(parsed);
      why += ")";
      if (upgrade_response_.result_int() == 503) {
        why +=
            "; more connections from one address need the server's "
            "--max-connections-per-address (and --max-connections) raised";
      }
    }
    return fail("connect", why);
  }
  phase_ = Phase::opening;
  read_next();
  // Version 2 (PROTOCOL.md section 0): "type" on every message, "point" for control points.
  json hello{{"op", "hello"}, {"version", 2}, {"id", "hello"}};
  if (config_.compact) hello["compact"] = true;
  send(hello.dump());
  send(json{{"op", "open"}, {"mesh", config_.mesh}, {"id", "open"}}.dump());
}

void LoadClient::read_next() {
  ws_.async_read(buffer_, [self = shared_from_this()](beast::error_code ec, std::size_t bytes) {
    self->on_read(ec, bytes);
  });
}

void LoadClient::on_read(beast::error_code ec, std::size_t bytes) {
  if (ec) {
    if (closing_) {
      closed_ = true;
      return;
    }
    if (phase_ == Phase::failed) return;  // fail() closed the socket: already counted
    std::string why = ec.message();
    if (ec == websocket::error::closed) {
      why =
          "closed by the server (code " + std::to_string(ws_.reason().code) +
          (ws_.reason().reason.empty() ? std::string() : ": " + std::string(ws_.reason().reason)) +
          ")";
    }
    return fail("dropped", "connection lost: " + why);
  }
  if (counting_) result_.bytes += bytes;
  const auto data = buffer_.cdata();
  const std::string_view message(static_cast<const char*>(data.data()), data.size());
  try {
    if (ws_.got_binary()) {
      on_binary(message);
    } else {
      on_text(message);
    }
  } catch (const std::exception& e) {
    // Nothing a server sends may end the tool: what was not foreseen is a malformed message.
    error("malformed", std::string("a message the client could not handle: ") + e.what());
  }
  buffer_.consume(buffer_.size());
  publish();
  if (phase_ != Phase::failed) read_next();
}

void LoadClient::on_text(std::string_view text) {
  // Updates (every other client's commands: most messages) need nothing: no parse.
  if (top_level_string(text, "type") == std::optional<std::string_view>("update")) return;
  const json message = json::parse(text, nullptr, false);
  if (message.is_discarded() || !message.is_object()) {
    return error("malformed", "a text message that is not a JSON object");
  }
  const auto id = message.find("id");
  if (id != message.end() && id->is_number_unsigned()) {
    return on_command_reply(id->get<std::uint64_t>(), message);
  }
  if (id != message.end() && *id == "open") return on_open_reply(message);
  if (id != message.end() && *id == "hello") {
    if (message.contains("error")) return fail("open", "hello: " + error_text(message));
    return;
  }
  if (message.contains("error")) {
    return error("reply", "an error for no command of ours: " + error_text(message));
  }
  const std::string type = string_field(message, "type");
  if (type == "metadata") return on_metadata(message);
  if (type == "mesh_state") {
    const std::string state = string_field(message, "state");
    if (state == "failed" || state == "deleted") {
      return fail("open", "mesh " + config_.mesh + " " + state +
                              (message.contains("error") ? ": " + error_text(message) : ""));
    }
    return;
  }
  if (type == "state" && string_field(message, "mesh") != config_.mesh) {
    return error("malformed", "a STATE of mesh " + string_field(message, "mesh"));
  }
  // update, state (its POSITIONS frame follows) and messages of later versions: nothing to do.
}

void LoadClient::on_open_reply(const json& reply) {
  if (reply.contains("error") || !is_true(reply, "ok")) {
    return fail("open", "open " + config_.mesh + ": " + error_text(reply));
  }
  // "ready": METADATA and the frames follow; "precomputing": mesh_state ready first.
}

void LoadClient::on_metadata(const json& metadata) {
  if (string_field(metadata, "mesh") != config_.mesh) {
    return error("malformed", "METADATA of mesh " + string_field(metadata, "mesh"));
  }
  metadata_seen_ = true;
  if (config_.watcher || script_) return;
  try {
    script_.emplace(config_.edit, config_.index, geometry_from_metadata(metadata));
  } catch (const std::exception& e) {
    error("open", std::string("cannot make commands for mesh ") + config_.mesh + ": " + e.what());
  }
}

void LoadClient::on_binary(std::string_view bytes) {
  const auto decoded = protocol::decode_frame(bytes);
  if (!decoded.ok()) return error("malformed", "a malformed frame: " + decoded.error().message);
  const protocol::DecodedFrame& frame = decoded.value();
  if (counting_) ++result_.frames;
  if (const auto problem = replica_.apply(frame)) return error(problem->kind, problem->message);
  if (frame.type == protocol::FrameType::triangles) triangles_seen_ = true;
  const auto now = Clock::now();
  if (config_.ack && frame.type != protocol::FrameType::triangles) acknowledge(now);
  settle(now);
  maybe_ready();
}

void LoadClient::acknowledge(Clock::time_point now) {
  if (replica_.revision() <= acked_revision_ && last_ack_ != Clock::time_point{}) return;
  const auto interval = std::chrono::duration_cast<Clock::duration>(
      std::chrono::duration<double, std::milli>(config_.ack_interval_ms));
  if (now - last_ack_ >= interval) return send_ack(now);
  if (ack_timer_armed_) return;
  ack_timer_armed_ = true;
  ack_timer_.expires_at(last_ack_ + interval);
  ack_timer_.async_wait([self = shared_from_this()](beast::error_code ec) {
    self->ack_timer_armed_ = false;
    if (ec || self->closing_ || self->phase_ == Phase::failed) return;
    self->send_ack(Clock::now());
  });
}

void LoadClient::send_ack(Clock::time_point now) {
  last_ack_ = now;
  acked_revision_ = replica_.revision();
  send(json{{"op", "ack"}, {"mesh", config_.mesh}, {"revision", acked_revision_}}.dump());
}

void LoadClient::maybe_ready() {
  if (phase_ == Phase::opening && metadata_seen_ && triangles_seen_ && replica_.has_positions()) {
    phase_ = Phase::ready;
  }
}

void LoadClient::settle(Clock::time_point now) {
  while (!awaiting_.empty() && awaiting_.front().first <= replica_.revision()) {
    result_.latencies_ms.push_back(
        std::chrono::duration<double, std::milli>(now - awaiting_.front().second).count());
    result_.sent_s.push_back(
        std::chrono::duration<double>(awaiting_.front().second - begin_).count());
    awaiting_.pop_front();
  }
}

void LoadClient::on_command_reply(std::uint64_t id, const json& reply) {
  const auto it = pending_.find(id);
  if (it == pending_.end()) {
    return error("reply", "a reply to no command of ours (id " + std::to_string(id) + ")");
  }
  const Clock::time_point sent = it->second;
  pending_.erase(it);
  if (reply.contains("error")) {
    const auto& e = reply["error"];
    const std::string code = e.is_object() ? string_field(e, "code") : std::string();
    if (code == protocol::error_code::busy) {
      ++result_.busy;
      return;
    }
    return error("reply " + (code.empty() ? std::string("?") : code),
                 "command " + std::to_string(id) + ": " + error_text(reply));
  }
  const auto revision = reply.find("revision");
  if (!is_true(reply, "ok") || revision == reply.end() || !revision->is_number_unsigned()) {
    return error("malformed",
                 "a reply without ok and revision: " +
                     reply.dump(-1, ' ', false, json::error_handler_t::replace).substr(0, 200));
  }
  const std::uint64_t at = revision->get<std::uint64_t>();
  const auto place =
      std::upper_bound(awaiting_.begin(), awaiting_.end(), at,
                       [](std::uint64_t value, const auto& entry) { return value < entry.first; });
  awaiting_.emplace(place, at, sent);
  // The frame at this revision comes after the reply; it is already here only if a newer
  // POSITIONS came first (a catch-up after coalescing).
  settle(Clock::now());
}

void LoadClient::start_sending(Clock::time_point begin, Clock::time_point end) {
  net::post(strand_, [self = shared_from_this(), begin, end] {
    self->counting_ = true;
    self->begin_ = begin;
    self->end_ = end;
    if (self->config_.watcher || !self->script_ || self->phase_ != Phase::ready ||
        self->config_.rate_hz <= 0) {
      self->sending_done_ = true;
      return;
    }
    self->next_ = begin;
    self->schedule_tick();
  });
}

void LoadClient::schedule_tick() {
  timer_.expires_at(next_);
  timer_.async_wait([self = shared_from_this()](beast::error_code ec) {
    if (ec) {
      self->sending_done_ = true;
      return;
    }
    self->on_tick();
  });
}

void LoadClient::on_tick() {
  const Clock::time_point now = Clock::now();
  if (now >= end_ || phase_ != Phase::ready || closing_) {
    sending_done_ = true;
    return;
  }
  if (pending_.size() + awaiting_.size() >= max_unanswered_commands) {
    ++result_.throttled;
  } else {
    const double seconds = std::chrono::duration<double>(next_ - begin_).count();
    const std::uint64_t id = config_.index * id_stride + ++sequence_;
    pending_.emplace(id, now);
    ++result_.commands;
    send(script_->command_at(seconds, id).dump());
    publish();
  }
  next_ += std::chrono::duration_cast<Clock::duration>(
      std::chrono::duration<double>(1.0 / config_.rate_hz));
  if (next_ + std::chrono::milliseconds(100) < now) {
    const double behind = std::chrono::duration<double>(now - next_).count();
    result_.late += static_cast<std::uint64_t>(behind * config_.rate_hz);
    next_ = now;
  }
  if (next_ >= end_) {
    sending_done_ = true;
    return;
  }
  schedule_tick();
}

void LoadClient::send(std::string text) {
  outbox_.push_back(std::move(text));
  write_next();
}

void LoadClient::write_next() {
  if (writing_ || outbox_.empty() || phase_ == Phase::failed || closing_) return;
  writing_ = true;
  ws_.text(true);
  ws_.async_write(net::buffer(outbox_.front()),
                  [self = shared_from_this()](beast::error_code ec, std::size_t) {
                    self->writing_ = false;
                    self->outbox_.pop_front();
                    if (ec) {
                      if (!self->closing_ && self->phase_ != Phase::failed) {
                        self->fail("dropped", "write: " + ec.message());
                      }
                      return;
                    }
                    self->write_next();
                  });
}

void LoadClient::fail_unless_ready(std::string reason) {
  net::post(strand_, [self = shared_from_this(), reason = std::move(reason)] {
    if (self->phase_ == Phase::connecting || self->phase_ == Phase::opening) {
      self->fail("open", reason);
    }
  });
}

std::future<ClientResult> LoadClient::result() {
  auto promise = std::make_shared<std::promise<ClientResult>>();
  auto future = promise->get_future();
  net::post(strand_, [self = shared_from_this(), promise] {
    ClientResult r = self->result_;
    if (!self->pending_.empty()) {
      r.errors += self->pending_.size();
      r.error_kinds["no_reply"] += self->pending_.size();
      if (r.error_samples.size() < max_error_samples) {
        r.error_samples.push_back(std::to_string(self->pending_.size()) +
                                  " commands without a reply at the end");
      }
    }
    if (!self->awaiting_.empty()) {
      r.errors += self->awaiting_.size();
      r.error_kinds["no_frame"] += self->awaiting_.size();
      if (r.error_samples.size() < max_error_samples) {
        r.error_samples.push_back(std::to_string(self->awaiting_.size()) +
                                  " replies without a frame at their revision at the end");
      }
    }
    r.opened = self->phase_ == Phase::ready ||
               (self->metadata_seen_ && self->triangles_seen_ && self->replica_.has_positions());
    r.connected = self->phase_ != Phase::failed && self->ws_.is_open();
    r.has_positions = self->replica_.has_positions();
    r.revision = self->replica_.revision();
    r.positions = self->replica_.positions();
    promise->set_value(std::move(r));
  });
  return future;
}

void LoadClient::close() {
  net::post(strand_, [self = shared_from_this()] {
    if (self->closing_) return;
    self->closing_ = true;
    self->sending_done_ = true;
    self->timer_.cancel();
    self->ack_timer_.cancel();
    self->resolver_.cancel();
    if (!self->ws_.is_open()) {
      beast::error_code ignored;
      beast::get_lowest_layer(self->ws_).socket().close(ignored);
      self->closed_ = true;
      return;
    }
    self->ws_.async_close(websocket::close_code::normal,
                          [self](beast::error_code) { self->closed_ = true; });
  });
}

void LoadClient::error(const std::string& kind, const std::string& message) {
  ++result_.errors;
  ++result_.error_kinds[kind];
  if (result_.error_samples.size() < max_error_samples) result_.error_samples.push_back(message);
}

void LoadClient::fail(const std::string& kind, const std::string& message) {
  error(kind, message);
  phase_ = Phase::failed;
  sending_done_ = true;
  timer_.cancel();
  ack_timer_.cancel();
  beast::error_code ignored;
  beast::get_lowest_layer(ws_).socket().close(ignored);
  publish();
}

void LoadClient::publish() {
  unsettled_ = pending_.size() + awaiting_.size();
  revision_ = replica_.revision();
  exact_ = replica_.exact();
}

}  // namespace deformd::load
