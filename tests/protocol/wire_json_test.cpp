// parse_wire_json: the one JSON entry every wire path shares. Never throws; names the field of
// a number beyond a double; bounds nesting and size; builds what nlohmann's own parser builds.

#include <gtest/gtest.h>

#include <string>

#include "protocol/wire_json.hpp"

namespace deformd::protocol {
namespace {

using nlohmann::json;

TEST(WireJson, BuildsTheSameValueAsNlohmann) {
  for (const std::string text :
       {R"({"op":"move","points":[{"id":3,"to":[0.1,2,-3e5]}],"gesture":null,"x":true})",
        R"([1,-2,3.5,"a\u00e9\n",{"k":[[],{}]},false,null])", R"("just a string")", "42",
        R"({"dup":1,"dup":2})", "18446744073709551615", "-9223372036854775808",
        "1.7976931348623157e308"}) {
    SCOPED_TRACE(text);
    const auto parsed = parse_wire_json(text);
    ASSERT_TRUE(parsed.ok()) << parsed.error().message;
    EXPECT_EQ(parsed.value(), json::parse(text));
    EXPECT_EQ(parsed.value().dump(), json::parse(text).dump());
  }
}

TEST(WireJson, NumbersBeyondADoubleNameTheirField) {
  const std::string digits400(400, '7');
  const std::pair<std::string, std::string> cases[] = {
      {"1e400", "(top level)"},
      {"-1e400", "(top level)"},
      {"[1e400]", "[0]"},
      {"[0,1,[2,1e309]]", "[2][1]"},
      {R"({"x":1e400})", "x"},
      {R"({"points":[{"id":0,"to":[0,-1e999,0]}]})", "points[0].to[1]"},
      {R"({"op":"hello","version":1e400})", "version"},
      {"{\"id\":" + digits400 + "}", "id"},
      {"[" + digits400 + "]", "[0]"},
  };
  for (const auto& [text, path] : cases) {
    SCOPED_TRACE(text.substr(0, 60));
    const auto parsed = parse_wire_json(text);
    ASSERT_FALSE(parsed.ok());
    EXPECT_EQ(parsed.error().code, "bad_argument");
    EXPECT_EQ(parsed.error().message, path + ": number out of range");
  }
  // Large but finite stays a number.
  EXPECT_TRUE(parse_wire_json("[1e308, -1e308, 4.9e-324, 1e-400]").ok());
}

TEST(WireJson, NestingSizeAndSyntaxAreBounded) {
  WireJsonLimits limits;
  limits.max_depth = 8;
  EXPECT_TRUE(parse_wire_json(std::string(8, '[') + std::string(8, ']'), limits).ok());
  const auto deep = parse_wire_json(std::string(9, '[') + std::string(9, ']'), limits);
  ASSERT_FALSE(deep.ok());
  EXPECT_EQ(deep.error().code, "bad_json");
  // The default bound is checked while parsing: a million brackets never recurse.
  const auto million = parse_wire_json(std::string(1'000'000, '['));
  ASSERT_FALSE(million.ok());
  EXPECT_EQ(million.error().code, "bad_json");
  // Brackets inside strings do not count.
  EXPECT_TRUE(parse_wire_json("[\"" + std::string(1000, '[') + "\"]").ok());

  limits = {};
  limits.max_bytes = 10;
  const auto big = parse_wire_json("[1,2,3,4,5,6]", limits);
  ASSERT_FALSE(big.ok());
  EXPECT_EQ(big.error().code, "too_large");

  for (const std::string text : {"", "{", "[1,", "{\"a\" 1}", "nul", "\"\xff\"", "[NaN]", "01",
                                 "{\"a\":1}x", "\"\\ud800\""}) {
    SCOPED_TRACE(text);
    const auto parsed = parse_wire_json(text);
    ASSERT_FALSE(parsed.ok());
    EXPECT_EQ(parsed.error().code, "bad_json");
    EXPECT_NE(parsed.error().message.find("line"), std::string::npos) << parsed.error().message;
  }
}

TEST(WireJson, SyntaxErrorMessagesAreValidUtf8WhateverTheInput) {
  // nlohmann's message quotes what it last read: here bytes that are not UTF-8.
  for (const std::string text : {"{\"op\":\"mo\xffve\",\"id\":\"\xc3\"}", "[\"\xc3\x28\"]",
                                 "\xfe\xff", "{\"a\":\"\xed\xa0\x80\"}"}) {
    const auto parsed = parse_wire_json(text);
    ASSERT_FALSE(parsed.ok());
    EXPECT_EQ(parsed.error().code, "bad_json");
    const json reply{{"error", {{"message", parsed.error().message}}}};
    EXPECT_NO_THROW(reply.dump(-1, ' ', false, json::error_handler_t::strict))
        << parsed.error().message;
  }
}

TEST(WireJson, EveryTruncationAndEveryByteFlipIsAnsweredWithoutThrowing) {
  const std::string text =
      R"({"op":"twist","from":[0,0,0.5],"to":[0,0,3.5],"angle":1.5e2,"mask":{"vertices":[1,2]},"id":"a\"b"})";
  for (std::size_t n = 0; n <= text.size(); ++n) {
    const auto parsed = parse_wire_json(text.substr(0, n));
    EXPECT_EQ(parsed.ok(), n == text.size()) << n;
  }
  for (std::size_t i = 0; i < text.size(); ++i) {
    for (const char c : {'\0', '9', 'e', '[', '{', '"', '\\', '\xff', '-'}) {
      std::string flipped = text;
      flipped[i] = c;
      const auto parsed = parse_wire_json(flipped);
      if (parsed.ok()) {
        EXPECT_NO_THROW(parsed.value().dump());
      }
    }
  }
}

}  // namespace
}  // namespace deformd::protocol
