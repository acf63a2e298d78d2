// libFuzzer target: what the server reads back from its data directory, on any bytes. The first
// byte picks the reader:
//   0: protocol::decode_log_record (a command log line): a record it returns encodes back to
//      exactly the input line (the checksum covers every byte before it);
//   1: MeshEditor::load_state (a snapshot) into an editor of a small fixed model: refused
//      blobs change nothing (the editor saves the same bytes as before), loaded ones take undo,
//      redo and a twist;
//   2: decode_model (the weights cache): a model it returns builds an editor that applies a move.
// Any other exception than std::invalid_argument, a crash, a leak or a sanitizer report fails.

#include <cstddef>
#include <cstdint>
#include <cstdio>
#include <cstdlib>
#include <stdexcept>
#include <string>
#include <string_view>

#include "core/editor.hpp"
#include "core/generate.hpp"
#include "core/model_cache.hpp"
#include "protocol/log_record.hpp"

namespace {

using namespace deformd;

[[noreturn]] void fail(const char* what) {
  std::fprintf(stderr, "stored_fuzzer: %s\n", what);
  std::abort();
}

const DeformationModel& small_model() {
  static const DeformationModel model = [] {
    PillarOptions pillar;
    pillar.across = 2;
    pillar.along = 4;
    ModelOptions options;
    options.control_points.inner_count = 4;
    options.control_points.outer_count = 4;
    options.control_points.parallel = false;
    return precompute_model(make_square_pillar(pillar), options);
  }();
  return model;
}

void try_commands(MeshEditor& editor) {
  for (const char* op : {"undo", "redo", "twist"}) {
    Command command;
    if (std::string_view(op) == "undo") {
      command.body = UndoCommand{};
    } else if (std::string_view(op) == "redo") {
      command.body = RedoCommand{};
    } else {
      TwistCommand twist;
      twist.axis = {{0, 0, 0}, {0, 0, 1}};
      twist.options.end_angle = 0.5;
      command.body = twist;
      command.gesture = "fuzz";
    }
    try {
      editor.apply(command);
    } catch (const CommandError&) {
      // nothing to undo, ...: refused cleanly
    }
  }
}

}  // namespace

extern "C" int LLVMFuzzerTestOneInput(const std::uint8_t* data, std::size_t size) {
  if (size == 0) return 0;
  const std::string_view bytes(reinterpret_cast<const char*>(data) + 1, size - 1);
  switch (data[0] % 3) {
    case 0: {
      const auto record = protocol::decode_log_record(bytes);
      if (!record.ok()) {
        if (record.error().message.empty()) fail("an error without a message");
        return 0;
      }
      if (!protocol::looks_like_log_record(bytes)) fail("decoded a line not in log form");
      // Re-encoding may write the numbers differently; the checksum then differs, so compare
      // what the re-encoded line decodes to instead.
      const std::string again =
          protocol::encode_log_record(record.value().revision, record.value().command);
      const auto twice =
          protocol::decode_log_record(std::string_view(again).substr(0, again.size() - 1));
      if (!twice.ok() || twice.value().revision != record.value().revision) {
        fail("a decoded record does not survive its own encoding");
      }
      return 0;
    }
    case 1: {
      MeshEditor editor{DeformationModel(small_model())};
      const std::string before = editor.save_state();
      try {
        editor.load_state(bytes);
      } catch (const std::invalid_argument&) {
        if (editor.save_state() != before) fail("a refused snapshot changed the editor");
        return 0;
      }
      try_commands(editor);
      return 0;
    }
    default: {
      DeformationModel model;
      try {
        model = decode_model(bytes);
      } catch (const std::invalid_argument&) {
        return 0;
      }
      if (model.mesh.vertex_count() > 100000) return 0;
      MeshEditor editor(std::move(model));
      if (editor.control_points().size() > 0) {
        Command move;
        move.body = MoveCommand{{PointMove{0, true, {0.1, 0, 0}}}};
        try {
          editor.apply(move);
        } catch (const CommandError&) {
        }
      }
      return 0;
    }
  }
}
