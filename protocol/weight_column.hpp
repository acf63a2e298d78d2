#pragma once
// Sparse per-vertex weights as the HTTP API sends them, little-endian, in two kinds:
//
// One control point's column of the weights W (GET /api/meshes/{id}/weights?point=K):
//   bytes 0..3    ASCII "DWGT"
//   bytes 4..7    u32 K, the control point
//   bytes 8..11   u32 n, the vertices in its column
//   then n u32 vertex ids (strictly ascending), then n f32 weights (w_iK of each, in (0, 1])
//
// A twist's region (POST /api/meshes/{id}/twist-region, protocol/PROTOCOL.md section 3):
//   the same layout with "DTWR", bytes 4..7 zero, and each region vertex's weight (the share
//   of the profile angle it turns by, core/twist.hpp TwistRegion::weight, rounded to f32).
//
// 12 + 8n bytes in all, so that both arrays can be viewed in place (Uint32Array, Float32Array).

#include <cstddef>
#include <cstdint>
#include <span>
#include <string>
#include <string_view>
#include <vector>

#include "protocol/error.hpp"

namespace deformd::protocol {

inline constexpr std::size_t weight_column_header_bytes = 12;

/// The buffer of control point `point`'s column: `vertices` (strictly ascending) and their
/// `weights` (one each). Pre-condition (server data, not checked): equal sizes, below 2^32.
/// Throws only std::bad_alloc.
std::string encode_weight_column(std::uint32_t point, std::span<const std::uint32_t> vertices,
                                 std::span<const float> weights);

struct DecodedWeightColumn {
  std::uint32_t point = 0;
  std::vector<std::uint32_t> vertices;
  std::vector<float> weights;
};

/// Decodes one buffer. Safe for any input: the size is checked before anything is read or
/// allocated, and anything that is not exactly a buffer as documented (magic, size 12 + 8n, ids
/// strictly ascending, every weight in (0, 1]) is an Error with code "bad_frame". Never throws
/// for wire data (std::bad_alloc only if the process is out of memory for arrays no larger than
/// the input).
Result<DecodedWeightColumn> decode_weight_column(std::string_view bytes);

/// The buffer of a twist region: `vertices` (strictly ascending) and their `weights` (one each,
/// in (0, 1]: TwistRegion's, rounded to float). Pre-condition (server data, not checked): equal
/// sizes, below 2^32. Throws only std::bad_alloc.
std::string encode_twist_region(std::span<const std::uint32_t> vertices,
                                std::span<const double> weights);

struct DecodedTwistRegion {
  std::vector<std::uint32_t> vertices;
  std::vector<float> weights;
};

/// Decodes a twist region buffer, safe for any input as decode_weight_column (magic "DTWR",
/// bytes 4..7 zero, else "bad_frame").
Result<DecodedTwistRegion> decode_twist_region(std::string_view bytes);

}  // namespace deformd::protocol
