#include "protocol/frames.hpp"

#include <gtest/gtest.h>

#include <cmath>
#include <cstring>
#include <limits>
#include <random>
#include <stdexcept>
#include <string>
#include <vector>

namespace deformd::protocol {
namespace {

struct Sample {
  std::vector<float> positions;
  std::vector<std::uint32_t> triangles;
};

Sample sample(std::uint32_t vertices) {
  Sample s;
  for (std::uint32_t i = 0; i < 3 * vertices; ++i) s.positions.push_back(0.25f * i - 3.0f);
  for (std::uint32_t i = 0; i + 2 < vertices; ++i) {
    s.triangles.insert(s.triangles.end(), {i, i + 1, i + 2});
  }
  return s;
}

/// `base` moved by a smooth field (a turn about z growing with z), as a twist moves a mesh.
std::vector<float> twisted(const std::vector<float>& base, float angle) {
  std::vector<float> out = base;
  for (std::size_t i = 0; i < base.size() / 3; ++i) {
    const float t = angle * base[3 * i + 2] * 0.01f;
    const float x = base[3 * i], y = base[3 * i + 1];
    out[3 * i] = std::cos(t) * x - std::sin(t) * y;
    out[3 * i + 1] = std::sin(t) * x + std::cos(t) * y;
  }
  return out;
}

/// Points on a helix-like strip: neighbours in index order are neighbours in space.
std::vector<float> strip(std::uint32_t vertices) {
  std::vector<float> out;
  for (std::uint32_t i = 0; i < vertices; ++i) {
    out.insert(out.end(), {std::cos(0.01f * i) * (2.0f + (i % 7) * 0.01f),
                           std::sin(0.01f * i) * 2.0f, 0.05f * i});
  }
  return out;
}

std::string compact_frame(std::string_view mesh, std::uint64_t revision, std::uint64_t base,
                          std::uint32_t vertices, std::uint32_t first, std::uint32_t count,
                          std::uint32_t chunk) {
  const std::vector<float> rest = strip(vertices);
  const auto offsets = quantize_offsets(rest, twisted(rest, 0.7f), first, count);
  return encode_compact_frame(mesh, revision, base, vertices, *offsets, chunk);
}

std::vector<std::string> frames_of_every_type() {
  const Sample s = sample(9);
  const std::vector<std::uint32_t> ids{0, 3, 8};
  return {encode_triangles_frame("pillar", 4, 9, s.triangles),
          encode_positions_frame("m", 4, s.positions),
          encode_delta_frame("mesh-12.a_b", 5, 4, s.positions, ids),
          encode_delta_frame("abcd", 2, 1, s.positions, {}),
          compact_frame("twist", 6, 3, 40, 5, 30, 12),
          compact_frame("m", 2, 1, 9, 0, 9, 32768)};
}

// A decoded frame must satisfy everything the decoder promises, whatever its input.
void expect_invariants(const DecodedFrame& f) {
  EXPECT_TRUE(is_valid_mesh_id(f.mesh));
  switch (f.type) {
    case FrameType::triangles:
      EXPECT_EQ(f.indices.size() % 3, 0u);
      for (auto i : f.indices) EXPECT_LT(i, f.vertex_count);
      EXPECT_TRUE(f.positions.empty());
      break;
    case FrameType::positions:
      EXPECT_EQ(f.positions.size(), 3u * f.vertex_count);
      EXPECT_TRUE(f.indices.empty());
      break;
    case FrameType::delta:
      EXPECT_EQ(f.positions.size(), 3 * f.indices.size());
      for (std::size_t k = 0; k < f.indices.size(); ++k) {
        EXPECT_LT(f.indices[k], f.vertex_count);
        if (k) {
          EXPECT_GT(f.indices[k], f.indices[k - 1]);
        }
      }
      EXPECT_LT(f.base_revision, f.revision);
      break;
    case FrameType::compact: {
      EXPECT_TRUE(f.indices.empty());
      EXPECT_TRUE(f.positions.empty());
      EXPECT_LT(f.base_revision, f.revision);
      const std::size_t count = f.compact.q.size() / 4;
      EXPECT_EQ(f.compact.q.size() % 4, 0u);
      EXPECT_GE(count, 1u);
      EXPECT_LE(f.compact.first + count, f.vertex_count);
      EXPECT_GE(f.chunk_vertices, 1u);
      for (float step : f.compact.step) {
        EXPECT_TRUE(std::isfinite(step));
        EXPECT_GE(step, 0.0f);
      }
      for (std::size_t k = 0; k < count; ++k) {
        EXPECT_EQ(f.compact.q[4 * k + 3], 0);
        for (int a = 0; a < 3; ++a) EXPECT_NE(f.compact.q[4 * k + a], -32768);
      }
      // What it decodes to can be encoded again and gives the same offsets.
      const auto again = decode_frame(encode_compact_frame(
          f.mesh, f.revision, f.base_revision, f.vertex_count, f.compact, f.chunk_vertices));
      EXPECT_TRUE(again.ok());
      if (again.ok()) {
        EXPECT_EQ(again.value().compact.q, f.compact.q);
      }
      break;
    }
  }
  for (float v : f.positions) EXPECT_TRUE(std::isfinite(v));
}

TEST(Frames, MeshIds) {
  EXPECT_TRUE(is_valid_mesh_id("bunny"));
  EXPECT_TRUE(is_valid_mesh_id("A-z_0.9"));
  EXPECT_TRUE(is_valid_mesh_id(std::string(64, 'a')));
  EXPECT_FALSE(is_valid_mesh_id(""));
  EXPECT_FALSE(is_valid_mesh_id(std::string(65, 'a')));
  EXPECT_FALSE(is_valid_mesh_id(".hidden"));
  EXPECT_FALSE(is_valid_mesh_id("a/b"));
  EXPECT_FALSE(is_valid_mesh_id("a b"));
  EXPECT_FALSE(is_valid_mesh_id("..%2f"));
}

TEST(Frames, DocumentedDeltaExampleIsByteExact) {
  // The example of PROTOCOL.md section 2: mesh "pillar", vertex 5 to (1, 2, 3), revision 3.
  std::vector<float> positions(3 * 1090, 0.0f);
  positions[15] = 1.0f;
  positions[16] = 2.0f;
  positions[17] = 3.0f;
  const std::vector<std::uint32_t> ids{5};
  const std::string frame = encode_delta_frame("pillar", 3, 2, positions, ids);
  const unsigned char expected[60] = {
      0x44, 0x46, 0x4d, 0x44, 0x01, 0x03, 0x00, 0x00, 0x06, 0x00, 0x00, 0x00, 0x70, 0x69, 0x6c,
      0x6c, 0x61, 0x72, 0x00, 0x00, 0x03, 0x00, 0x00, 0x00, 0x00, 0x00, 0x00, 0x00, 0x02, 0x00,
      0x00, 0x00, 0x00, 0x00, 0x00, 0x00, 0x42, 0x04, 0x00, 0x00, 0x01, 0x00, 0x00, 0x00, 0x05,
      0x00, 0x00, 0x00, 0x00, 0x00, 0x80, 0x3f, 0x00, 0x00, 0x00, 0x40, 0x00, 0x00, 0x40, 0x40};
  ASSERT_EQ(frame.size(), sizeof expected);
  EXPECT_EQ(std::memcmp(frame.data(), expected, sizeof expected), 0);
  EXPECT_EQ(frame_header_size(6), 44u);
}

TEST(Frames, RoundTripEveryType) {
  const Sample s = sample(9);
  {
    const auto r = decode_frame(encode_triangles_frame("pillar", 4, 9, s.triangles));
    ASSERT_TRUE(r.ok()) << r.error().message;
    EXPECT_EQ(r.value().type, FrameType::triangles);
    EXPECT_EQ(r.value().mesh, "pillar");
    EXPECT_EQ(r.value().revision, 4u);
    EXPECT_EQ(r.value().vertex_count, 9u);
    EXPECT_EQ(r.value().indices, s.triangles);
  }
  {
    const auto r = decode_frame(encode_positions_frame("m", 7, s.positions));
    ASSERT_TRUE(r.ok()) << r.error().message;
    EXPECT_EQ(r.value().type, FrameType::positions);
    EXPECT_EQ(r.value().revision, 7u);
    EXPECT_EQ(r.value().base_revision, 7u);
    EXPECT_EQ(r.value().positions, s.positions);
  }
  {
    const std::vector<std::uint32_t> ids{1, 2, 8};
    const auto r = decode_frame(encode_delta_frame("mesh-1", 9, 8, s.positions, ids));
    ASSERT_TRUE(r.ok()) << r.error().message;
    EXPECT_EQ(r.value().type, FrameType::delta);
    EXPECT_EQ(r.value().base_revision, 8u);
    EXPECT_EQ(r.value().indices, ids);
    ASSERT_EQ(r.value().positions.size(), 9u);
    for (std::size_t k = 0; k < ids.size(); ++k) {
      for (int c = 0; c < 3; ++c) {
        EXPECT_EQ(r.value().positions[3 * k + c], s.positions[3 * ids[k] + c]);
      }
    }
  }
}

TEST(Frames, HeaderKeepsArraysFourByteAligned) {
  for (std::size_t length = 1; length <= max_mesh_id_length; ++length) {
    EXPECT_EQ(frame_header_size(length) % 4, 0u);
    EXPECT_GE(frame_header_size(length), 36 + length);
  }
}

TEST(Frames, EveryTruncationIsRejected) {
  for (const std::string& frame : frames_of_every_type()) {
    ASSERT_TRUE(decode_frame(frame).ok());
    for (std::size_t n = 0; n < frame.size(); ++n) {
      const auto r = decode_frame(std::string_view(frame).substr(0, n));
      EXPECT_FALSE(r.ok()) << "prefix of " << n << " of " << frame.size() << " bytes accepted";
      if (!r.ok()) {
        EXPECT_EQ(r.error().code, "bad_frame");
      }
    }
    EXPECT_FALSE(decode_frame(frame + '\0').ok()) << "trailing byte accepted";
  }
}

TEST(Frames, EverySingleByteCorruptionIsSafe) {
  for (const std::string& frame : frames_of_every_type()) {
    for (std::size_t i = 0; i < frame.size(); ++i) {
      for (int value : {0x00, 0x01, 0x7f, 0x80, 0xff}) {
        std::string bad = frame;
        bad[i] = static_cast<char>(value);
        const auto r = decode_frame(bad);
        if (r.ok()) expect_invariants(r.value());
      }
    }
  }
}

TEST(Frames, RandomCorruptionsAreSafe) {
  std::mt19937 rng(12345);
  const auto frames = frames_of_every_type();
  int rejected = 0;
  for (int trial = 0; trial < 20000; ++trial) {
    std::string bad = frames[trial % frames.size()];
    const int flips = 1 + static_cast<int>(rng() % 4);
    for (int k = 0; k < flips; ++k) bad[rng() % bad.size()] = static_cast<char>(rng());
    if (rng() % 8 == 0) bad.resize(rng() % (bad.size() + 1));
    const auto r = decode_frame(bad);
    if (r.ok()) {
      expect_invariants(r.value());
    } else {
      ++rejected;
    }
  }
  EXPECT_GT(rejected, 10000);  // most corruptions are caught, not silently accepted
}

TEST(Frames, RejectsSpecificLies) {
  const Sample s = sample(4);
  const std::string ok = encode_positions_frame("m", 1, s.positions);
  const std::size_t at = 12 + 4;  // after the padded id "m"
  auto with = [&](std::size_t offset, std::uint32_t value) {
    std::string f = ok;
    std::memcpy(f.data() + offset, &value, 4);
    return f;
  };
  EXPECT_FALSE(decode_frame(with(at + 16, 0xffffffffu)).ok());  // V huge: size mismatch
  EXPECT_FALSE(decode_frame(with(at + 20, 3)).ok());            // count != V
  EXPECT_FALSE(decode_frame(with(8, 0)).ok());                  // empty id
  EXPECT_FALSE(decode_frame(with(8, 0x40000000u)).ok());        // huge id length
  std::string nan = ok;
  const float q = std::numeric_limits<float>::quiet_NaN();
  std::memcpy(nan.data() + frame_header_size(1), &q, 4);
  EXPECT_FALSE(decode_frame(nan).ok());

  const std::vector<std::uint32_t> unordered{2, 1};
  EXPECT_FALSE(decode_frame(encode_delta_frame("m", 2, 1, s.positions, unordered)).ok());
  const std::vector<std::uint32_t> out_of_range{1, 4};
  EXPECT_FALSE(decode_frame(encode_delta_frame("m", 2, 1, s.positions, out_of_range)).ok());
  const std::vector<std::uint32_t> triangle_out_of_range{0, 1, 4};
  EXPECT_FALSE(decode_frame(encode_triangles_frame("m", 1, 4, triangle_out_of_range)).ok());
}

TEST(Frames, CompactDecodesWithinHalfAStepAndLeavesTheRestExact) {
  constexpr std::uint32_t vertices = 20000, first = 3000, count = 15000;
  const std::vector<float> base = strip(vertices);
  std::vector<float> moved = twisted(base, 1.3f);
  // Outside the range nothing moves; inside it, one vertex stays put.
  for (std::uint32_t i = 0; i < vertices; ++i) {
    if (i < first || i >= first + count || i == first + 77) {
      for (int a = 0; a < 3; ++a) moved[3 * i + a] = base[3 * i + a];
    }
  }
  for (int bits : {8, 12, 16}) {
    const auto offsets = quantize_offsets(base, moved, first, count, bits);
    ASSERT_TRUE(offsets.has_value());
    const std::string bytes = encode_compact_frame("scan", 12, 10, vertices, *offsets, 4096);
    const auto r = decode_frame(bytes);
    ASSERT_TRUE(r.ok()) << r.error().message;
    const DecodedFrame& f = r.value();
    EXPECT_EQ(f.type, FrameType::compact);
    EXPECT_EQ(f.revision, 12u);
    EXPECT_EQ(f.base_revision, 10u);
    EXPECT_EQ(f.vertex_count, vertices);
    EXPECT_EQ(f.compact.first, first);
    EXPECT_EQ(f.compact.q, offsets->q);
    // The twist is about z: nothing moves along it.
    EXPECT_EQ(f.compact.step[2], 0.0f);
    std::vector<float> out(base.size(), -1.0f);
    ASSERT_TRUE(apply_compact(f, base, out));
    for (std::uint32_t i = 0; i < vertices; ++i) {
      for (int a = 0; a < 3; ++a) {
        const float got = out[3 * i + a], want = moved[3 * i + a];
        if (i < first || i >= first + count || i == first + 77) {
          EXPECT_EQ(got, base[3 * i + a]) << "vertex " << i;  // exact, bit for bit
        } else {
          const float bound = 0.5f * f.compact.step[a] * 1.0001f +
                              4 * std::numeric_limits<float>::epsilon() * std::fabs(want);
          EXPECT_LE(std::fabs(got - want), bound) << "vertex " << i << " axis " << a;
        }
      }
    }
    // A smooth field codes to well under the 8 bytes a vertex of its int16 offsets.
    EXPECT_LT(bytes.size(), std::size_t{6} * count) << bits << " bits";
  }
  // From the positions in one pass: the same bytes as quantising, then encoding.
  for (std::uint32_t chunk : {1u, 999u, 4096u, 1u << 20}) {
    const auto once = encode_compact_frame("scan", 12, 10, base, moved, first, count, {12, chunk});
    ASSERT_TRUE(once.has_value());
    EXPECT_EQ(*once, encode_compact_frame("scan", 12, 10, vertices,
                                          *quantize_offsets(base, moved, first, count), chunk));
  }
  // In place (base and out the same array).
  const auto offsets = quantize_offsets(base, moved, first, count);
  const auto f = decode_frame(encode_compact_frame("scan", 2, 1, vertices, *offsets));
  ASSERT_TRUE(f.ok());
  std::vector<float> in_place = base, copied(base.size());
  ASSERT_TRUE(apply_compact(f.value(), in_place, in_place));
  ASSERT_TRUE(apply_compact(f.value(), base, copied));
  EXPECT_EQ(in_place, copied);
}

TEST(Frames, CompactRefusesWhatItCannotCarry) {
  const std::vector<float> base = strip(10);
  std::vector<float> far = base;
  far[0] = 3e38f;
  std::vector<float> far_base = base;
  far_base[0] = -3e38f;
  EXPECT_FALSE(quantize_offsets(far_base, far, 0, 10).has_value());  // offset overflows
  EXPECT_FALSE(encode_compact_frame("m", 2, 1, far_base, far, 0, 10).has_value());
  std::vector<float> nan = base;
  nan[4] = std::numeric_limits<float>::quiet_NaN();
  EXPECT_FALSE(quantize_offsets(base, nan, 0, 10).has_value());
  EXPECT_FALSE(encode_compact_frame("m", 2, 1, base, nan, 0, 10).has_value());
  // Offsets so small that the step is subnormal and its inverse overflows.
  std::vector<float> zero_base = base, tiny = base;
  zero_base[0] = 0.0f;
  tiny[0] = 1e-40f;
  EXPECT_FALSE(quantize_offsets(zero_base, tiny, 0, 10).has_value());
  EXPECT_FALSE(encode_compact_frame("m", 2, 1, zero_base, tiny, 0, 10).has_value());
  EXPECT_THROW(encode_compact_frame("m", 2, 1, base, base, 0, 10, {12, 0}), std::invalid_argument);
  EXPECT_THROW(encode_compact_frame("m", 2, 1, base, base, 0, 0), std::invalid_argument);
  EXPECT_THROW(quantize_offsets(base, base, 5, 6), std::invalid_argument);
  EXPECT_THROW(quantize_offsets(base, base, 0, 10, 17), std::invalid_argument);
  EXPECT_THROW(quantize_offsets(base, strip(11), 0, 10), std::invalid_argument);
  const auto offsets = quantize_offsets(base, twisted(base, 1), 0, 10);
  ASSERT_TRUE(offsets.has_value());
  EXPECT_THROW(encode_compact_frame("m", 2, 1, 9, *offsets), std::invalid_argument);
  EXPECT_THROW(encode_compact_frame("m", 2, 1, 10, *offsets, 0), std::invalid_argument);
  CompactOffsets bad = *offsets;
  bad.q[3] = 1;
  EXPECT_THROW(encode_compact_frame("m", 2, 1, 10, bad), std::invalid_argument);
  bad = *offsets;
  bad.step[1] = -1;
  EXPECT_THROW(encode_compact_frame("m", 2, 1, 10, bad), std::invalid_argument);
  // apply_compact: another vertex count's base, or a result beyond float.
  const auto f = decode_frame(encode_compact_frame("m", 2, 1, 10, *offsets));
  ASSERT_TRUE(f.ok());
  std::vector<float> out(30, 0.0f), wrong(33, 0.0f);
  EXPECT_FALSE(apply_compact(f.value(), wrong, out));
  DecodedFrame huge = f.value();
  huge.compact.step = {3e38f, 3e38f, 3e38f};
  huge.compact.q[0] = 100;
  std::vector<float> kept(30, 7.0f);
  EXPECT_FALSE(apply_compact(huge, base, kept));
  EXPECT_EQ(kept, std::vector<float>(30, 7.0f));  // untouched
}

TEST(Frames, CompactRejectsSpecificLies) {
  const std::string ok = compact_frame("m", 5, 4, 100, 10, 80, 16);  // 5 chunks
  ASSERT_TRUE(decode_frame(ok).ok());
  const std::size_t at = frame_header_size(1);  // first, chunk, step[3], sizes[5]
  auto with = [&](std::size_t offset, std::uint32_t value) {
    std::string f = ok;
    std::memcpy(f.data() + offset, &value, 4);
    return f;
  };
  auto with_float = [&](std::size_t offset, float value) {
    std::string f = ok;
    std::memcpy(f.data() + offset, &value, 4);
    return f;
  };
  EXPECT_FALSE(decode_frame(with(at, 21)).ok());                  // first + N > V
  EXPECT_FALSE(decode_frame(with(at + 4, 0)).ok());               // chunk size 0
  EXPECT_FALSE(decode_frame(with(at + 4, (1u << 20) + 1)).ok());  // chunk size too big
  EXPECT_FALSE(decode_frame(with(at + 4, 32)).ok());              // other chunk count
  EXPECT_FALSE(decode_frame(with_float(at + 8, -1.0f)).ok());     // negative step
  EXPECT_FALSE(decode_frame(with_float(at + 12, std::numeric_limits<float>::infinity())).ok());
  EXPECT_FALSE(decode_frame(with(at + 20, 1)).ok());                   // chunk shorter than 16/8
  EXPECT_FALSE(decode_frame(with(at + 20, 0xfffffff0u)).ok());         // chunk past the frame
  EXPECT_FALSE(decode_frame(with(frame_header_size(1) - 4, 0)).ok());  // N = 0
  const std::size_t rev = 12 + 4;
  EXPECT_FALSE(decode_frame(with(rev + 8, 5)).ok());  // base_revision = revision
  // A claim of 2^20 vertices per chunk and 2^32-1 vertices: refused before anything is
  // allocated (the chunk sizes cannot cover it).
  std::string huge = with(at + 4, 1u << 20);
  std::uint32_t v = 0xffffffffu;
  std::memcpy(huge.data() + rev + 16, &v, 4);
  std::memcpy(huge.data() + rev + 20, &v, 4);
  EXPECT_FALSE(decode_frame(huge).ok());
}

TEST(Frames, DeltaIsSmallerRule) {
  EXPECT_TRUE(delta_is_smaller(0, 1));
  EXPECT_TRUE(delta_is_smaller(74, 100));
  EXPECT_FALSE(delta_is_smaller(75, 100));
  EXPECT_FALSE(delta_is_smaller(100, 100));
}

}  // namespace
}  // namespace deformd::protocol
