#pragma once
// Binary WebSocket frames (protocol/PROTOCOL.md section 2): triangles, full positions,
// changed positions and compact (quantised, coded) offsets of one mesh, little-endian, with a
// small versioned header.

#include <array>
#include <cstddef>
#include <cstdint>
#include <optional>
#include <span>
#include <string>
#include <string_view>
#include <vector>

#include "protocol/error.hpp"

namespace deformd::protocol {

inline constexpr std::uint8_t frame_version = 1;
inline constexpr std::size_t max_mesh_id_length = 64;

enum class FrameType : std::uint8_t { triangles = 1, positions = 2, delta = 3, compact = 4 };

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

/// Settings of a COMPACT frame (PROTOCOL.md section 2).
struct CompactOptions {
  /// Quantisation: each offset is a multiple q of its axis' step with |q| <= 2^(bits-1) - 1
  /// (2..16). 12 bits keep every vertex within 1/8190 of the largest offset of its axis.
  int bits = 12;
  /// Vertices per chunk; each chunk is coded on its own (in parallel), 1..2^20.
  std::uint32_t chunk_vertices = 32768;
};

/// The offsets of the vertices first .. first + count - 1 from a base state, quantised:
/// vertex first + k is at base + q[4k + a] * step[a] on axis a (q[4k + 3] = 0, padding).
struct CompactOffsets {
  std::uint32_t first = 0;
  std::array<float, 3> step{};
  std::vector<std::int16_t> q;  ///< 4 per vertex
};

/// Quantises positions - base over [first, first + count) (both arrays 3*V floats, first +
/// count <= V, checked: std::invalid_argument; bits outside 2..16 too). Each axis' step is its
/// largest |offset| / (2^(bits-1) - 1) (0 when nothing moves on it), each q the offset / step
/// rounded to nearest (halves away from zero), so every decoded coordinate is within step / 2 of
/// the position (up to float rounding of base + q * step) and an unmoved vertex decodes to its base
/// exactly. nullopt when an offset, a step or its inverse is not finite (positions near float's
/// range, or offsets of at most about 1e-35 on an axis): send the exact frame instead.
std::optional<CompactOffsets> quantize_offsets(std::span<const float> base,
                                               std::span<const float> positions,
                                               std::uint32_t first, std::uint32_t count,
                                               int bits = CompactOptions{}.bits);

/// COMPACT frame of `offsets` (from the state of base_revision < revision) for a mesh of
/// `vertex_count` vertices: each chunk of `chunk_vertices` coded with meshoptimizer's vertex
/// codec (8-byte vertices: the four int16 of each), chunks coded in parallel. Pre-conditions
/// (checked: std::invalid_argument): offsets.q.size() is a multiple of 4, first + count <=
/// vertex_count, count >= 1, chunk_vertices in 1..2^20, steps finite and >= 0, q[4k + 3] = 0.
std::string encode_compact_frame(std::string_view mesh, std::uint64_t revision,
                                 std::uint64_t base_revision, std::uint32_t vertex_count,
                                 const CompactOffsets& offsets,
                                 std::uint32_t chunk_vertices = CompactOptions{}.chunk_vertices);

/// The COMPACT frame of the offsets positions - base over [first, first + count) (both arrays
/// 3*V floats): quantize_offsets then the encoder above, in one pass per chunk, in parallel
/// (the same bytes). Pre-conditions as theirs (checked: std::invalid_argument); nullopt when an
/// offset or step is not finite.
std::optional<std::string> encode_compact_frame(std::string_view mesh, std::uint64_t revision,
                                                std::uint64_t base_revision,
                                                std::span<const float> base,
                                                std::span<const float> positions,
                                                std::uint32_t first, std::uint32_t count,
                                                const CompactOptions& options = {});

/// A decoded frame. TRIANGLES: indices = 3F vertex indices, positions empty. POSITIONS:
/// positions = 3V floats, indices empty. DELTA: indices = the N changed vertex ids,
/// positions = their 3N floats. COMPACT: compact = its N vertices' quantised offsets, indices
/// and positions empty (apply_compact makes positions of them).
struct DecodedFrame {
  FrameType type = FrameType::positions;
  std::string mesh;
  std::uint64_t revision = 0;
  std::uint64_t base_revision = 0;
  std::uint32_t vertex_count = 0;
  std::vector<std::uint32_t> indices;
  std::vector<float> positions;
  CompactOffsets compact;
  std::uint32_t chunk_vertices = 0;  ///< COMPACT: as encoded
};

/// out = base, with every vertex of a COMPACT frame's range at base + q * step (each product
/// and sum in float). base and out: 3*V floats for the frame's V (may be the same array).
/// Returns false, out untouched, when a size differs or a result could leave float's range
/// (the largest |base| of an axis in the range plus 32767 of its steps is beyond it: a frame
/// for another base, PROTOCOL.md 1.2).
bool apply_compact(const DecodedFrame& frame, std::span<const float> base, std::span<float> out);

/// Decodes one frame. Safe for any input: every size is checked before it is read or
/// allocated, and anything that is not exactly a frame as documented (magic, version, type,
/// flags, id, padding, size, index range, id order, finite floats, a COMPACT frame's chunk
/// table and codec data) is an Error with code "bad_frame". Never throws for wire data
/// (std::bad_alloc only if the process is out of memory for arrays no larger than 64 times the
/// input).
Result<DecodedFrame> decode_frame(std::string_view bytes);

}  // namespace deformd::protocol
