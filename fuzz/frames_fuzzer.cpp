// libFuzzer target: protocol::decode_frame on any bytes. A decoded frame must encode back to
// exactly the input (the decoder accepts only frames as the encoders write them; a COMPACT
// frame's codec data may be written otherwise by another encoder, so its offsets must survive
// an encode and decode instead), and a refused one must be a "bad_frame" error with a message.

#include <cstddef>
#include <cstdint>
#include <cstdio>
#include <cstdlib>
#include <string>
#include <string_view>
#include <vector>

#include "protocol/frames.hpp"

namespace {

using deformd::protocol::FrameType;

[[noreturn]] void fail(const char* what) {
  std::fprintf(stderr, "frames_fuzzer: %s\n", what);
  std::abort();
}

/// Largest V for which a DELTA is re-encoded (that needs the full array of 3V floats).
constexpr std::uint32_t max_round_trip_vertices = 1u << 20;

}  // namespace

extern "C" int LLVMFuzzerTestOneInput(const std::uint8_t* data, std::size_t size) {
  const std::string_view bytes(reinterpret_cast<const char*>(data), size);
  const auto decoded = deformd::protocol::decode_frame(bytes);
  if (!decoded.ok()) {
    if (decoded.error().code != "bad_frame") fail("an error that is not bad_frame");
    if (decoded.error().message.empty()) fail("an error without a message");
    return 0;
  }
  const auto& frame = decoded.value();
  if (!deformd::protocol::is_valid_mesh_id(frame.mesh)) fail("decoded an invalid mesh id");
  std::string encoded;
  switch (frame.type) {
    case FrameType::triangles:
      if (!frame.positions.empty() || frame.indices.size() % 3 != 0) fail("bad TRIANGLES arrays");
      for (const std::uint32_t index : frame.indices) {
        if (index >= frame.vertex_count) fail("triangle index out of range");
      }
      encoded = deformd::protocol::encode_triangles_frame(frame.mesh, frame.revision,
                                                          frame.vertex_count, frame.indices);
      break;
    case FrameType::positions:
      if (!frame.indices.empty() || frame.positions.size() != 3 * std::size_t{frame.vertex_count})
        fail("bad POSITIONS arrays");
      encoded =
          deformd::protocol::encode_positions_frame(frame.mesh, frame.revision, frame.positions);
      break;
    case FrameType::delta: {
      if (frame.positions.size() != 3 * frame.indices.size()) fail("bad DELTA arrays");
      if (frame.base_revision >= frame.revision) fail("DELTA base_revision not before revision");
      for (std::size_t k = 0; k < frame.indices.size(); ++k) {
        if (frame.indices[k] >= frame.vertex_count) fail("DELTA vertex id out of range");
        if (k > 0 && frame.indices[k] <= frame.indices[k - 1]) fail("DELTA ids not ascending");
      }
      if (frame.vertex_count > max_round_trip_vertices) return 0;
      std::vector<float> all(3 * std::size_t{frame.vertex_count}, 0.0f);
      for (std::size_t k = 0; k < frame.indices.size(); ++k) {
        for (std::size_t c = 0; c < 3; ++c) {
          all[3 * std::size_t{frame.indices[k]} + c] = frame.positions[3 * k + c];
        }
      }
      encoded = deformd::protocol::encode_delta_frame(frame.mesh, frame.revision,
                                                      frame.base_revision, all, frame.indices);
      break;
    }
    case FrameType::compact: {
      if (!frame.positions.empty() || !frame.indices.empty()) fail("COMPACT with arrays");
      if (frame.base_revision >= frame.revision) fail("COMPACT base_revision not before revision");
      const std::size_t count = frame.compact.q.size() / 4;
      if (count == 0 || frame.compact.first + std::uint64_t{count} > frame.vertex_count)
        fail("COMPACT range beyond the vertex count");
      const auto again = deformd::protocol::decode_frame(deformd::protocol::encode_compact_frame(
          frame.mesh, frame.revision, frame.base_revision, frame.vertex_count, frame.compact,
          frame.chunk_vertices));
      if (!again.ok() || again.value().compact.q != frame.compact.q ||
          again.value().compact.step != frame.compact.step)
        fail("a decoded COMPACT frame does not survive an encode and decode");
      return 0;
    }
    default:
      fail("decoded an unknown frame type");
  }
  if (encoded != bytes) fail("a decoded frame does not encode back to its bytes");
  return 0;
}
