// server/request_id.hpp: which X-Request-Id values are kept, and the ids made otherwise.

#include "server/request_id.hpp"

#include <gtest/gtest.h>

#include <regex>
#include <set>

namespace deformd::server {
namespace {

TEST(RequestId, VisibleAsciiUpTo128IsKept) {
  for (const std::string& id :
       {std::string("a"), std::string("req-42"), std::string("0f1e2d3c-aaaa-bbbb-cccc-00000000"),
        std::string(128, 'x'), std::string("!~\"#")}) {
    EXPECT_TRUE(acceptable_request_id(id)) << id;
    EXPECT_EQ(request_id_for(id), id);
  }
  for (const std::string& id : {std::string(), std::string(129, 'x'), std::string("with space"),
                               std::string("tab\there"), std::string("new\nline"),
                               std::string("caf\xc3\xa9"), std::string("nul\0x", 5)}) {
    EXPECT_FALSE(acceptable_request_id(id)) << id;
  }
}

TEST(RequestId, OthersAreReplacedBySixteenHexDigitsEachNew) {
  const std::regex hex16("[0-9a-f]{16}");
  std::set<std::string> seen;
  for (int i = 0; i < 1000; ++i) {
    const std::string id = request_id_for(i % 2 ? "" : "bad id");
    EXPECT_TRUE(std::regex_match(id, hex16)) << id;
    seen.insert(id);
  }
  EXPECT_EQ(seen.size(), 1000u);
}

}  // namespace
}  // namespace deformd::server
