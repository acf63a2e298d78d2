// wire_message: the version 1 and HTTP shapes derived from a message built in version 2's.

#include "protocol/wire_form.hpp"

#include <gtest/gtest.h>

namespace deformd::protocol {
namespace {

using nlohmann::json;

const json pose2 = json::parse(R"({"point":12,"position":[1,2,3],"frame":[1,0,0,0,1,0,0,0,1]})");

TEST(WireForm, VersionTwoIsTheMessageAsBuilt) {
  const json m = {{"type", "state"}, {"mesh", "m"}, {"revision", 3}, {"points", {pose2}}};
  EXPECT_EQ(wire_message(m, WireForm::v2), m);
  EXPECT_EQ(wire_form_of(2), WireForm::v2);
  EXPECT_EQ(wire_form_of(1), WireForm::v1);
}

TEST(WireForm, VersionOneRepliesLoseTypeAndNamePointsById) {
  const json reply = {
      {"type", "reply"}, {"op", "rotate"}, {"ok", true}, {"revision", 6}, {"points", {pose2}}};
  const json v1 = wire_message(reply, WireForm::v1);
  EXPECT_EQ(v1, json::parse(R"({"op":"rotate","ok":true,"revision":6,
      "points":[{"id":12,"position":[1,2,3],"frame":[1,0,0,0,1,0,0,0,1]}]})"));
  const json error = {
      {"type", "error"}, {"id", 7}, {"error", {{"code", "busy"}, {"message", "x"}}}};
  EXPECT_EQ(wire_message(error, WireForm::v1),
            json::parse(R"({"id":7,"error":{"code":"busy","message":"x"}})"));
}

TEST(WireForm, VersionOnePushesHaveTheirTypeAsOp) {
  for (const char* type : {"metadata", "state", "mesh_state", "presence"}) {
    const json v1 = wire_message({{"type", type}, {"mesh", "m"}}, WireForm::v1);
    EXPECT_EQ(v1, json({{"op", type}, {"mesh", "m"}}));
  }
  const json metadata = {
      {"type", "metadata"},
      {"control_points", {{{"point", 0}, {"kind", "inner"}}, {{"point", 1}, {"kind", "master"}}}}};
  EXPECT_EQ(wire_message(metadata, WireForm::v1)["control_points"],
            json::parse(R"([{"id":0,"kind":"inner"},{"id":1,"kind":"master"}])"));
}

TEST(WireForm, VersionOneUpdateCountsItsCommandsAndNamesTheLastOp) {
  const json update = json::parse(R"({"type":"update","mesh":"m","revision":7,"base_revision":5,
      "by":"s2","changed":10,"points":[{"point":12,"position":[1,2,3],"frame":[1,0,0,0,1,0,0,0,1]}],
      "commands":[{"op":"move","points":[{"point":12,"by":[0,1,0]}]},{"op":"undo"}]})");
  EXPECT_EQ(wire_message(update, WireForm::v1), json::parse(R"({"op":"update","mesh":"m",
      "revision":7,"base_revision":5,"by":"s2","changed":10,"command":"undo","commands":2,
      "points":[{"id":12,"position":[1,2,3],"frame":[1,0,0,0,1,0,0,0,1]}]})"));
}

TEST(WireForm, HttpKeepsTypeAndPointAndAddsTheVersionOneId) {
  const json reply = {{"type", "reply"}, {"op", "scale"}, {"id", "req"}, {"points", {pose2}}};
  const json http = wire_message(reply, WireForm::http);
  EXPECT_EQ(http["type"], "reply");
  EXPECT_EQ(http["id"], "req");  // the request id is left alone
  EXPECT_EQ(http["points"][0]["point"], 12);
  EXPECT_EQ(http["points"][0]["id"], 12);
  const json details = http_body({{"id", "bunny"}, {"control_points", {{{"point", 3}}}}});
  EXPECT_EQ(details["id"], "bunny");
  EXPECT_EQ(details["control_points"][0], json({{"point", 3}, {"id", 3}}));
}

TEST(WireForm, KeepsWhatItDoesNotKnow) {
  EXPECT_EQ(wire_message(json::array({1, 2}), WireForm::v1), json::array({1, 2}));
  const json odd = {{"type", 5}, {"points", "not an array"}, {"extra", {{"point", 1}}}};
  const json v1 = wire_message(odd, WireForm::v1);
  EXPECT_FALSE(v1.contains("type"));
  EXPECT_EQ(v1["points"], "not an array");
  EXPECT_EQ(v1["extra"], json({{"point", 1}}));
}

}  // namespace
}  // namespace deformd::protocol
