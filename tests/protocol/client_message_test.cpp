// parse_client_message and parse_command_body: how the server classifies what a client sends.

#include <gtest/gtest.h>

#include <string>

#include "protocol/client_message.hpp"

namespace deformd::protocol {
namespace {

using nlohmann::json;

ClientMessage parse(const std::string& text) {
  return parse_client_message(text, CommandLimits{});
}

TEST(ClientMessage, SessionRequestsAndCommandsAreTold) {
  const ClientMessage hello = parse(R"({"op":"hello","id":7})");
  ASSERT_FALSE(hello.error);
  ASSERT_TRUE(std::holds_alternative<SessionRequest>(hello.body));
  EXPECT_EQ(std::get<SessionRequest>(hello.body).request_id, 7);

  const ClientMessage move =
      parse(R"({"op":"move","mesh":"bunny","id":"m1","points":[{"id":2,"by":[0,0,1]}]})");
  ASSERT_FALSE(move.error) << move.error->message;
  const auto& command = std::get<CommandMessage>(move.body);
  EXPECT_EQ(command.mesh, "bunny");
  EXPECT_EQ(command.command.request_id, "m1");
  EXPECT_TRUE(std::holds_alternative<MoveCommand>(command.command.command.body));

  const ClientMessage plain = parse(R"({"op":"undo"})");
  ASSERT_FALSE(plain.error);
  EXPECT_FALSE(std::get<CommandMessage>(plain.body).mesh.has_value());
}

TEST(ClientMessage, OneRequestIdRuleForSessionRequestsAndCommands) {
  // Each id, in a session request and in a command: the same outcome (PROTOCOL.md 1.1).
  const std::string long_string(126, 'a');
  const std::pair<std::string, std::string> ids[] = {
      {R"("r1")", ""},
      {"7", ""},
      {"-2.5", ""},
      {"true", ""},
      {"false", ""},
      {"null", ""},
      {"\"" + long_string + "\"", ""},
      {"\"" + long_string + "a\"", "too_large"},
      {"[1]", "bad_argument"},
      {R"({"a":1})", "bad_argument"},
      {"[]", "bad_argument"},
  };
  for (const auto& [id, code] : ids) {
    for (const std::string& text :
         {R"({"op":"hello","id":)" + id + "}", R"({"op":"list","id":)" + id + "}",
          R"({"op":"undo","id":)" + id + "}",
          R"({"op":"move","points":[{"point":0,"by":[0,0,1]}],"id":)" + id + "}"}) {
      SCOPED_TRACE(text);
      const ClientMessage m = parse(text);
      if (code.empty()) {
        ASSERT_FALSE(m.error) << m.error->message;
        const json& got = std::holds_alternative<SessionRequest>(m.body)
                              ? std::get<SessionRequest>(m.body).request_id
                              : std::get<CommandMessage>(m.body).command.request_id;
        EXPECT_EQ(got, json::parse(id));
      } else {
        ASSERT_TRUE(m.error);
        EXPECT_EQ(m.error->code, code);
        EXPECT_EQ(m.error->message.substr(0, 4), "id: ");
      }
    }
  }
}

TEST(ClientMessage, RefusalsCarryTheCodeAndTheRequestId) {
  const std::pair<std::string, std::string> cases[] = {
      {"not json", "bad_json"},
      {"[1e400]", "bad_argument"},
      {"1e400", "bad_argument"},
      {"[]", "bad_json"},
      {R"({"id":1})", "unknown_op"},
      {R"({"op":7})", "unknown_op"},
      {R"({"op":"fly","id":"x"})", "unknown_op"},
      {R"({"op":"hello","version":1e400})", "bad_argument"},
      {R"({"op":"hello","version":3,"id":"x"})", "unsupported_version"},
      {R"({"op":"undo","mesh":"../x","id":"x"})", "bad_argument"},
      {R"({"op":"move","id":"x","points":[{"id":0,"by":[1e39,0,0]}]})", "bad_argument"},
      {R"({"op":"scale","id":0,"factor":1e39})", "bad_argument"},
  };
  for (const auto& [text, code] : cases) {
    SCOPED_TRACE(text);
    const ClientMessage m = parse(text);
    ASSERT_TRUE(m.error);
    EXPECT_EQ(m.error->code, code);
    EXPECT_TRUE(std::holds_alternative<std::monostate>(m.body));
    if (text.find("\"id\":\"x\"") != std::string::npos) {
      EXPECT_EQ(m.request_id, "x");
    }
  }
  CommandLimits small;
  small.max_text_bytes = 8;
  EXPECT_EQ(parse_client_message(R"({"op":"undo"})", small).error->code, "too_large");
}

TEST(CommandBatch, OneCommandOrABatchOfAtMostAThousand) {
  const CommandBatch one = parse_command_body(R"({"op":"reset","id":1})", CommandLimits{});
  ASSERT_FALSE(one.error);
  EXPECT_FALSE(one.batch);
  ASSERT_EQ(one.commands.size(), 1u);

  const CommandBatch empty = parse_command_body("[]", CommandLimits{});
  ASSERT_FALSE(empty.error);
  EXPECT_TRUE(empty.batch);
  EXPECT_TRUE(empty.commands.empty());

  std::string thousand = "[";
  for (int i = 0; i < 1000; ++i) thousand += std::string(i ? "," : "") + R"({"op":"undo"})";
  const CommandBatch full = parse_command_body(thousand + "]", CommandLimits{});
  ASSERT_FALSE(full.error);
  EXPECT_EQ(full.commands.size(), 1000u);
  const CommandBatch over = parse_command_body(thousand + R"(,{"op":"undo"}])", CommandLimits{});
  ASSERT_TRUE(over.error);
  EXPECT_EQ(over.error->code, "too_large");

  const CommandBatch bad = parse_command_body(
      R"([{"op":"reset"},{"op":"move","id":"q","points":[{"id":0,"by":[0,1e400,0]}]}])",
      CommandLimits{});
  ASSERT_TRUE(bad.error);
  EXPECT_EQ(bad.error->code, "bad_argument");
  EXPECT_EQ(bad.error->message, "[1].points[0].by[1]: number out of range");

  const CommandBatch bad_element =
      parse_command_body(R"([{"op":"reset"},{"op":"fly","id":"q"}])", CommandLimits{});
  ASSERT_TRUE(bad_element.error);
  EXPECT_EQ(bad_element.error_index, 1u);
  EXPECT_EQ(bad_element.request_id, "q");
}

}  // namespace
}  // namespace deformd::protocol
