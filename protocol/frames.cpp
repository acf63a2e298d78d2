#include "protocol/frames.hpp"

#include <bit>
#include <cmath>
#include <cstring>

namespace deformd::protocol {
namespace {

static_assert(std::endian::native == std::endian::little,
              "frames are little-endian and copied as is; add byte swapping for this target");

constexpr char magic[4] = {'D', 'F', 'M', 'D'};

/// memcpy that accepts empty (possibly null) arrays.
void copy_bytes(void* to, const void* from, std::size_t bytes) {
  if (bytes > 0) std::memcpy(to, from, bytes);
}

std::size_t padded(std::size_t length) {
  return (length + 3) & ~std::size_t{3};
}

template <class T>
void put(std::string& out, std::size_t offset, T value) {
  std::memcpy(out.data() + offset, &value, sizeof(T));
}

template <class T>
T get(std::string_view bytes, std::size_t offset) {
  T value;
  std::memcpy(&value, bytes.data() + offset, sizeof(T));
  return value;
}

/// Writes the header and returns the frame, sized for `array_bytes` of arrays after it.
std::string start_frame(FrameType type, std::string_view mesh, std::uint64_t revision,
                        std::uint64_t base_revision, std::uint32_t vertex_count,
                        std::uint32_t count, std::size_t array_bytes) {
  const std::size_t header = frame_header_size(mesh.size());
  std::string out(header + array_bytes, '\0');
  std::memcpy(out.data(), magic, 4);
  put<std::uint8_t>(out, 4, frame_version);
  put<std::uint8_t>(out, 5, static_cast<std::uint8_t>(type));
  put<std::uint16_t>(out, 6, 0);
  put<std::uint32_t>(out, 8, static_cast<std::uint32_t>(mesh.size()));
  std::memcpy(out.data() + 12, mesh.data(), mesh.size());
  const std::size_t at = 12 + padded(mesh.size());
  put<std::uint64_t>(out, at, revision);
  put<std::uint64_t>(out, at + 8, base_revision);
  put<std::uint32_t>(out, at + 16, vertex_count);
  put<std::uint32_t>(out, at + 20, count);
  return out;
}

Error bad_frame(std::string message) {
  return make_error("bad_frame", std::move(message));
}

bool all_finite(const std::vector<float>& values) {
  for (float v : values) {
    if (!std::isfinite(v)) return false;
  }
  return true;
}

}  // namespace

bool is_valid_mesh_id(std::string_view id) {
  if (id.empty() || id.size() > max_mesh_id_length || id.front() == '.') return false;
  for (char c : id) {
    const bool ok = (c >= 'A' && c <= 'Z') || (c >= 'a' && c <= 'z') || (c >= '0' && c <= '9') ||
                    c == '.' || c == '_' || c == '-';
    if (!ok) return false;
  }
  return true;
}

std::size_t frame_header_size(std::size_t id_length) {
  return 12 + padded(id_length) + 24;
}

std::string encode_triangles_frame(std::string_view mesh, std::uint64_t revision,
                                   std::uint32_t vertex_count,
                                   std::span<const std::uint32_t> triangles) {
  const auto faces = static_cast<std::uint32_t>(triangles.size() / 3);
  std::string out = start_frame(FrameType::triangles, mesh, revision, revision, vertex_count, faces,
                                std::size_t{12} * faces);
  copy_bytes(out.data() + frame_header_size(mesh.size()), triangles.data(),
             std::size_t{12} * faces);
  return out;
}

std::string encode_positions_frame(std::string_view mesh, std::uint64_t revision,
                                   std::span<const float> positions) {
  const auto vertices = static_cast<std::uint32_t>(positions.size() / 3);
  std::string out = start_frame(FrameType::positions, mesh, revision, revision, vertices, vertices,
                                std::size_t{12} * vertices);
  copy_bytes(out.data() + frame_header_size(mesh.size()), positions.data(),
             std::size_t{12} * vertices);
  return out;
}

std::string encode_delta_frame(std::string_view mesh, std::uint64_t revision,
                               std::uint64_t base_revision, std::span<const float> positions,
                               std::span<const std::uint32_t> ids) {
  const auto vertices = static_cast<std::uint32_t>(positions.size() / 3);
  const auto count = static_cast<std::uint32_t>(ids.size());
  std::string out = start_frame(FrameType::delta, mesh, revision, base_revision, vertices, count,
                                std::size_t{16} * count);
  char* at = out.data() + frame_header_size(mesh.size());
  copy_bytes(at, ids.data(), std::size_t{4} * count);
  float* xyz = reinterpret_cast<float*>(at + std::size_t{4} * count);
  for (std::uint32_t k = 0; k < count; ++k) {
    std::memcpy(xyz + 3 * std::size_t{k}, positions.data() + 3 * std::size_t{ids[k]},
                3 * sizeof(float));
  }
  return out;
}

Result<DecodedFrame> decode_frame(std::string_view bytes) {
  if (bytes.size() < 12) return bad_frame("frame shorter than its fixed header (12 bytes)");
  if (std::memcmp(bytes.data(), magic, 4) != 0) return bad_frame("bad magic (expected DFMD)");
  if (get<std::uint8_t>(bytes, 4) != frame_version) {
    return bad_frame("unsupported frame version " + std::to_string(get<std::uint8_t>(bytes, 4)));
  }
  const auto type_byte = get<std::uint8_t>(bytes, 5);
  if (type_byte < 1 || type_byte > 3) {
    return bad_frame("unknown frame type " + std::to_string(type_byte));
  }
  if (get<std::uint16_t>(bytes, 6) != 0) return bad_frame("reserved flags are not zero");
  const std::uint32_t id_length = get<std::uint32_t>(bytes, 8);
  if (id_length == 0 || id_length > max_mesh_id_length) {
    return bad_frame("mesh id length " + std::to_string(id_length) + " not in 1..64");
  }
  const std::size_t header = frame_header_size(id_length);
  if (bytes.size() < header) return bad_frame("frame shorter than its header");
  DecodedFrame frame;
  frame.type = static_cast<FrameType>(type_byte);
  frame.mesh.assign(bytes.substr(12, id_length));
  if (!is_valid_mesh_id(frame.mesh)) return bad_frame("invalid mesh id");
  for (std::size_t i = 12 + id_length; i < 12 + padded(id_length); ++i) {
    if (bytes[i] != '\0') return bad_frame("mesh id padding is not zero");
  }
  const std::size_t at = 12 + padded(id_length);
  frame.revision = get<std::uint64_t>(bytes, at);
  frame.base_revision = get<std::uint64_t>(bytes, at + 8);
  frame.vertex_count = get<std::uint32_t>(bytes, at + 16);
  const std::uint32_t count = get<std::uint32_t>(bytes, at + 20);
  const std::uint64_t arrays = bytes.size() - header;

  // Sizes as 64-bit products of 32-bit counts: no overflow.
  std::uint64_t expected = 0;
  switch (frame.type) {
    case FrameType::triangles:
      expected = std::uint64_t{12} * count;
      break;
    case FrameType::positions:
      expected = std::uint64_t{12} * frame.vertex_count;
      break;
    case FrameType::delta:
      expected = std::uint64_t{16} * count;
      break;
  }
  if (arrays != expected) {
    return bad_frame("frame has " + std::to_string(arrays) + " bytes of arrays, its counts say " +
                     std::to_string(expected));
  }
  if (frame.type != FrameType::delta && frame.base_revision != frame.revision) {
    return bad_frame("base_revision differs from revision in a full frame");
  }
  if (frame.type == FrameType::delta && frame.base_revision >= frame.revision) {
    return bad_frame("delta base_revision is not before its revision");
  }
  const char* data = bytes.data() + header;
  switch (frame.type) {
    case FrameType::triangles: {
      frame.indices.resize(std::size_t{3} * count);
      copy_bytes(frame.indices.data(), data, arrays);
      for (std::uint32_t index : frame.indices) {
        if (index >= frame.vertex_count) return bad_frame("triangle index out of range");
      }
      break;
    }
    case FrameType::positions: {
      if (count != frame.vertex_count) return bad_frame("positions count differs from V");
      frame.positions.resize(std::size_t{3} * count);
      copy_bytes(frame.positions.data(), data, arrays);
      break;
    }
    case FrameType::delta: {
      if (count > frame.vertex_count) return bad_frame("more changed vertices than vertices");
      frame.indices.resize(count);
      copy_bytes(frame.indices.data(), data, std::size_t{4} * count);
      for (std::uint32_t k = 0; k < count; ++k) {
        if (frame.indices[k] >= frame.vertex_count) return bad_frame("vertex id out of range");
        if (k > 0 && frame.indices[k] <= frame.indices[k - 1]) {
          return bad_frame("vertex ids not strictly ascending");
        }
      }
      frame.positions.resize(std::size_t{3} * count);
      copy_bytes(frame.positions.data(), data + std::size_t{4} * count, std::size_t{12} * count);
      break;
    }
  }
  if (!all_finite(frame.positions)) return bad_frame("a position is not finite");
  return frame;
}

}  // namespace deformd::protocol
