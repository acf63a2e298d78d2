// The server's message shapes (protocol/server_messages.hpp): what each carries, what is added
// only when present, and how the version 1 form derives from them.

#include "protocol/server_messages.hpp"

#include <gtest/gtest.h>

#include "protocol/messages.hpp"
#include "protocol/wire_form.hpp"

namespace deformd::protocol {
namespace {

using nlohmann::json;

TEST(ServerMessages, AReplyHasTypeAndTheRequestIdOnlyWhenTheRequestHadOne) {
  EXPECT_EQ(reply_json({{"op", "list"}}, nullptr), (json{{"type", "reply"}, {"op", "list"}}));
  EXPECT_EQ(reply_json({{"op", "list"}}, "r1"),
            (json{{"type", "reply"}, {"op", "list"}, {"id", "r1"}}));
  EXPECT_EQ(reply_json({{"op", "list"}}, 7)["id"], 7);
  EXPECT_EQ(list_reply_json(json::array({1}), "a"),
            (json{{"type", "reply"}, {"op", "list"}, {"meshes", {1}}, {"id", "a"}}));
  EXPECT_EQ(
      open_reply_json("m", "ready", nullptr),
      (json{{"type", "reply"}, {"op", "open"}, {"ok", true}, {"mesh", "m"}, {"state", "ready"}}));
  EXPECT_EQ(close_reply_json(nullptr, 3),
            (json{{"type", "reply"}, {"op", "close"}, {"ok", true}, {"mesh", nullptr}, {"id", 3}}));
  const json edit = edit_reply_json("move", "m", 5, 12, json::array(), "e");
  EXPECT_EQ(edit, (json{{"type", "reply"},
                        {"ok", true},
                        {"op", "move"},
                        {"mesh", "m"},
                        {"revision", 5},
                        {"changed", 12},
                        {"points", json::array()},
                        {"id", "e"}}));
}

TEST(ServerMessages, HelloNamesBothVersionsAndDeprecatesVersionOne) {
  HelloReply hello;
  hello.server = "deformd test";
  hello.session = "s1";
  hello.role = "edit";
  hello.limits = {{"max_meshes", 4}};
  const json v1 = hello_reply_json(hello, nullptr);
  EXPECT_EQ(v1["version"], 1);
  EXPECT_EQ(v1["versions"], json::array({oldest_protocol_version, newest_protocol_version}));
  ASSERT_TRUE(v1.contains("deprecated"));
  EXPECT_NE(v1["deprecated"].get<std::string>().find(std::string(version_1_accepted_until)),
            std::string::npos);
  EXPECT_EQ(v1["limits"], hello.limits);
  hello.version = 2;
  const json v2 = hello_reply_json(hello, "h");
  EXPECT_FALSE(v2.contains("deprecated"));
  EXPECT_EQ(v2["type"], "reply");
  EXPECT_EQ(v2["op"], "hello");
  EXPECT_EQ(v2["id"], "h");
  EXPECT_EQ(v2["session"], "s1");
  EXPECT_EQ(v2["role"], "edit");
}

TEST(ServerMessages, ProgressFieldsOnlyWhilePrecomputingAndPositionOnlyWhenQueued) {
  MeshSummary ready;
  ready.id = "m";
  ready.state = "ready";
  ready.vertices = 10;
  ready.source = "upload";
  const json s = mesh_summary_json(ready);
  for (const char* key :
       {"stage", "stage_progress", "queue_position", "error", "recovered_at_revision"}) {
    EXPECT_FALSE(s.contains(key)) << key;
  }
  EXPECT_EQ(s["vertices"], 10);
  EXPECT_EQ(s["progress"], 1.0);
  EXPECT_EQ(presence_json("m", {{"s3", "Ann", "edit"}, {"s4", std::nullopt, "read"}}),
            (json{{"type", "presence"},
                  {"mesh", "m"},
                  {"sessions",
                   {{{"session", "s3"}, {"name", "Ann"}, {"role", "edit"}},
                    {{"session", "s4"}, {"name", nullptr}, {"role", "read"}}}}}));
  EXPECT_EQ(presence_json("m", {})["sessions"], json::array());
  EXPECT_EQ(mesh_state_json(ready),
            (json{{"type", "mesh_state"}, {"mesh", "m"}, {"state", "ready"}, {"progress", 1.0}}));

  MeshSummary queued = ready;
  queued.state = "precomputing";
  queued.progress = 0;
  queued.stage = "queued";
  EXPECT_FALSE(mesh_state_json(queued).contains("queue_position"));  // just taken by the lane
  queued.queue_position = 2;
  const json q = mesh_state_json(queued);
  EXPECT_EQ(q["stage"], "queued");
  EXPECT_EQ(q["stage_progress"], 0.0);
  EXPECT_EQ(q["queue_position"], 2);
  EXPECT_EQ(mesh_summary_json(queued)["queue_position"], 2);

  MeshSummary failed = ready;
  failed.state = "failed";
  failed.error = make_error("too_large", "over budget");
  failed.recovered_at_revision = 4;
  EXPECT_EQ(mesh_state_json(failed)["error"],
            (json{{"code", "too_large"}, {"message", "over budget"}}));
  EXPECT_FALSE(mesh_state_json(failed).contains("recovered_at_revision"));
  EXPECT_EQ(mesh_summary_json(failed)["recovered_at_revision"], 4);
  EXPECT_EQ(mesh_deleted_json("m"),
            (json{{"type", "mesh_state"}, {"mesh", "m"}, {"state", "deleted"}}));
}

TEST(ServerMessages, PushesInVersionOneCarryOpInsteadOfType) {
  const json update =
      update_json({"m", 3, 2, "s1", json::array({{{"op", "move"}}}), 9, json::array()});
  EXPECT_EQ(update["type"], "update");
  EXPECT_EQ(update["base_revision"], 2);
  EXPECT_EQ(update["commands"].size(), 1u);
  const json state = state_message_json("m", 3, json::array());
  EXPECT_EQ(state,
            (json{{"type", "state"}, {"mesh", "m"}, {"revision", 3}, {"points", json::array()}}));
  for (const json& push : {update, state, mesh_deleted_json("m")}) {
    const json v1 = wire_message(push, WireForm::v1);
    EXPECT_FALSE(v1.contains("type")) << v1;
    EXPECT_EQ(v1["op"], push["type"]) << v1;
    EXPECT_EQ(wire_message(push, WireForm::v2), push);
  }
}

}  // namespace
}  // namespace deformd::protocol
