// server/http_download.hpp: entity tags, If-None-Match, Accept-Encoding and gzip. The gzip
// output is checked with the system's `gzip -dc` (an independent decoder; gzip is an essential
// package on Debian).

#include "server/http_download.hpp"

#include "server/gunzip.hpp"

#include <gtest/gtest.h>

#include <cstdint>
#include <random>
#include <string>
#include <string_view>

namespace deformd::server {
namespace {

using test::gunzip_with_system_gzip;

TEST(DownloadEtag, NamesMeshRevisionFormatBytesAndCoding) {
  EXPECT_EQ(download_etag("bunny", 12, "ply", 0x1a2b3c4d, false), "\"bunny.r12.ply.1a2b3c4d\"");
  EXPECT_EQ(download_etag("bunny", 12, "ply", 0x1a2b3c4d, true),
            "\"bunny.r12.ply.1a2b3c4d+gzip\"");
  EXPECT_EQ(download_etag("m", 0, "obj", 0, false), "\"m.r0.obj.00000000\"");
  EXPECT_NE(download_etag("m", 1, "obj", 5, false), download_etag("m", 1, "obj", 6, false));
  EXPECT_NE(download_etag("m", 1, "obj", 5, false), download_etag("m", 1, "off", 5, false));
}

TEST(IfNoneMatch, WeakComparisonOverAList) {
  const std::string tag = "\"bunny.r3.obj.0000abcd\"";
  EXPECT_TRUE(if_none_match_matches(tag, tag));
  EXPECT_TRUE(if_none_match_matches("*", tag));
  EXPECT_TRUE(if_none_match_matches("  *  ", tag));
  EXPECT_TRUE(if_none_match_matches("W/" + tag, tag));
  EXPECT_TRUE(if_none_match_matches("\"other\", " + tag + " ,\"x\"", tag));
  EXPECT_TRUE(if_none_match_matches("\"other\",W/" + tag, tag));
  EXPECT_FALSE(if_none_match_matches("", tag));
  EXPECT_FALSE(if_none_match_matches("\"bunny.r2.obj.0000abcd\"", tag));
  EXPECT_FALSE(if_none_match_matches("bunny.r3.obj.0000abcd", tag));  // unquoted: malformed
  EXPECT_FALSE(if_none_match_matches("\"bunny.r3.obj.0000abcd+gzip\"", tag));
  EXPECT_FALSE(if_none_match_matches(",,,", tag));
  EXPECT_FALSE(if_none_match_matches("W/", tag));
  EXPECT_FALSE(if_none_match_matches("\"", tag));
}

TEST(AcceptEncoding, GzipWithItsQValue) {
  EXPECT_TRUE(accepts_gzip("gzip"));
  EXPECT_TRUE(accepts_gzip("GZip"));
  EXPECT_TRUE(accepts_gzip("x-gzip"));
  EXPECT_TRUE(accepts_gzip("gzip, deflate, br"));
  EXPECT_TRUE(accepts_gzip("deflate;q=1.0, gzip;q=0.5"));
  EXPECT_TRUE(accepts_gzip("gzip ; q=0.001"));
  EXPECT_TRUE(accepts_gzip("*"));
  EXPECT_TRUE(accepts_gzip("identity, *;q=0.1"));
  EXPECT_FALSE(accepts_gzip(""));
  EXPECT_FALSE(accepts_gzip("identity"));
  EXPECT_FALSE(accepts_gzip("deflate, br"));
  EXPECT_FALSE(accepts_gzip("gzip;q=0"));
  EXPECT_FALSE(accepts_gzip("gzip;q=0.000"));
  EXPECT_FALSE(accepts_gzip("*;q=0"));
  EXPECT_FALSE(accepts_gzip("*, gzip;q=0"));  // named: its own q-value wins
  EXPECT_FALSE(accepts_gzip("gzip;q=2"));     // malformed q-values never accept
  EXPECT_FALSE(accepts_gzip("gzip;q=0.5000"));
  EXPECT_FALSE(accepts_gzip("gzip;q=abc"));
  EXPECT_FALSE(accepts_gzip("gzip;q="));
  EXPECT_FALSE(accepts_gzip("gzipped"));
}

TEST(Gzip, TheSystemsGzipDecodesItToTheSameBytes) {
  std::mt19937 random(7);
  std::string noise(200000, '\0');
  for (char& c : noise) c = static_cast<char>(random());
  std::string text;
  for (int i = 0; i < 20000; ++i) text += "v " + std::to_string(i * 0.25) + " 1.5 -2\n";
  for (const std::string& input : {std::string(), std::string("x"), noise, text}) {
    const std::string compressed = gzip_compress(input);
    ASSERT_GE(compressed.size(), 18u);  // header and trailer (RFC 1952)
    EXPECT_EQ(static_cast<unsigned char>(compressed[0]), 0x1f);
    EXPECT_EQ(static_cast<unsigned char>(compressed[1]), 0x8b);
    EXPECT_EQ(gunzip_with_system_gzip(compressed), input);
  }
  EXPECT_LT(gzip_compress(text).size(), text.size() / 3);
}

TEST(DownloadRevision, DecimalDigitsUpToTwoToTheSixtyFourMinusOne) {
  EXPECT_EQ(parse_download_revision("0"), 0u);
  EXPECT_EQ(parse_download_revision("42"), 42u);
  EXPECT_EQ(parse_download_revision("007"), 7u);
  EXPECT_EQ(parse_download_revision("18446744073709551615"), UINT64_MAX);
  EXPECT_EQ(parse_download_revision("000000000000000000000018446744073709551615"), UINT64_MAX);
  for (const char* bad : {"", "+1", "-1", " 1", "1 ", "1.0", "0x1", "1e2", "١", "two",
                          "18446744073709551616", "99999999999999999999999"}) {
    EXPECT_FALSE(parse_download_revision(bad).has_value()) << bad;
  }
  EXPECT_FALSE(parse_download_revision(std::string_view("1\0", 2)).has_value());
}

TEST(ContentDisposition, AnAttachmentNamedByMeshAndRevision) {
  EXPECT_EQ(download_disposition("scan_01.v2", 40, "ply"),
            "attachment; filename=\"scan_01.v2-r40.ply\"");
}

}  // namespace
}  // namespace deformd::server
