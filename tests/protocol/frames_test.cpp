#include "protocol/frames.hpp"

#include <gtest/gtest.h>

#include <cmath>
#include <cstring>
#include <limits>
#include <random>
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

std::vector<std::string> frames_of_every_type() {
  const Sample s = sample(9);
  const std::vector<std::uint32_t> ids{0, 3, 8};
  return {encode_triangles_frame("pillar", 4, 9, s.triangles),
          encode_positions_frame("m", 4, s.positions),
          encode_delta_frame("mesh-12.a_b", 5, 4, s.positions, ids),
          encode_delta_frame("abcd", 2, 1, s.positions, {})};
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

TEST(Frames, DeltaIsSmallerRule) {
  EXPECT_TRUE(delta_is_smaller(0, 1));
  EXPECT_TRUE(delta_is_smaller(74, 100));
  EXPECT_FALSE(delta_is_smaller(75, 100));
  EXPECT_FALSE(delta_is_smaller(100, 100));
}

}  // namespace
}  // namespace deformd::protocol
