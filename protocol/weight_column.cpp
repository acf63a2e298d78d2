#include "protocol/weight_column.hpp"

#include <algorithm>
#include <bit>
#include <cstring>
#include <limits>
#include <optional>
#include <vector>

namespace deformd::protocol {
namespace {

static_assert(std::endian::native == std::endian::little,
              "weight columns are little-endian and copied as is; add byte swapping for this "
              "target");

constexpr char column_magic[4] = {'D', 'W', 'G', 'T'};
constexpr char region_magic[4] = {'D', 'T', 'W', 'R'};

/// memcpy that accepts empty (possibly null) arrays.
void copy_bytes(void* to, const void* from, std::size_t bytes) {
  if (bytes > 0) std::memcpy(to, from, bytes);
}

std::uint32_t get_u32(std::string_view bytes, std::size_t offset) {
  std::uint32_t value;
  std::memcpy(&value, bytes.data() + offset, sizeof value);
  return value;
}

Error bad_buffer(std::string_view kind, std::string message) {
  return make_error("bad_frame", std::string(kind) + ": " + std::move(message));
}

/// The shared layout: magic, `tag` at bytes 4..7, n, n ids, n f32 weights.
std::string encode_sparse(const char (&magic)[4], std::uint32_t tag,
                          std::span<const std::uint32_t> vertices, const float* weights) {
  const auto count = static_cast<std::uint32_t>(vertices.size());
  std::string out(weight_column_header_bytes + std::size_t{8} * count, '\0');
  std::memcpy(out.data(), magic, 4);
  std::memcpy(out.data() + 4, &tag, 4);
  std::memcpy(out.data() + 8, &count, 4);
  copy_bytes(out.data() + weight_column_header_bytes, vertices.data(), std::size_t{4} * count);
  copy_bytes(out.data() + weight_column_header_bytes + std::size_t{4} * count, weights,
             std::size_t{4} * count);
  return out;
}

/// Decodes the shared layout into `tag`, `vertices` and `weights`, checking all of it.
std::optional<Error> decode_sparse(std::string_view bytes, const char (&magic)[4],
                                   std::string_view kind, std::uint32_t& tag,
                                   std::vector<std::uint32_t>& vertices,
                                   std::vector<float>& weights) {
  if (bytes.size() < weight_column_header_bytes) {
    return bad_buffer(kind, "shorter than its 12-byte header");
  }
  if (std::memcmp(bytes.data(), magic, 4) != 0) {
    return bad_buffer(kind, "no \"" + std::string(magic, 4) + "\" magic");
  }
  tag = get_u32(bytes, 4);
  const std::uint32_t count = get_u32(bytes, 8);
  if ((bytes.size() - weight_column_header_bytes) / 8 != count ||
      (bytes.size() - weight_column_header_bytes) % 8 != 0) {
    return bad_buffer(
        kind, std::to_string(bytes.size()) + " bytes, not 12 + 8 * " + std::to_string(count));
  }
  vertices.resize(count);
  weights.resize(count);
  copy_bytes(vertices.data(), bytes.data() + weight_column_header_bytes, std::size_t{4} * count);
  copy_bytes(weights.data(), bytes.data() + weight_column_header_bytes + std::size_t{4} * count,
             std::size_t{4} * count);
  for (std::size_t k = 1; k < count; ++k) {
    if (vertices[k] <= vertices[k - 1]) {
      return bad_buffer(kind, "vertex ids not strictly ascending at " + std::to_string(k));
    }
  }
  for (std::size_t k = 0; k < count; ++k) {
    // Also refuses NaN (every comparison with it is false).
    if (!(weights[k] > 0 && weights[k] <= 1)) {
      return bad_buffer(kind, "weight " + std::to_string(k) + " not in (0, 1]");
    }
  }
  return std::nullopt;
}

}  // namespace

std::string encode_weight_column(std::uint32_t point, std::span<const std::uint32_t> vertices,
                                 std::span<const float> weights) {
  return encode_sparse(column_magic, point, vertices, weights.data());
}

Result<DecodedWeightColumn> decode_weight_column(std::string_view bytes) {
  DecodedWeightColumn column;
  if (auto error = decode_sparse(bytes, column_magic, "weight column", column.point,
                                 column.vertices, column.weights)) {
    return *error;
  }
  return column;
}

std::string encode_twist_region(std::span<const std::uint32_t> vertices,
                                std::span<const double> weights) {
  // A weight is > 0: one below float's range stays the smallest float, not 0.
  std::vector<float> rounded(weights.size());
  std::transform(weights.begin(), weights.end(), rounded.begin(), [](double w) {
    return std::max(static_cast<float>(w), std::numeric_limits<float>::denorm_min());
  });
  return encode_sparse(region_magic, 0, vertices, rounded.data());
}

Result<DecodedTwistRegion> decode_twist_region(std::string_view bytes) {
  DecodedTwistRegion region;
  std::uint32_t tag = 0;
  if (auto error = decode_sparse(bytes, region_magic, "twist region", tag, region.vertices,
                                 region.weights)) {
    return *error;
  }
  if (tag != 0) return bad_buffer("twist region", "bytes 4..7 are not zero");
  return region;
}

}  // namespace deformd::protocol
