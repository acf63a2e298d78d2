// protocol/weight_column.hpp: the buffers of GET /api/meshes/{id}/weights and POST
// /api/meshes/{id}/twist-region against their byte layout in PROTOCOL.md section 3, and their
// decoders against damaged input.

#include "protocol/weight_column.hpp"

#include <gtest/gtest.h>

#include <cmath>
#include <cstdint>
#include <limits>
#include <random>
#include <string>
#include <vector>

namespace deformd::protocol {
namespace {

/// Bytes from hex text ("44 57 ..."), spaces ignored.
std::string bytes_of(const std::string& hex) {
  std::string out;
  for (std::size_t i = 0; i < hex.size();) {
    if (hex[i] == ' ') {
      ++i;
      continue;
    }
    out.push_back(static_cast<char>(std::stoi(hex.substr(i, 2), nullptr, 16)));
    i += 2;
  }
  return out;
}

TEST(WeightColumn, BytesAreTheDocumentedLayout) {
  // Point 5; vertices 2 and 9 with weights 0.5 and 1.0: 12 + 8 * 2 = 28 bytes.
  const std::vector<std::uint32_t> vertices{2, 9};
  const std::vector<float> weights{0.5f, 1.0f};
  const std::string encoded = encode_weight_column(5, vertices, weights);
  EXPECT_EQ(encoded, bytes_of("44 57 47 54  05 00 00 00  02 00 00 00"  // "DWGT" K=5 n=2
                              "02 00 00 00  09 00 00 00"               // ids
                              "00 00 00 3f  00 00 80 3f"));            // 0.5 1.0
  const auto decoded = decode_weight_column(encoded);
  ASSERT_TRUE(decoded.ok()) << decoded.error().message;
  EXPECT_EQ(decoded.value().point, 5u);
  EXPECT_EQ(decoded.value().vertices, vertices);
  EXPECT_EQ(decoded.value().weights, weights);

  const std::string empty = encode_weight_column(4294967295u, {}, {});
  EXPECT_EQ(empty, bytes_of("44 57 47 54  ff ff ff ff  00 00 00 00"));
  ASSERT_TRUE(decode_weight_column(empty).ok());
  EXPECT_TRUE(decode_weight_column(empty).value().vertices.empty());
}

TEST(WeightColumn, ARandomColumnComesBackBitForBit) {
  std::mt19937 random(3);
  std::vector<std::uint32_t> vertices;
  std::vector<float> weights;
  for (std::uint32_t v = 0; v < 5000; ++v) {
    if (random() % 3 != 0) continue;
    vertices.push_back(v);
    weights.push_back(std::nextafter(0.0f, 1.0f) + float(random() % 1000) / 1000.0f);
  }
  const std::string encoded = encode_weight_column(77, vertices, weights);
  EXPECT_EQ(encoded.size(), 12 + 8 * vertices.size());
  const auto decoded = decode_weight_column(encoded);
  ASSERT_TRUE(decoded.ok()) << decoded.error().message;
  EXPECT_EQ(decoded.value().vertices, vertices);
  EXPECT_EQ(decoded.value().weights, weights);
}

TEST(WeightColumn, AnythingElseIsRefusedAndNothingThrows) {
  const std::string good = encode_weight_column(3, std::vector<std::uint32_t>{1, 4, 6},
                                                std::vector<float>{0.25f, 1, 0.5f});
  for (std::size_t cut = 0; cut < good.size(); ++cut) {
    EXPECT_FALSE(decode_weight_column(good.substr(0, cut)).ok()) << cut;
  }
  EXPECT_FALSE(decode_weight_column(good + '\0').ok());
  EXPECT_FALSE(decode_weight_column(good + std::string(8, '\0')).ok()) << "n says 3";
  std::string magic = good;
  magic[0] = 'X';
  EXPECT_EQ(decode_weight_column(magic).error().code, "bad_frame");
  const auto refused = [](const std::vector<std::uint32_t>& ids, const std::vector<float>& w) {
    return !decode_weight_column(encode_weight_column(0, ids, w)).ok();
  };
  EXPECT_TRUE(refused({4, 1}, {0.5f, 0.5f})) << "descending";
  EXPECT_TRUE(refused({4, 4}, {0.5f, 0.5f})) << "repeated";
  EXPECT_TRUE(refused({1}, {0.0f})) << "weight 0";
  EXPECT_TRUE(refused({1}, {-0.5f}));
  EXPECT_TRUE(refused({1}, {std::nextafter(1.0f, 2.0f)})) << "above 1";
  EXPECT_TRUE(refused({1}, {std::numeric_limits<float>::quiet_NaN()}));
  EXPECT_TRUE(refused({1}, {std::numeric_limits<float>::infinity()}));
  EXPECT_FALSE(refused({1}, {1.0f}));
  // Any byte of a good buffer flipped: an error or a buffer, never a throw; a huge n in a
  // short buffer allocates nothing.
  for (std::size_t i = 0; i < good.size(); ++i) {
    for (const unsigned char bit : {0x01, 0x10, 0x80}) {
      std::string damaged = good;
      damaged[i] = static_cast<char>(damaged[i] ^ bit);
      EXPECT_NO_THROW((void)decode_weight_column(damaged));
    }
  }
  std::string huge = good;
  huge[11] = '\x7f';
  EXPECT_FALSE(decode_weight_column(huge).ok());
}

TEST(TwistRegionBuffer, BytesAreTheDocumentedLayoutAndWeightsAreRoundedToFloat) {
  const std::vector<std::uint32_t> vertices{2, 9, 10};
  const std::vector<double> weights{0.5, 1.0, 1e-300};  // the last below float's range
  const std::string encoded = encode_twist_region(vertices, weights);
  EXPECT_EQ(encoded, bytes_of("44 54 57 52  00 00 00 00  03 00 00 00"     // "DTWR" 0 n=3
                              "02 00 00 00  09 00 00 00  0a 00 00 00"     // ids
                              "00 00 00 3f  00 00 80 3f  01 00 00 00"));  // 0.5 1.0 denorm_min
  const auto decoded = decode_twist_region(encoded);
  ASSERT_TRUE(decoded.ok()) << decoded.error().message;
  EXPECT_EQ(decoded.value().vertices, vertices);
  EXPECT_EQ(decoded.value().weights,
            (std::vector<float>{0.5f, 1.0f, std::numeric_limits<float>::denorm_min()}));
  EXPECT_EQ(encode_twist_region({}, {}), bytes_of("44 54 57 52  00 00 00 00  00 00 00 00"));
}

TEST(TwistRegionBuffer, AnythingElseIsRefused) {
  const std::string good =
      encode_twist_region(std::vector<std::uint32_t>{1, 4, 6}, std::vector<double>{0.25, 1, 0.5});
  ASSERT_TRUE(decode_twist_region(good).ok());
  for (std::size_t cut = 0; cut < good.size(); ++cut) {
    EXPECT_FALSE(decode_twist_region(good.substr(0, cut)).ok()) << cut;
  }
  EXPECT_FALSE(decode_twist_region(good + '\0').ok());
  std::string tagged = good;
  tagged[4] = 1;
  EXPECT_EQ(decode_twist_region(tagged).error().code, "bad_frame");
  // The two kinds are not mistaken for each other.
  EXPECT_FALSE(decode_weight_column(good).ok());
  EXPECT_FALSE(decode_twist_region(
                   encode_weight_column(0, std::vector<std::uint32_t>{1}, std::vector<float>{1.0f}))
                   .ok());
  EXPECT_FALSE(decode_twist_region(
                   encode_twist_region(std::vector<std::uint32_t>{3, 2}, std::vector<double>{1, 1}))
                   .ok())
      << "descending";
  for (std::size_t i = 0; i < good.size(); ++i) {
    std::string damaged = good;
    damaged[i] = static_cast<char>(damaged[i] ^ 0x80);
    EXPECT_NO_THROW((void)decode_twist_region(damaged));
  }
}

}  // namespace
}  // namespace deformd::protocol
