#pragma once
// Binary WebSocket frames (protocol/PROTOCOL.md section 2): triangles, full positions and
// changed positions of one mesh, little-endian, with a small versioned header.

#include <cstddef>
#include <cstdint>
#include <span>
#include <string>
#include <string_view>
#include <vector>

#include "protocol/error.hpp"

namespace deformd::protocol {

inline constexpr std::uint8_t frame_version = 1;
inline constexpr std::size_t max_mesh_id_length = 64;

enum class FrameType : std::uint8_t { triangles = 1, positions = 2, delta = 3 };

/// True for 1..64 characters of [A-Za-z0-9._-] not starting with '.'.
bool is_valid_mesh_id(std::string_view id);

/// Header size in bytes for a mesh id of `id_length` bytes: 12 + id padded to 4 + 24.
std::size_t frame_header_size(std::size_t id_length);

/// True when a DELTA of `changed` vertices is smaller than a POSITIONS frame of
/// `vertex_count` vertices (16 bytes a changed vertex against 12 bytes a vertex).
inline bool delta_is_smaller(std::size_t changed, std::size_t vertex_count) {
  return 16 * changed < 12 * vertex_count;
}

/// TRIANGLES frame. triangles: 3*F indices, each < vertex_count. Pre-condition (not checked:
/// server data): is_valid_mesh_id(mesh).
std::string encode_triangles_frame(std::string_view mesh, std::uint64_t revision,
                                   std::uint32_t vertex_count,
                                   std::span<const std::uint32_t> triangles);

/// POSITIONS frame. positions: 3*V floats.
std::string encode_positions_frame(std::string_view mesh, std::uint64_t revision,
                                   std::span<const float> positions);

/// DELTA frame for the vertices `ids` (strictly ascending, each < V), their positions gathered
/// from `positions` (3*V floats, the full current array).
std::string encode_delta_frame(std::string_view mesh, std::uint64_t revision,
                               std::uint64_t base_revision, std::span<const float> positions,
                               std::span<const std::uint32_t> ids);

/// A decoded frame. TRIANGLES: indices = 3F vertex indices, positions empty. POSITIONS:
/// positions = 3V floats, indices empty. DELTA: indices = the N changed vertex ids,
/// positions = their 3N floats.
struct DecodedFrame {
  FrameType type = FrameType::positions;
  std::string mesh;
  std::uint64_t revision = 0;
  std::uint64_t base_revision = 0;
  std::uint32_t vertex_count = 0;
  std::vector<std::uint32_t> indices;
  std::vector<float> positions;
};

/// Decodes one frame. Safe for any input: every size is checked before it is read or
/// allocated, and anything that is not exactly a frame as documented (magic, version, type,
/// flags, id, padding, size, index range, id order, finite floats) is an Error with code
/// "bad_frame". Never throws for wire data (std::bad_alloc only if the process is out of memory
/// for an array no larger than the input).
Result<DecodedFrame> decode_frame(std::string_view bytes);

}  // namespace deformd::protocol
