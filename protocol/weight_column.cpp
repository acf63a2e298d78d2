#include "protocol/weight_column.hpp"

#include <bit>
#include <cstring>

namespace deformd::protocol {
namespace {

static_assert(std::endian::native == std::endian::little,
              "weight columns are little-endian and copied as is; add byte swapping for this "
              "target");

constexpr char magic[4] = {'D', 'W', 'G', 'T'};

/// memcpy that accepts empty (possibly null) arrays.
void copy_bytes(void* to, const void* from, std::size_t bytes) {
  if (bytes > 0) std::memcpy(to, from, bytes);
}

std::uint32_t get_u32(std::string_view bytes, std::size_t offset) {
  std::uint32_t value;
  std::memcpy(&value, bytes.data() + offset, sizeof value);
  return value;
}

Error bad_buffer(std::string message) {
  return make_error("bad_frame", "weight column: " + std::move(message));
}

}  // namespace

std::string encode_weight_column(std::uint32_t point, std::span<const std::uint32_t> vertices,
                                 std::span<const float> weights) {
  const auto count = static_cast<std::uint32_t>(vertices.size());
  std::string out(weight_column_header_bytes + std::size_t{8} * count, '\0');
  std::memcpy(out.data(), magic, 4);
  std::memcpy(out.data() + 4, &point, 4);
  std::memcpy(out.data() + 8, &count, 4);
  copy_bytes(out.data() + weight_column_header_bytes, vertices.data(), std::size_t{4} * count);
  copy_bytes(out.data() + weight_column_header_bytes + std::size_t{4} * count, weights.data(),
             std::size_t{4} * count);
  return out;
}

Result<DecodedWeightColumn> decode_weight_column(std::string_view bytes) {
  if (bytes.size() < weight_column_header_bytes) {
    return bad_buffer("shorter than its 12-byte header");
  }
  if (std::memcmp(bytes.data(), magic, 4) != 0) return bad_buffer("no \"DWGT\" magic");
  DecodedWeightColumn column;
  column.point = get_u32(bytes, 4);
  const std::uint32_t count = get_u32(bytes, 8);
  if ((bytes.size() - weight_column_header_bytes) / 8 != count ||
      (bytes.size() - weight_column_header_bytes) % 8 != 0) {
    return bad_buffer(std::to_string(bytes.size()) + " bytes, not 12 + 8 * " +
                      std::to_string(count));
  }
  column.vertices.resize(count);
  column.weights.resize(count);
  copy_bytes(column.vertices.data(), bytes.data() + weight_column_header_bytes,
             std::size_t{4} * count);
  copy_bytes(column.weights.data(),
             bytes.data() + weight_column_header_bytes + std::size_t{4} * count,
             std::size_t{4} * count);
  for (std::size_t k = 1; k < count; ++k) {
    if (column.vertices[k] <= column.vertices[k - 1]) {
      return bad_buffer("vertex ids not strictly ascending at " + std::to_string(k));
    }
  }
  for (std::size_t k = 0; k < count; ++k) {
    // Also refuses NaN (every comparison with it is false).
    if (!(column.weights[k] > 0 && column.weights[k] <= 1)) {
      return bad_buffer("weight " + std::to_string(k) + " not in (0, 1]");
    }
  }
  return column;
}

}  // namespace deformd::protocol
