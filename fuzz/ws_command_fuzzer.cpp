// libFuzzer target: the WebSocket command path. One text message is classified by
// protocol::parse_client_message; a command is applied by server::run_command to a fresh editor
// of a small mesh (its model precomputed once per process, so that every input starts from the
// same state). Every reply, and the error reply to a refused message, must dump as strict UTF-8
// JSON and hold "ok" or "error"; an "internal" error means an exception escaped where none
// should. After a command that succeeded the positions must be finite, and undo then redo must
// restore them bit for bit.

#include <cmath>
#include <cstddef>
#include <cstdint>
#include <cstdio>
#include <cstdlib>
#include <cstring>
#include <string>
#include <string_view>
#include <variant>
#include <vector>

#include <nlohmann/json.hpp>

#include "core/editor.hpp"
#include "core/generate.hpp"
#include "core/model.hpp"
#include "protocol/client_message.hpp"
#include "protocol/command_json.hpp"
#include "server/run_command.hpp"

namespace {

using nlohmann::json;

[[noreturn]] void fail(const std::string& what) {
  std::fprintf(stderr, "ws_command_fuzzer: %s\n", what.c_str());
  std::abort();
}

const deformd::DeformationModel& model() {
  static const auto* const m = new deformd::DeformationModel(
      deformd::precompute_model(deformd::make_square_pillar({.across = 2, .along = 4})));
  return *m;
}

deformd::protocol::CommandLimits fuzz_limits() {
  deformd::protocol::CommandLimits limits;
  limits.max_text_bytes = 64 * 1024;
  limits.max_points = 1024;
  limits.max_mask_vertices = 4096;
  return limits;
}

/// Dumps `reply` as the server sends it (strict: invalid UTF-8 throws) and checks its shape.
void check_reply(const json& reply, const char* what) {
  std::string text;
  try {
    text = reply.dump(-1, ' ', false, json::error_handler_t::strict);
  } catch (const json::exception& e) {
    fail(std::string(what) + " does not dump as UTF-8 JSON: " + e.what() +
         "; with U+FFFD: " + reply.dump(-1, ' ', false, json::error_handler_t::replace));
  }
  if (!reply.is_object()) fail(std::string(what) + " is not an object: " + text);
  if (reply.contains("ok") == reply.contains("error")) {
    fail(std::string(what) + " has not exactly one of ok and error: " + text);
  }
  if (const auto error = reply.find("error"); error != reply.end()) {
    if (!error->is_object() || !error->contains("code") || !(*error)["code"].is_string() ||
        !error->contains("message") || !(*error)["message"].is_string()) {
      fail(std::string(what) + " has a malformed error: " + text);
    }
    if ((*error)["code"] == "internal") fail(std::string(what) + " is an internal error: " + text);
  }
}

bool same_bits(const std::vector<float>& a, const std::vector<float>& b) {
  return a.size() == b.size() && std::memcmp(a.data(), b.data(), a.size() * sizeof(float)) == 0;
}

deformd::server::CommandOutcome run(deformd::MeshEditor& editor,
                                    const deformd::protocol::ParsedCommand& command,
                                    std::vector<deformd::PointPose>& poses, const char* what) {
  auto outcome = deformd::server::run_command(editor, command, "pillar", poses);
  check_reply(outcome.reply, what);
  if (outcome.ok != outcome.reply.contains("ok")) fail(std::string(what) + ": ok disagrees");
  return outcome;
}

}  // namespace

extern "C" int LLVMFuzzerInitialize(int*, char***) {
  model();
  return 0;
}

extern "C" int LLVMFuzzerTestOneInput(const std::uint8_t* data, std::size_t size) {
  const std::string_view text(reinterpret_cast<const char*>(data), size);
  const auto message = deformd::protocol::parse_client_message(text, fuzz_limits());
  if (message.error) {
    if (message.error->code.empty() || message.error->message.empty()) {
      fail("a refusal without code or message");
    }
    check_reply(deformd::protocol::error_json(*message.error, message.request_id), "a refusal");
    return 0;
  }
  const auto* command = std::get_if<deformd::protocol::CommandMessage>(&message.body);
  if (!command) {
    if (!std::holds_alternative<deformd::protocol::SessionRequest>(message.body)) {
      fail("neither an error nor a request");
    }
    return 0;
  }

  deformd::MeshEditor editor(model());
  std::vector<deformd::PointPose> poses;
  for (std::uint32_t j = 0; j < editor.control_points().size(); ++j) {
    poses.push_back(editor.pose(j));
  }
  const std::vector<float> before = editor.positions();
  const auto outcome = run(editor, command->command, poses, "the reply");
  if (!outcome.ok) {
    if (!same_bits(editor.positions(), before)) fail("a failed command changed positions");
    return 0;
  }
  const std::vector<float> after = editor.positions();
  for (const float p : after) {
    if (!std::isfinite(p)) fail("a command made a position that is not finite");
  }
  const auto& body = command->command.command.body;
  if (std::holds_alternative<deformd::UndoCommand>(body) ||
      std::holds_alternative<deformd::RedoCommand>(body)) {
    return 0;
  }
  deformd::protocol::ParsedCommand undo, redo;
  undo.command.body = deformd::UndoCommand{};
  redo.command.body = deformd::RedoCommand{};
  if (!run(editor, undo, poses, "undo's reply").ok) fail("undo after a command failed");
  if (!same_bits(editor.positions(), before)) fail("undo did not restore the positions");
  if (!run(editor, redo, poses, "redo's reply").ok) fail("redo after undo failed");
  if (!same_bits(editor.positions(), after)) fail("redo did not restore the positions");
  return 0;
}
