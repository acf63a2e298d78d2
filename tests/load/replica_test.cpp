// The pieces of `deformd load`'s clients that need no server: the mesh replica (frames applied
// in order, gaps found), the end-of-run comparison, the edit commands and the report.

#include <gtest/gtest.h>

#include <cmath>
#include <limits>
#include <set>
#include <string>
#include <vector>

#include <nlohmann/json.hpp>

#include "load/consistency.hpp"
#include "load/edit_script.hpp"
#include "load/load_client.hpp"
#include "load/report.hpp"
#include "protocol/frames.hpp"

namespace deformd::load {
namespace {

using nlohmann::json;

protocol::DecodedFrame decode(const std::string& bytes) {
  auto decoded = protocol::decode_frame(bytes);
  EXPECT_TRUE(decoded.ok());
  return decoded.value();
}

TEST(MeshReplica, AppliesPositionsAndDeltasInOrderAndFindsGaps) {
  MeshReplica replica("m");
  const std::vector<float> rest{0, 0, 0, 1, 1, 1, 2, 2, 2};
  const std::vector<std::uint32_t> triangles{0, 1, 2};
  EXPECT_FALSE(replica.apply(decode(protocol::encode_triangles_frame("m", 0, 3, triangles))));
  const auto early = replica.apply(decode(protocol::encode_delta_frame("m", 1, 0, rest, {})));
  ASSERT_TRUE(early);
  EXPECT_EQ(early->kind, "frame");
  EXPECT_FALSE(replica.apply(decode(protocol::encode_positions_frame("m", 4, rest))));
  EXPECT_EQ(replica.revision(), 4u);
  EXPECT_EQ(replica.positions(), rest);

  std::vector<float> next = rest;
  next[3] = 5;
  const std::vector<std::uint32_t> changed{1};
  EXPECT_FALSE(replica.apply(decode(protocol::encode_delta_frame("m", 5, 4, next, changed))));
  EXPECT_EQ(replica.revision(), 5u);
  EXPECT_EQ(replica.positions(), next);

  // A DELTA that does not follow: a gap, nothing changed.
  std::vector<float> later = next;
  later[0] = 9;
  const std::vector<std::uint32_t> first{0};
  const auto gap = replica.apply(decode(protocol::encode_delta_frame("m", 8, 7, later, first)));
  ASSERT_TRUE(gap);
  EXPECT_EQ(gap->kind, "gap");
  EXPECT_EQ(replica.revision(), 5u);
  EXPECT_EQ(replica.positions(), next);

  // Another mesh, another vertex count, a POSITIONS going back.
  EXPECT_TRUE(replica.apply(decode(protocol::encode_positions_frame("other", 6, rest))));
  const std::vector<float> four(12, 0.0f);
  EXPECT_TRUE(replica.apply(decode(protocol::encode_delta_frame("m", 6, 5, four, first))));
  EXPECT_TRUE(replica.apply(decode(protocol::encode_positions_frame("m", 3, rest))));
  EXPECT_EQ(replica.revision(), 5u);
  // A catch-up POSITIONS replaces everything.
  EXPECT_FALSE(replica.apply(decode(protocol::encode_positions_frame("m", 9, later))));
  EXPECT_EQ(replica.revision(), 9u);
  EXPECT_EQ(replica.positions(), later);
}

TEST(TopLevelString, FindsTheOpWithoutParsing) {
  EXPECT_EQ(top_level_string(R"({"op":"update","mesh":"b"})", "op"), "update");
  EXPECT_EQ(top_level_string(R"( { "by" : "s3", "points":[{"op":"x","p":[1,{"q":"]"}]}],)"
                             R"( "n":-1.5e3, "t":true, "s":"a\"b", "op" : "update" } )",
                             "op"),
            "update");
  EXPECT_EQ(top_level_string(R"({"nested":{"op":"update"}})", "op"), std::nullopt);
  EXPECT_EQ(top_level_string(R"({"op":7})", "op"), std::nullopt);
  EXPECT_EQ(top_level_string(R"({"op":"up\u0064ate"})", "op"), std::nullopt);
  EXPECT_EQ(top_level_string(R"({"o\u0070":"update"})", "op"), std::nullopt);
  EXPECT_EQ(top_level_string(R"({})", "op"), std::nullopt);
  for (const char* bad : {"", "[", R"("op")", R"({"op")", R"({"op":)", R"({"op":"upd)",
                          R"({"a":[1,2)", R"({"a" 1,"op":"update"})", R"({"a":"\"})"}) {
    EXPECT_EQ(top_level_string(bad, "op"), std::nullopt) << bad;
  }
}

