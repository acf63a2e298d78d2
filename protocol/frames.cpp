#include "protocol/frames.hpp"

#include <algorithm>
#include <array>
#include <bit>
#include <cmath>
#include <cstring>
#include <limits>
#include <stdexcept>

#include <meshoptimizer.h>
#include <tbb/parallel_for.h>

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

/// COMPACT: bytes after the header before the chunk table (first, chunk_vertices, step[3]).
constexpr std::size_t compact_fixed_bytes = 20;
constexpr std::uint32_t max_chunk_vertices = 1u << 20;
/// The codec's 8-byte vertices.
constexpr std::size_t compact_vertex_bytes = 8;

std::uint64_t chunk_count(std::uint64_t vertices, std::uint64_t chunk) {
  return (vertices + chunk - 1) / chunk;
}

Result<DecodedFrame> decode_compact(DecodedFrame frame, std::uint32_t count,
                                    std::string_view arrays);

bool all_finite(const std::vector<float>& values) {
  for (float v : values) {
    if (!std::isfinite(v)) return false;
  }
  return true;
}

Result<DecodedFrame> decode_compact(DecodedFrame frame, std::uint32_t count,
                                    std::string_view arrays) {
  if (arrays.size() < compact_fixed_bytes)
    return bad_frame("compact frame shorter than its fields");
  CompactOffsets& c = frame.compact;
  c.first = get<std::uint32_t>(arrays, 0);
  frame.chunk_vertices = get<std::uint32_t>(arrays, 4);
  for (int a = 0; a < 3; ++a) c.step[a] = get<float>(arrays, 8 + 4 * a);
  if (count == 0) return bad_frame("compact frame of no vertices");
  if (std::uint64_t{c.first} + count > frame.vertex_count) {
    return bad_frame("compact range beyond the vertex count");
  }
  if (frame.chunk_vertices == 0 || frame.chunk_vertices > max_chunk_vertices) {
    return bad_frame("compact chunk size not in 1..2^20");
  }
  for (const float step : c.step) {
    if (!std::isfinite(step) || step < 0) return bad_frame("a compact step is not finite and >= 0");
  }
  const std::uint64_t chunks = chunk_count(count, frame.chunk_vertices);
  const std::uint64_t table_end = compact_fixed_bytes + 4 * chunks;
  if (table_end > arrays.size()) return bad_frame("compact frame shorter than its chunk table");
  // Each chunk: its size, at least 1 byte per 8 vertices (so the decoded offsets are at most 64
  // times the input), and the whole frame exactly as long as its chunks padded to 4.
  std::uint64_t end = table_end;
  for (std::uint64_t k = 0; k < chunks; ++k) {
    const std::uint64_t size = get<std::uint32_t>(arrays, compact_fixed_bytes + 4 * k);
    const std::uint64_t vertices =
        std::min<std::uint64_t>(frame.chunk_vertices, count - k * frame.chunk_vertices);
    if (size == 0 || vertices > 8 * size) return bad_frame("a compact chunk is too short");
    end += padded(size);
    if (end > arrays.size()) return bad_frame("compact chunks run past the frame");
  }
  if (end != arrays.size()) {
    return bad_frame("frame has " + std::to_string(arrays.size()) +
                     " bytes of compact arrays, its chunks say " + std::to_string(end));
  }
  c.q.resize(4 * std::size_t{count});
  std::size_t at = table_end;
  for (std::uint64_t k = 0; k < chunks; ++k) {
    const std::size_t size = get<std::uint32_t>(arrays, compact_fixed_bytes + 4 * k);
    const std::size_t begin = k * frame.chunk_vertices;
    const std::size_t vertices = std::min<std::size_t>(frame.chunk_vertices, count - begin);
    const auto* data = reinterpret_cast<const unsigned char*>(arrays.data() + at);
    if (meshopt_decodeVertexBuffer(c.q.data() + 4 * begin, vertices, compact_vertex_bytes, data,
                                   size) != 0) {
      return bad_frame("compact chunk " + std::to_string(k) + " is not valid codec data");
    }
    for (std::size_t i = at + size; i < at + padded(size); ++i) {
      if (arrays[i] != '\0') return bad_frame("compact chunk padding is not zero");
    }
    at += padded(size);
  }
  for (std::size_t k = 0; k < count; ++k) {
    if (c.q[4 * k + 3] != 0) return bad_frame("compact vertex padding is not zero");
    for (int a = 0; a < 3; ++a) {
      if (c.q[4 * k + a] == -32768) return bad_frame("compact offset -32768");
    }
  }
  return frame;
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

namespace {

/// The quantisation of one frame: steps and their inverses (PROTOCOL.md 2, COMPACT).
struct Quantiser {
  std::array<float, 3> step{};
  float inverse[3] = {0, 0, 0};
  float q_max = 0;
};

void check_range(std::span<const float> base, std::span<const float> positions, std::uint32_t first,
                 std::uint32_t count, int bits, const char* who) {
  if (bits < 2 || bits > 16) throw std::invalid_argument(std::string(who) + ": bits not in 2..16");
  if (base.size() != positions.size() || base.size() % 3 != 0 ||
      std::uint64_t{first} + count > base.size() / 3) {
    throw std::invalid_argument(std::string(who) + ": arrays and range do not match");
  }
}

/// Stage 1: each axis' largest |offset| over n vertices from b to p (max-combined into
/// `largest`); false when an offset is NaN or infinite.
bool largest_offsets(const float* b, const float* p, std::size_t n, float largest[3]) {
  bool finite = true;
  for (std::size_t k = 0; k < n; ++k) {
    for (std::size_t a = 0; a < 3; ++a) {
      const float d = std::fabs(p[3 * k + a] - b[3 * k + a]);
      finite &= d <= std::numeric_limits<float>::max();
      largest[a] = d > largest[a] ? d : largest[a];
    }
  }
  return finite;
}

/// Stage 2: the steps; nullopt when one is not finite.
std::optional<Quantiser> make_quantiser(const float largest[3], int bits) {
  Quantiser z;
  z.q_max = static_cast<float>((1 << (bits - 1)) - 1);
  for (std::size_t a = 0; a < 3; ++a) {
    z.step[a] = largest[a] / z.q_max;
    z.inverse[a] = z.step[a] > 0 ? 1.0f / z.step[a] : 0.0f;
    // A step that overflows, or one so small (subnormal) that its inverse does.
    if (!std::isfinite(z.step[a]) || !std::isfinite(z.inverse[a])) return std::nullopt;
  }
  return z;
}

/// Stage 3: q = offset / step rounded to nearest (halves away from zero), within +-q_max, and
/// the padding 0: four int16 a vertex into q.
void quantise(const Quantiser& z, const float* b, const float* p, std::size_t n, std::int16_t* q) {
  for (std::size_t k = 0; k < n; ++k) {
    for (std::size_t a = 0; a < 3; ++a) {
      const float scaled =
          std::min(std::max((p[3 * k + a] - b[3 * k + a]) * z.inverse[a], -z.q_max), z.q_max);
      q[4 * k + a] = static_cast<std::int16_t>(scaled + std::copysign(0.5f, scaled));
    }
    q[4 * k + 3] = 0;
  }
}

/// Stage 4: one chunk's n vertices (q: 4n int16) coded.
std::vector<unsigned char> code_chunk(const std::int16_t* q, std::size_t n) {
  std::vector<unsigned char> coded(meshopt_encodeVertexBufferBound(n, compact_vertex_bytes));
  coded.resize(meshopt_encodeVertexBuffer(coded.data(), coded.size(), q, n, compact_vertex_bytes));
  return coded;
}

/// Stage 5: the frame of coded chunks.
std::string assemble_compact(std::string_view mesh, std::uint64_t revision,
                             std::uint64_t base_revision, std::uint32_t vertex_count,
                             std::uint32_t first, std::size_t count,
                             const std::array<float, 3>& step, std::uint32_t chunk_vertices,
                             const std::vector<std::vector<unsigned char>>& coded) {
  std::size_t array_bytes = compact_fixed_bytes + 4 * coded.size();
  for (const auto& chunk : coded) array_bytes += padded(chunk.size());
  std::string out = start_frame(FrameType::compact, mesh, revision, base_revision, vertex_count,
                                static_cast<std::uint32_t>(count), array_bytes);
  std::size_t at = frame_header_size(mesh.size());
  put<std::uint32_t>(out, at, first);
  put<std::uint32_t>(out, at + 4, chunk_vertices);
  for (int a = 0; a < 3; ++a) put<float>(out, at + 8 + 4 * a, step[a]);
  at += compact_fixed_bytes;
  for (const auto& chunk : coded) {
    put<std::uint32_t>(out, at, static_cast<std::uint32_t>(chunk.size()));
    at += 4;
  }
  for (const auto& chunk : coded) {
    copy_bytes(out.data() + at, chunk.data(), chunk.size());
    at += padded(chunk.size());
  }
  return out;
}

void check_chunking(std::uint32_t vertex_count, std::uint64_t first, std::size_t count,
                    std::uint32_t chunk_vertices) {
  if (count == 0 || count > vertex_count || first + count > vertex_count || chunk_vertices == 0 ||
      chunk_vertices > max_chunk_vertices) {
    throw std::invalid_argument("encode_compact_frame: range or chunk size invalid");
  }
}

}  // namespace

std::optional<CompactOffsets> quantize_offsets(std::span<const float> base,
                                               std::span<const float> positions,
                                               std::uint32_t first, std::uint32_t count, int bits) {
  check_range(base, positions, first, count, bits, "quantize_offsets");
  const float* b = base.data() + 3 * std::size_t{first};
  const float* p = positions.data() + 3 * std::size_t{first};
  float largest[3] = {0, 0, 0};
  if (!largest_offsets(b, p, count, largest)) return std::nullopt;
  const auto z = make_quantiser(largest, bits);
  if (!z) return std::nullopt;
  CompactOffsets out;
  out.first = first;
  out.step = z->step;
  out.q.resize(4 * std::size_t{count});
  quantise(*z, b, p, count, out.q.data());
  return out;
}

std::string encode_compact_frame(std::string_view mesh, std::uint64_t revision,
                                 std::uint64_t base_revision, std::uint32_t vertex_count,
                                 const CompactOffsets& offsets, std::uint32_t chunk_vertices) {
  const std::size_t count = offsets.q.size() / 4;
  if (offsets.q.size() % 4 != 0) throw std::invalid_argument("encode_compact_frame: q size");
  check_chunking(vertex_count, offsets.first, count, chunk_vertices);
  for (const float step : offsets.step) {
    if (!std::isfinite(step) || step < 0) {
      throw std::invalid_argument("encode_compact_frame: a step is not finite and >= 0");
    }
  }
  for (std::size_t k = 0; k < count; ++k) {
    if (offsets.q[4 * k + 3] != 0 || offsets.q[4 * k] == -32768 || offsets.q[4 * k + 1] == -32768 ||
        offsets.q[4 * k + 2] == -32768) {
      throw std::invalid_argument("encode_compact_frame: q out of range or padding not zero");
    }
  }
  std::vector<std::vector<unsigned char>> coded(chunk_count(count, chunk_vertices));
  tbb::parallel_for(std::size_t{0}, coded.size(), [&](std::size_t c) {
    const std::size_t begin = c * chunk_vertices;
    coded[c] = code_chunk(offsets.q.data() + 4 * begin,
                          std::min<std::size_t>(chunk_vertices, count - begin));
  });
  return assemble_compact(mesh, revision, base_revision, vertex_count, offsets.first, count,
                          offsets.step, chunk_vertices, coded);
}

std::optional<std::string> encode_compact_frame(std::string_view mesh, std::uint64_t revision,
                                                std::uint64_t base_revision,
                                                std::span<const float> base,
                                                std::span<const float> positions,
                                                std::uint32_t first, std::uint32_t count,
                                                const CompactOptions& options) {
  check_range(base, positions, first, count, options.bits, "encode_compact_frame");
  const auto vertex_count = static_cast<std::uint32_t>(base.size() / 3);
  check_chunking(vertex_count, first, count, options.chunk_vertices);
  const std::size_t chunk = options.chunk_vertices;
  const std::size_t chunks = chunk_count(count, chunk);
  const float* b = base.data() + 3 * std::size_t{first};
  const float* p = positions.data() + 3 * std::size_t{first};
  // Stage 1 per chunk in parallel, then the steps; stages 3 and 4 per chunk in parallel, each
  // quantising into a buffer of its own that stays in cache for the codec.
  std::vector<std::array<float, 3>> largest(chunks, std::array<float, 3>{0, 0, 0});
  std::vector<char> finite(chunks, 1);
  tbb::parallel_for(std::size_t{0}, chunks, [&](std::size_t c) {
    const std::size_t begin = c * chunk, n = std::min(chunk, count - begin);
    finite[c] = largest_offsets(b + 3 * begin, p + 3 * begin, n, largest[c].data());
  });
  float all[3] = {0, 0, 0};
  for (std::size_t c = 0; c < chunks; ++c) {
    if (!finite[c]) return std::nullopt;
    for (std::size_t a = 0; a < 3; ++a) all[a] = std::max(all[a], largest[c][a]);
  }
  const auto z = make_quantiser(all, options.bits);
  if (!z) return std::nullopt;
  std::vector<std::vector<unsigned char>> coded(chunks);
  tbb::parallel_for(std::size_t{0}, chunks, [&](std::size_t c) {
    thread_local std::vector<std::int16_t> q;
    const std::size_t begin = c * chunk, n = std::min(chunk, count - begin);
    q.resize(4 * n);
    quantise(*z, b + 3 * begin, p + 3 * begin, n, q.data());
    coded[c] = code_chunk(q.data(), n);
  });
  return assemble_compact(mesh, revision, base_revision, vertex_count, first, count, z->step,
                          options.chunk_vertices, coded);
}

bool apply_compact(const DecodedFrame& frame, std::span<const float> base, std::span<float> out) {
  const std::size_t values = 3 * std::size_t{frame.vertex_count};
  const CompactOffsets& c = frame.compact;
  const std::size_t count = c.q.size() / 4;
  if (frame.type != FrameType::compact || base.size() != values || out.size() != values ||
      std::uint64_t{c.first} + count > frame.vertex_count) {
    return false;
  }
  // Finite everywhere when the largest |base| + |q| step of each axis is: |q| <= 32767.
  const float* b = base.data() + 3 * std::size_t{c.first};
  float largest[3] = {0, 0, 0};
  bool finite = true;
  for (std::size_t k = 0; k < count; ++k) {
    for (std::size_t a = 0; a < 3; ++a) {
      const float v = std::fabs(b[3 * k + a]);
      finite &= v <= std::numeric_limits<float>::max();
      largest[a] = std::max(largest[a], v);
    }
  }
  for (std::size_t a = 0; a < 3; ++a) {
    finite &= static_cast<double>(largest[a]) + 32767.0 * c.step[a] <=
              static_cast<double>(std::numeric_limits<float>::max());
  }
  if (!finite) return false;
  if (out.data() != base.data()) std::copy(base.begin(), base.end(), out.begin());
  float* o = out.data() + 3 * std::size_t{c.first};
  const std::int16_t* q = c.q.data();
  for (std::size_t k = 0; k < count; ++k) {
    o[3 * k] += static_cast<float>(q[4 * k]) * c.step[0];
    o[3 * k + 1] += static_cast<float>(q[4 * k + 1]) * c.step[1];
    o[3 * k + 2] += static_cast<float>(q[4 * k + 2]) * c.step[2];
  }
  return true;
}

Result<DecodedFrame> decode_frame(std::string_view bytes) {
  if (bytes.size() < 12) return bad_frame("frame shorter than its fixed header (12 bytes)");
  if (std::memcmp(bytes.data(), magic, 4) != 0) return bad_frame("bad magic (expected DFMD)");
  if (get<std::uint8_t>(bytes, 4) != frame_version) {
    return bad_frame("unsupported frame version " + std::to_string(get<std::uint8_t>(bytes, 4)));
  }
  const auto type_byte = get<std::uint8_t>(bytes, 5);
  if (type_byte < 1 || type_byte > 4) {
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
  if (frame.type == FrameType::compact) {
    if (frame.base_revision >= frame.revision) {
      return bad_frame("compact base_revision is not before its revision");
    }
    return decode_compact(std::move(frame), count, bytes.substr(header));
  }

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
    case FrameType::compact:
      break;  // decoded above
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
    case FrameType::compact:
      break;  // decoded above
  }
  if (!all_finite(frame.positions)) return bad_frame("a position is not finite");
  return frame;
}

}  // namespace deformd::protocol
