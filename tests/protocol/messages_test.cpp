#include "protocol/messages.hpp"

#include <gtest/gtest.h>

#include "core/generate.hpp"

namespace deformd::protocol {
namespace {

using nlohmann::json;

Result<SessionRequest> parse(const char* text) {
  return parse_session_request(json::parse(text));
}

TEST(Messages, SessionOps) {
  EXPECT_TRUE(is_session_op("hello"));
  EXPECT_TRUE(is_session_op("list"));
  EXPECT_TRUE(is_session_op("open"));
  EXPECT_TRUE(is_session_op("close"));
  EXPECT_TRUE(is_session_op("ack"));
  EXPECT_FALSE(is_session_op("move"));
  EXPECT_FALSE(is_session_op("Hello"));
}

TEST(Messages, ParsesValidRequestsAndKeepsTheId) {
  auto hello = parse(R"({"op":"hello","version":1,"id":"a"})");
  ASSERT_TRUE(hello.ok()) << hello.error().message;
  EXPECT_TRUE(std::holds_alternative<HelloRequest>(hello.value().body));
  EXPECT_EQ(hello.value().request_id, json("a"));
  EXPECT_EQ(std::get<HelloRequest>(hello.value().body).version, 1);
  auto hello2 = parse(R"({"op":"hello","version":2})");
  ASSERT_TRUE(hello2.ok()) << hello2.error().message;
  EXPECT_EQ(std::get<HelloRequest>(hello2.value().body).version, 2);
  auto bare = parse(R"({"op":"hello"})");
  ASSERT_TRUE(bare.ok());
  EXPECT_FALSE(std::get<HelloRequest>(bare.value().body).version.has_value());
  EXPECT_FALSE(std::get<HelloRequest>(bare.value().body).presence.has_value());
  for (const bool on : {true, false}) {
    auto presence =
        parse(on ? R"({"op":"hello","presence":true})" : R"({"op":"hello","presence":false})");
    ASSERT_TRUE(presence.ok()) << presence.error().message;
    EXPECT_EQ(std::get<HelloRequest>(presence.value().body).presence, on);
  }
  for (const char* wrong : {R"({"op":"hello","presence":1})", R"({"op":"hello","presence":"yes"})",
                            R"({"op":"hello","presence":null})"}) {
    auto refused = parse(wrong);
    ASSERT_FALSE(refused.ok()) << wrong;
    EXPECT_EQ(refused.error().code, "bad_argument") << wrong;
  }

  auto open = parse(R"({"op":"open","mesh":"bunny","id":3})");
  ASSERT_TRUE(open.ok());
  EXPECT_EQ(std::get<OpenRequest>(open.value().body).mesh, "bunny");
  EXPECT_EQ(open.value().request_id, json(3));

  auto open_url = parse(R"({"op":"open"})");
  ASSERT_TRUE(open_url.ok());
  EXPECT_TRUE(std::get<OpenRequest>(open_url.value().body).mesh.empty());
  EXPECT_TRUE(open_url.value().request_id.is_null());

  EXPECT_TRUE(parse(R"({"op":"list"})").ok());
  EXPECT_TRUE(parse(R"({"op":"close","id":1.5})").ok());

  auto ack = parse(R"({"op":"ack","mesh":"bunny","revision":18446744073709551615})");
  ASSERT_TRUE(ack.ok()) << ack.error().message;
  EXPECT_EQ(std::get<AckRequest>(ack.value().body).mesh, "bunny");
  EXPECT_EQ(std::get<AckRequest>(ack.value().body).revision, 18446744073709551615u);
  // Built in code (a signed 0), as from the wire.
  auto zero = parse_session_request(json{{"op", "ack"}, {"mesh", "m"}, {"revision", 0}});
  ASSERT_TRUE(zero.ok()) << zero.error().message;
  EXPECT_EQ(std::get<AckRequest>(zero.value().body).revision, 0u);
}

TEST(Messages, RejectsBadRequests) {
  const std::pair<const char*, std::string_view> cases[] = {
      {R"({"op":"hello","version":3})", "unsupported_version"},
      {R"({"op":"hello","version":0})", "unsupported_version"},
      {R"({"op":"hello","version":-1})", "unsupported_version"},
      {R"({"op":"hello","version":18446744073709551615})", "unsupported_version"},
      {R"({"op":"hello","version":"1"})", "bad_argument"},
      {R"({"op":"hello","extra":1})", "bad_argument"},
      {R"({"op":"open","mesh":"../etc"})", "bad_argument"},
      {R"({"op":"open","mesh":7})", "bad_argument"},
      {R"({"op":"open","mesh":""})", "bad_argument"},
      {R"({"op":"list","id":[1]})", "bad_argument"},
      {R"({"op":"list","id":{"a":1}})", "bad_argument"},
      {R"({"op":"close","mesh":"x"})", "bad_argument"},
      {R"({"op":"ack","revision":3})", "bad_argument"},
      {R"({"op":"ack","mesh":"m"})", "bad_argument"},
      {R"({"op":"ack","mesh":"m","revision":-1})", "bad_argument"},
      {R"({"op":"ack","mesh":"m","revision":1.5})", "bad_argument"},
      {R"({"op":"ack","mesh":"m","revision":"3"})", "bad_argument"},
      {R"({"op":"ack","mesh":"../m","revision":3})", "bad_argument"},
      {R"({"op":"ack","mesh":"m","revision":3,"id":1})", "bad_argument"},
  };
  for (const auto& [text, code] : cases) {
    const auto r = parse(text);
    ASSERT_FALSE(r.ok()) << text;
    EXPECT_EQ(r.error().code, code) << text;
  }
  const std::string long_id = R"({"op":"list","id":")" + std::string(200, 'x') + "\"}";
  EXPECT_FALSE(parse_session_request(json::parse(long_id)).ok());
}

TEST(Messages, ErrorMessagesStayValidUtf8) {
  const std::string text = "{\"op\":\"list\",\"\xc3\xa9\xc3\xa9\":1}";
  const auto r = parse_session_request(json::parse(text));
  ASSERT_FALSE(r.ok());
  EXPECT_NO_THROW((void)json(r.error().message).dump());
}

TEST(Messages, PoseJsonShape) {
  PointPose pose;
  pose.position = {1, 2, 3};
  const json j = pose_json(7, pose);
  EXPECT_EQ(j["point"], 7);
  EXPECT_FALSE(j.contains("id"));
  EXPECT_EQ(j["position"], json::array({1.0, 2.0, 3.0}));
  EXPECT_EQ(j["frame"].size(), 9u);
  EXPECT_EQ(j["frame"][0], 1.0);
  EXPECT_EQ(j["frame"][1], 0.0);
}

TEST(Messages, MetadataListsEveryControlPoint) {
  Mesh mesh = make_square_pillar({});
  ControlPoints points;
  points.positions = {0, 0, 1, 0, 0, 2, 0, 0, 2};
  points.radii = {0.5f, 0.5f, 9.0f};
  points.kinds = {ControlPointKind::inner, ControlPointKind::outer, ControlPointKind::master};
  std::vector<PointPose> poses(3);
  for (int j = 0; j < 3; ++j) {
    for (int c = 0; c < 3; ++c) poses[j].position[c] = points.positions[3 * j + c];
  }
  poses[1].position = {0.5f, -1, 3};  // moved away from its rest position (0, 0, 2)
  const json m = mesh_metadata_json(mesh, points, poses, PrecomputeTimings{}, 1.5, 4);
  EXPECT_EQ(m["revision"], 4);
  EXPECT_EQ(m["vertices"], mesh.vertex_count());
  EXPECT_EQ(m["faces"], mesh.face_count());
  ASSERT_EQ(m["control_points"].size(), 3u);
  EXPECT_EQ(m["control_points"][2]["kind"], "master");
  EXPECT_EQ(m["control_points"][1]["rest_position"], json::array({0.0, 0.0, 2.0}));
  EXPECT_EQ(m["control_points"][1]["position"], json::array({0.5, -1.0, 3.0}));
  EXPECT_EQ(m["control_points"][0]["position"], json::array({0.0, 0.0, 1.0}));
  EXPECT_EQ(m["control_point_counts"]["inner"], 1);
  const Box3 box = bounding_box(mesh);
  EXPECT_EQ(m["bbox"]["min"][2], box.min[2]);
  EXPECT_EQ(m["bbox"]["max"][2], box.max[2]);
  EXPECT_EQ(m["timings_ms"]["total"], 1.5);
}

TEST(Messages, ModelQuery) {
  auto r = parse_model_query({{"inner", "10"},
                              {"outer", "20"},
                              {"radius-factor", "2"},
                              {"offset", "0.2"},
                              {"falloff", "paper"},
                              {"inside", "paper"},
                              {"format", "obj"}},
                             {"format"});
  ASSERT_TRUE(r.ok()) << r.error().message;
  EXPECT_EQ(r.value().control_points.inner_count, 10u);
  EXPECT_EQ(r.value().control_points.outer_count, 20u);
  EXPECT_EQ(r.value().control_points.radius_factor, 2.0);
  EXPECT_EQ(r.value().control_points.outer_offset, 0.2);
  EXPECT_EQ(r.value().weights.falloff, Falloff::paper);
  EXPECT_EQ(r.value().control_points.inside_test, InsideTest::paper);

  for (const auto& bad : std::vector<std::pair<std::string, std::string>>{{"inner", "-1"},
                                                                          {"inner", "x"},
                                                                          {"inner", ""},
                                                                          {"radius_factor", "0"},
                                                                          {"sigma_factor", "nan"},
                                                                          {"falloff", "hard"},
                                                                          {"colour", "red"},
                                                                          {"format", "obj"}}) {
    const auto e = parse_model_query({bad});
    ASSERT_FALSE(e.ok()) << bad.first << "=" << bad.second;
    EXPECT_EQ(e.error().code, "bad_argument");
  }
  EXPECT_FALSE(parse_model_query({{"inner", "0"}, {"outer", "0"}}).ok());
}

}  // namespace
}  // namespace deformd::protocol