TEST(Consistency, BitForBit) {
  const std::vector<float> a{0, 1, 2, 3, 4, 5};
  EXPECT_FALSE(describe_difference(a, 3, a, 3));
  EXPECT_FALSE(describe_difference({}, 0, {}, 0));
  EXPECT_EQ(describe_difference(a, 2, a, 3), "revision 2, the server's 3");
  const std::vector<float> shorter{0, 1, 2};
  EXPECT_EQ(describe_difference(shorter, 3, a, 3), "1 vertices, the server's 2");
  std::vector<float> b = a;
  b[4] = 4.5f;
  const auto text = describe_difference(b, 3, a, 3);
  ASSERT_TRUE(text);
  EXPECT_EQ(text->rfind("vertex 1: (3, 4.5, 5), the server's (3, 4, 5)", 0), 0u) << *text;
  // -0 is not +0 bit for bit.
  std::vector<float> z = a;
  z[0] = -0.0f;
  ASSERT_TRUE(describe_difference(z, 3, a, 3));
  EXPECT_EQ(describe_difference(z, 3, a, 3)->rfind("vertex 0:", 0), 0u);
}

MeshGeometry geometry() {
  const json metadata = {{"op", "metadata"},
                         {"bbox", {{"min", {-1, 0, -2}}, {"max", {1, 10, 2}}}},
                         {"control_points",
                          {{{"point", 0}, {"rest_position", {0.5, 1, 0}}},
                           {{"point", 1}, {"rest_position", {0, 2, 0}}},
                           {{"point", 2}, {"rest_position", {0, 3, 1}}},
                           {{"point", 3}, {"rest_position", {0, 5, 0}}}}}};
  return geometry_from_metadata(metadata);
}

TEST(EditScript, DragsItsPointOnACircleNeverTheMaster) {
  const MeshGeometry g = geometry();
  const double diagonal = std::sqrt(2.0 * 2 + 10 * 10 + 4 * 4);
  std::set<std::uint32_t> points;
  for (std::size_t client = 0; client < 7; ++client) {
    const EditScript script(EditKind::drag, client, g);
    EXPECT_EQ(script.control_point(), client % 3);
    points.insert(script.control_point());
    for (double t = 0; t < 2; t += 0.1) {
      const json c = script.command_at(t, 42);
      EXPECT_EQ(c["op"], "move");
      EXPECT_EQ(c["id"], 42);
      EXPECT_EQ(c["gesture"], "load-drag-" + std::to_string(client));
      ASSERT_EQ(c["points"].size(), 1u);
      EXPECT_EQ(c["points"][0]["point"], script.control_point());
      const auto& rest = g.rest_positions[script.control_point()];
      const auto& to = c["points"][0]["to"];
      const double dx = to[0].get<double>() - rest[0], dy = to[1].get<double>() - rest[1];
      EXPECT_NEAR(std::hypot(dx, dy), drag_radius_fraction * diagonal, 1e-9);
      EXPECT_EQ(to[2].get<double>(), rest[2]);
    }
  }
  EXPECT_EQ(points.count(3), 0u);  // the master
  MeshGeometry only_master;
  only_master.rest_positions = {{0, 0, 0}};
  EXPECT_THROW(EditScript(EditKind::drag, 0, only_master), std::runtime_error);
}

TEST(EditScript, TwistsAboutTheLongestAxis) {
  const EditScript script(EditKind::twist, 3, geometry());
  double lowest = 0, highest = 0;
  for (double t = 0; t < 2; t += 0.01) {
    const json c = script.command_at(t, 7);
    EXPECT_EQ(c["op"], "twist");
    EXPECT_EQ(c["gesture"], "load-twist-3");
    EXPECT_EQ(c["from"], json::array({0.0, 0.0, 0.0}));
    EXPECT_EQ(c["to"], json::array({0.0, 10.0, 0.0}));
    const double angle = c["angle"];
    EXPECT_LE(std::abs(angle), twist_amplitude + 1e-12);
    lowest = std::min(lowest, angle);
    highest = std::max(highest, angle);
  }
  EXPECT_LT(lowest, -0.99 * twist_amplitude);
  EXPECT_GT(highest, 0.99 * twist_amplitude);
}

TEST(EditScript, MetadataThatIsNotAsDocumentedIsAnError) {
  EXPECT_THROW(geometry_from_metadata(json::object()), std::runtime_error);
  EXPECT_THROW(geometry_from_metadata({{"bbox", {{"min", {0, 0}}, {"max", {1, 1, 1}}}},
                                       {"control_points", json::array()}}),
               std::runtime_error);
  EXPECT_THROW(
      geometry_from_metadata({{"bbox", {{"min", {0, 0, 0}}, {"max", {1, 1, 1}}}},
                              {"control_points", {{{"point", 1}, {"rest_position", {0, 0, 0}}}}}}),
      std::runtime_error);
  EXPECT_THROW(geometry_from_metadata({{"bbox", {{"min", {0, 0, "x"}}, {"max", {1, 1, 1}}}},
                                       {"control_points", json::array()}}),
               std::runtime_error);
}

TEST(Report, JsonHasExactlyTheDocumentedKeys) {
  LoadReport r;
  r.clients = 4;
  r.duration_s = 3.0004;
  r.commands = 720;
  r.busy = 2;
  r.latency_ms = {720, 1.2345678, 2.5, 7, 9};
  r.updates_per_s = 1000.5;
  r.mb_per_s = 1.25;
  r.consistent = true;
  const json j = json::parse(format_report_json(r));
  std::set<std::string> keys;
  for (const auto& [key, value] : j.items()) keys.insert(key);
  EXPECT_EQ(keys, (std::set<std::string>{"clients", "duration_s", "commands", "errors", "busy",
                                         "latency_ms", "updates_per_s", "mb_per_s", "consistent"}));
  std::set<std::string> latency_keys;
  for (const auto& [key, value] : j["latency_ms"].items()) latency_keys.insert(key);
  EXPECT_EQ(latency_keys, (std::set<std::string>{"p50", "p90", "p99", "max"}));
  EXPECT_EQ(j["clients"], 4);
  EXPECT_EQ(j["commands"], 720);
  EXPECT_EQ(j["errors"], 0);
  EXPECT_EQ(j["busy"], 2);
  EXPECT_EQ(j["latency_ms"]["p50"], 1.235);
  EXPECT_EQ(j["consistent"], true);

  r.consistent = false;
  r.errors = 3;
  r.error_kinds = {{"gap", 1}, {"no_reply", 2}};
  r.inconsistencies = {"client 2 (mesh bunny): vertex 17: (1, 2, 3), the server's (1, 2, 4)"};
  const std::string text = format_report_text(r);
  for (const char* line : {"clients:", "duration:", "commands sent:    720 (240.0/s)",
                           "latency ms:       p50 1.235  p90 2.500  p99 7.000  max 9.000",
                           "updates received: 1000.5/s", "received:         1.250 MB/s",
                           "errors:           3 (gap 1, no_reply 2)", "busy answers:     2",
                           "consistent:       no", "client 2 (mesh bunny): vertex 17"}) {
    EXPECT_NE(text.find(line), std::string::npos) << line << "\n" << text;
  }
}

}  // namespace
}  // namespace deformd::load
