#include "protocol/command_json.hpp"

#include <gtest/gtest.h>

#include <cmath>
#include <limits>
#include <string>
#include <variant>

namespace deformd::protocol {
namespace {

using nlohmann::json;

/// The parsed command; fails the test on an error.
ParsedCommand parse_ok(const std::string& text) {
  auto result = parse_command(text);
  EXPECT_TRUE(result.ok()) << text << " -> " << (result.ok() ? "" : result.error().message);
  return result.ok() ? result.value() : ParsedCommand{};
}

/// The error of a command that must fail.
Error parse_error(const std::string& text, const CommandLimits& limits = {}) {
  auto result = parse_command(text, limits);
  EXPECT_FALSE(result.ok()) << text << " was accepted";
  return result.ok() ? Error{} : result.error();
}

void expect_error(const std::string& text, std::string_view code, const std::string& needle) {
  const Error error = parse_error(text);
  EXPECT_EQ(error.code, code) << text << " -> " << error.message;
  EXPECT_NE(error.message.find(needle), std::string::npos)
      << text << " -> " << error.message << " (expected it to mention " << needle << ")";
}

TEST(CommandJson, ParsesMoveWithToAndBy) {
  const auto parsed = parse_ok(
      R"({"op":"move","points":[{"id":3,"to":[1,2,3]},{"id":5,"by":[-0.5,0,1e-3]}],"id":"r1"})");
  const auto& move = std::get<MoveCommand>(parsed.command.body);
  ASSERT_EQ(move.points.size(), 2u);
  EXPECT_EQ(move.points[0].id, 3u);
  EXPECT_FALSE(move.points[0].relative);
  EXPECT_EQ(move.points[0].value, (Vec3d{1, 2, 3}));
  EXPECT_EQ(move.points[1].id, 5u);
  EXPECT_TRUE(move.points[1].relative);
  EXPECT_EQ(move.points[1].value, (Vec3d{-0.5, 0, 1e-3}));
  EXPECT_EQ(parsed.request_id, "r1");
  EXPECT_FALSE(parsed.command.gesture.has_value());
}

TEST(CommandJson, ParsesRotateAndScale) {
  const auto rotate = parse_ok(R"({"op":"rotate","id":3,"axis":[0,1,0],"angle":0.5})");
  const auto& r = std::get<RotateCommand>(rotate.command.body);
  EXPECT_EQ(r.points, (std::vector<std::uint32_t>{3}));
  EXPECT_FALSE(r.pivot.has_value());
  EXPECT_EQ(r.axis, (Vec3d{0, 1, 0}));
  EXPECT_EQ(r.angle, 0.5);
  EXPECT_TRUE(rotate.request_id.is_null()) << "rotate's id is the control point";

  const auto uniform = parse_ok(R"({"op":"scale","id":4,"factor":2})");
  EXPECT_EQ(std::get<ScaleCommand>(uniform.command.body).factors, (Vec3d{2, 2, 2}));
  const auto axes = parse_ok(R"({"op":"scale","id":4,"factor":[1,2,0.5]})");
  EXPECT_EQ(std::get<ScaleCommand>(axes.command.body).factors, (Vec3d{1, 2, 0.5}));
  EXPECT_EQ(std::get<ScaleCommand>(axes.command.body).points, (std::vector<std::uint32_t>{4}));
}

TEST(CommandJson, ParsesRotateAndScaleOfSeveralPointsAboutAPivot) {
  for (const PointField form : {PointField::point_or_id, PointField::point}) {
    auto rotate = parse_command(
        R"({"op":"rotate","points":[3,7,9],"axis":[0,1,0],"angle":0.5,"pivot":[1,2.5,-3],"id":"r2"})",
        CommandLimits{}, form);
    ASSERT_TRUE(rotate.ok()) << rotate.error().message;
    const auto& r = std::get<RotateCommand>(rotate.value().command.body);
    EXPECT_EQ(r.points, (std::vector<std::uint32_t>{3, 7, 9}));
    ASSERT_TRUE(r.pivot.has_value());
    EXPECT_EQ(*r.pivot, (Vec3d{1, 2.5, -3}));
    EXPECT_EQ(r.angle, 0.5);
    EXPECT_EQ(rotate.value().request_id, "r2") << "with points, id is the request id";

    auto scale = parse_command(R"({"op":"scale","points":[4],"factor":[1,2,0.5],"id":5})",
                               CommandLimits{}, form);
    ASSERT_TRUE(scale.ok()) << scale.error().message;
    const auto& sc = std::get<ScaleCommand>(scale.value().command.body);
    EXPECT_EQ(sc.points, (std::vector<std::uint32_t>{4}));
    EXPECT_FALSE(sc.pivot.has_value());
    EXPECT_EQ(sc.factors, (Vec3d{1, 2, 0.5}));
    EXPECT_EQ(scale.value().request_id, 5);

    auto one = parse_command(R"({"op":"scale","point":4,"factor":2,"pivot":[0,0,0]})",
                             CommandLimits{}, form);
    ASSERT_TRUE(one.ok()) << one.error().message;
    EXPECT_EQ(std::get<ScaleCommand>(one.value().command.body).points,
              (std::vector<std::uint32_t>{4}));
    EXPECT_EQ(std::get<ScaleCommand>(one.value().command.body).pivot, (Vec3d{0, 0, 0}));
  }
  // The largest id, and as many points as a move may have.
  EXPECT_TRUE(
      parse_command(R"({"op":"rotate","points":[0,4294967295],"axis":[0,0,1],"angle":1})").ok());
  CommandLimits limits;
  limits.max_points = 3;
  EXPECT_TRUE(
      parse_command(R"({"op":"scale","points":[1,2,3],"factor":2,"pivot":[0,1,0]})", limits).ok());
  EXPECT_EQ(request_id_of(json::parse(R"({"op":"rotate","points":[2],"id":3})")), 3);
  EXPECT_TRUE(request_id_of(json::parse(R"({"op":"rotate","id":3})")).is_null());
}

TEST(CommandJson, RejectsBadPointListsAndPivots) {
  const std::string rotate = R"({"op":"rotate","axis":[0,0,1],"angle":1,)";
  const std::string scale = R"({"op":"scale","factor":2,)";
  for (const std::string& head : {rotate, scale}) {
    expect_error(head + R"("point":1,"points":[2]})", error_code::bad_argument,
                 "points: not together with \"point\"");
    expect_error(head + R"("points":[]})", error_code::bad_argument,
                 "points: expected at least one id");
    expect_error(head + R"("points":[3,5,3,5]})", error_code::bad_argument,
                 "points[2]: control point 3 named twice");
    expect_error(head + R"("points":[1,1.5]})", error_code::bad_argument,
                 "points[1]: expected an integer id");
    expect_error(head + R"("points":["1"]})", error_code::bad_argument, "points[0]");
    expect_error(head + R"("points":[-1]})", error_code::bad_argument, "points[0]");
    expect_error(head + R"("points":[4294967296]})", error_code::bad_argument,
                 "points[0]: id out of range");
    expect_error(head + R"("points":[[1]]})", error_code::bad_argument, "points[0]");
    expect_error(head + R"("points":3})", error_code::bad_argument, "points: expected an array");
    expect_error(head + R"("points":{"0":1}})", error_code::bad_argument, "points");
    expect_error(head + R"("points":null})", error_code::bad_argument, "points");
    expect_error(head + R"("points":[1],"pivot":[1,2]})", error_code::bad_argument,
                 "pivot: expected an array of 3 numbers");
    expect_error(head + R"("points":[1],"pivot":"centre"})", error_code::bad_argument, "pivot");
    expect_error(head + R"("points":[1],"pivot":null})", error_code::bad_argument, "pivot");
    expect_error(head + R"("points":[1],"pivot":[0,0,1e39]})", error_code::bad_argument,
                 "pivot: expected finite numbers within the float range");
    expect_error(head + R"("point":1,"pivot":[0,"0",0]})", error_code::bad_argument, "pivot");
    expect_error(head + R"("points":[1],"centre":[0,0,0]})", error_code::bad_argument,
                 "unknown field \"centre\"");
  }
  CommandLimits limits;
  limits.max_points = 2;
  const Error over = parse_error(rotate + R"("points":[1,2,3]})", limits);
  EXPECT_EQ(over.code, error_code::too_large);
  EXPECT_EQ(over.message, "points: more than 2 points");
  // Never a throw, whatever the bytes.
  const std::string text =
      R"({"op":"rotate","points":[3,7,9],"axis":[0,1,0],"angle":0.5,"pivot":[1,2,3],"id":"r"})";
  for (std::size_t n = 0; n <= text.size(); ++n) {
    EXPECT_NO_THROW((void)parse_command(std::string_view(text).substr(0, n)));
  }
  for (std::size_t i = 0; i < text.size(); ++i) {
    for (const char c : {'\0', '"', '[', ']', '-', '7', ',', '\xff'}) {
      std::string mutated = text;
      mutated[i] = c;
      EXPECT_NO_THROW((void)parse_command(mutated));
      EXPECT_NO_THROW((void)parse_command(mutated, CommandLimits{}, PointField::point));
    }
  }
}

TEST(CommandJson, ParsesTwistDefaultsAndEveryOption) {
  const auto plain = parse_ok(R"({"op":"twist","from":[0,0,0.5],"to":[0,0,3.5],"angle":1.5})");
  const auto& t = std::get<TwistCommand>(plain.command.body);
  EXPECT_EQ(t.axis.from, (Vec3d{0, 0, 0.5}));
  EXPECT_EQ(t.axis.to, (Vec3d{0, 0, 3.5}));
  EXPECT_EQ(t.options.start_angle, 0);
  EXPECT_EQ(t.options.end_angle, 1.5);
  EXPECT_EQ(t.options.region.mode, TwistRegionMode::automatic);
  const TwistOptions defaults;
  EXPECT_EQ(t.options.region.lower_limit, defaults.region.lower_limit);
  EXPECT_EQ(t.options.region.upper_limit, defaults.region.upper_limit);
  EXPECT_EQ(t.options.region.falloff, defaults.region.falloff);
  EXPECT_FALSE(t.options.region.smooth_ramp);
  EXPECT_TRUE(t.options.region.mask_vertices.empty());
  EXPECT_FALSE(t.options.region.mask_sphere.has_value());

  const auto full = parse_ok(
      R"({"op":"twist","from":[0,0,0],"to":[0,0,1],"start_angle":0.25,"end_angle":-1,
          "limits":[0.1,0.9],"ramp":"smooth","falloff":0.3,"region":{"mode":"auto"},
          "mask":{"vertices":[1,2,7],"sphere":{"centre":[1,2,3],"radius":4}},
          "gesture":"scrub-1","id":17})");
  const auto& o = std::get<TwistCommand>(full.command.body).options;
  EXPECT_EQ(o.start_angle, 0.25);
  EXPECT_EQ(o.end_angle, -1);
  EXPECT_EQ(o.region.lower_limit, 0.1);
  EXPECT_EQ(o.region.upper_limit, 0.9);
  EXPECT_TRUE(o.region.smooth_ramp);
  EXPECT_EQ(o.region.falloff, 0.3);
  EXPECT_EQ(o.region.mask_vertices, (std::vector<std::uint32_t>{1, 2, 7}));
  ASSERT_TRUE(o.region.mask_sphere.has_value());
  EXPECT_EQ(o.region.mask_sphere->centre, (Vec3d{1, 2, 3}));
  EXPECT_EQ(o.region.mask_sphere->radius, 4);
  EXPECT_EQ(full.command.gesture, "scrub-1");
  EXPECT_EQ(full.request_id, 17);

  const auto only_end = parse_ok(R"({"op":"twist","from":[0,0,0],"to":[0,0,1],"end_angle":2})");
  EXPECT_EQ(std::get<TwistCommand>(only_end.command.body).options.start_angle, 0);
  EXPECT_EQ(std::get<TwistCommand>(only_end.command.body).options.end_angle, 2);

  const auto paper = parse_ok(
      R"({"op":"twist","from":[0,0,0],"to":[0,0,1],"angle":1,"region":{"mode":"paper","distance":0.8}})");
  const auto& p = std::get<TwistCommand>(paper.command.body).options;
  EXPECT_EQ(p.region.mode, TwistRegionMode::paper);
  EXPECT_EQ(p.region.paper_distance, 0.8);
}

TEST(CommandJson, ParsesHistoryOpsAndRequestIds) {
  EXPECT_TRUE(std::holds_alternative<UndoCommand>(parse_ok(R"({"op":"undo"})").command.body));
  EXPECT_TRUE(std::holds_alternative<RedoCommand>(parse_ok(R"({"op":"redo"})").command.body));
  EXPECT_TRUE(std::holds_alternative<ResetCommand>(parse_ok(R"({"op":"reset"})").command.body));
  EXPECT_TRUE(parse_ok(R"({"op":"undo"})").request_id.is_null());
  EXPECT_EQ(parse_ok(R"({"op":"undo","id":true})").request_id, true);
  EXPECT_EQ(parse_ok(R"({"op":"undo","id":2.5})").request_id, 2.5);
  EXPECT_EQ(parse_ok(R"({"op":"reset","gesture":"g"})").command.gesture, "g");
  EXPECT_FALSE(parse_ok(R"({"op":"reset","gesture":null})").command.gesture.has_value());
}

TEST(CommandJson, ParsesTheJsonOverloadLikeText) {
  const json message = {{"op", "move"}, {"points", {{{"id", 1}, {"by", {1, 2, 3}}}}}};
  const auto result = parse_command(message);
  ASSERT_TRUE(result.ok()) << result.error().message;
  EXPECT_EQ(std::get<MoveCommand>(result.value().command.body).points[0].value, (Vec3d{1, 2, 3}));
  // Non-finite numbers cannot come from JSON text, but can from a json built in code.
  const json nan_move = {{"op", "move"}, {"points", {{{"id", 1}, {"by", {1, std::nan(""), 3}}}}}};
  EXPECT_EQ(parse_command(nan_move).error().code, error_code::bad_argument);
  const json inf_angle = {{"op", "rotate"},
                          {"id", 1},
                          {"axis", {0, 0, 1}},
                          {"angle", std::numeric_limits<double>::infinity()}};
  EXPECT_EQ(parse_command(inf_angle).error().code, error_code::bad_argument);
}

TEST(CommandJson, RejectsBadJsonWithPosition) {
  const Error error = parse_error("{\"op\":\"move\",\n \"points\":[1,2,}");
  EXPECT_EQ(error.code, error_code::bad_json);
  EXPECT_NE(error.message.find("line 2"), std::string::npos) << error.message;
  EXPECT_NE(error.message.find("column"), std::string::npos) << error.message;
  EXPECT_EQ(parse_error("").code, error_code::bad_json);
  EXPECT_EQ(parse_error("[1,2]").code, error_code::bad_json);
  EXPECT_EQ(parse_error("\"move\"").code, error_code::bad_json);
  EXPECT_EQ(parse_error(R"({"op":"undo"} {"op":"redo"})").code, error_code::bad_json);
  // Numbers past double's range: refused while parsing, naming the field, so no Inf reaches
  // the checks; past float's range: refused by the checks, naming the field too.
  expect_error(R"({"op":"rotate","id":1,"axis":[0,0,1],"angle":1e400})", error_code::bad_argument,
               "angle: number out of range");
  expect_error(R"({"op":"rotate","id":1,"axis":[0,0,1],"angle":1e300})", error_code::bad_argument,
               "angle: expected a finite number within the float");
  expect_error(R"({"op":"scale","id":1,"factor":[1,1,-1e39]})", error_code::bad_argument,
               "factor: expected finite numbers within the float range");
  EXPECT_EQ(parse_error("{\"op\":\"undo\",\"gesture\":\"\xff\"}").code, error_code::bad_json);
}

TEST(CommandJson, RejectsMissingAndUnknownOps) {
  expect_error(R"({"points":[]})", error_code::unknown_op, "op");
  expect_error(R"({"op":"fly"})", error_code::unknown_op, "fly");
  expect_error(R"({"op":3})", error_code::unknown_op, "op");
  expect_error(R"({"op":"Move"})", error_code::unknown_op, "Move");
}

TEST(CommandJson, RejectsBadMoves) {
  const std::string a = R"({"op":"move","points":[{"id":1,"by":[0,0,0]},)";
  expect_error(a + R"({"id":2,"by":[1,2]}]})", error_code::bad_argument,
               "points[1].by: expected an array of 3 numbers");
  expect_error(a + R"({"id":2,"by":[1,2,"3"]}]})", error_code::bad_argument, "points[1].by");
  expect_error(a + R"({"id":2,"by":[1,2,3,4]}]})", error_code::bad_argument, "points[1].by");
  expect_error(a + R"({"id":2,"to":[1,2,3],"by":[1,2,3]}]})", error_code::bad_argument,
               "points[1]: expected exactly one");
  expect_error(a + R"({"id":2}]})", error_code::bad_argument, "points[1]: expected exactly one");
  expect_error(a + R"({"by":[1,2,3]}]})", error_code::bad_argument, "points[1].point: missing");
  expect_error(a + R"({"id":-1,"by":[1,2,3]}]})", error_code::bad_argument, "points[1].id");
  expect_error(a + R"({"id":4294967296,"by":[1,2,3]}]})", error_code::bad_argument, "points[1].id");
  expect_error(a + R"({"id":1.5,"by":[1,2,3]}]})", error_code::bad_argument, "points[1].id");
  expect_error(a + R"({"id":"2","by":[1,2,3]}]})", error_code::bad_argument, "points[1].id");
  expect_error(a + R"({"id":2,"by":[1,2,3],"weight":1}]})", error_code::bad_argument,
               "points[1]: unknown field \"weight\"");
  expect_error(a + R"(7]})", error_code::bad_argument, "points[1]: expected an object");
  expect_error(R"({"op":"move","points":[]})", error_code::bad_argument, "points");
  expect_error(R"({"op":"move","points":{}})", error_code::bad_argument, "points");
  expect_error(R"({"op":"move"})", error_code::bad_argument, "points: missing");
  expect_error(R"({"op":"move","pionts":[]})", error_code::bad_argument, "\"pionts\"");
  EXPECT_TRUE(parse_command(R"({"op":"move","points":[{"id":4294967295,"to":[0,0,0]}]})").ok());
}

TEST(CommandJson, RejectsBadRotatesAndScales) {
  expect_error(R"({"op":"rotate","id":1,"axis":[0,0,0],"angle":1})", error_code::bad_argument,
               "axis");
  expect_error(R"({"op":"rotate","id":1,"axis":[0,0,1]})", error_code::bad_argument,
               "angle: missing");
  expect_error(R"({"op":"rotate","axis":[0,0,1],"angle":1})", error_code::bad_argument,
               "point: missing");
  expect_error(R"({"op":"rotate","id":1,"axis":[0,0,1],"angle":"1"})", error_code::bad_argument,
               "angle");
  expect_error(R"({"op":"scale","id":1,"factor":0})", error_code::bad_argument, "factor");
  expect_error(R"({"op":"scale","id":1,"factor":-2})", error_code::bad_argument, "factor");
  expect_error(R"({"op":"scale","id":1,"factor":[1,0,1]})", error_code::bad_argument, "factor");
  expect_error(R"({"op":"scale","id":1,"factor":[1,1]})", error_code::bad_argument, "factor");
  expect_error(R"({"op":"scale","id":1})", error_code::bad_argument, "factor: missing");
  expect_error(R"({"op":"scale","id":1,"factor":2,"angle":1})", error_code::bad_argument,
               "\"angle\"");
}

TEST(CommandJson, RejectsBadTwists) {
  const std::string axis = R"({"op":"twist","from":[0,0,0],"to":[0,0,1],)";
  expect_error(R"({"op":"twist","from":[1,2,3],"to":[1,2,3],"angle":1})", error_code::bad_argument,
               "to");
  expect_error(R"({"op":"twist","to":[1,2,3],"angle":1})", error_code::bad_argument,
               "from: missing");
  expect_error(axis + R"("ramp":"linear"})", error_code::bad_argument, "angle: missing");
  expect_error(axis + R"("angle":1,"end_angle":2})", error_code::bad_argument, "angle");
  expect_error(axis + R"("angle":1,"region":{"mode":"paper","distance":0}})",
               error_code::bad_argument, "region.distance");
  expect_error(axis + R"("angle":1,"region":{"mode":"paper","distance":-1}})",
               error_code::bad_argument, "region.distance");
  expect_error(axis + R"("angle":1,"region":{"mode":"paper"}})", error_code::bad_argument,
               "region.distance: missing");
  expect_error(axis + R"("angle":1,"region":{"mode":"auto","distance":1}})",
               error_code::bad_argument, "region.distance");
  expect_error(axis + R"("angle":1,"region":{"mode":"blender"}})", error_code::bad_argument,
               "region.mode");
  expect_error(axis + R"("angle":1,"region":{}})", error_code::bad_argument, "region.mode");
  expect_error(axis + R"("angle":1,"region":{"mode":"auto","size":1}})", error_code::bad_argument,
               "region: unknown field \"size\"");
  expect_error(axis + R"("angle":1,"limits":[0.5,0.5]})", error_code::bad_argument, "limits");
  expect_error(axis + R"("angle":1,"limits":[0.9,0.1]})", error_code::bad_argument, "limits");
  expect_error(axis + R"("angle":1,"limits":[0.1]})", error_code::bad_argument, "limits");
  expect_error(axis + R"("angle":1,"ramp":"cubic"})", error_code::bad_argument, "ramp");
  expect_error(axis + R"("angle":1,"falloff":-1})", error_code::bad_argument, "falloff");
  expect_error(axis + R"("angle":1,"limits":[0,1],"region":{"mode":"paper","distance":1}})",
               error_code::bad_argument, "limits");
  expect_error(axis + R"("angle":1,"mask":{}})", error_code::bad_argument, "mask");
  expect_error(axis + R"("angle":1,"mask":{"vertices":[]}})", error_code::bad_argument,
               "mask.vertices");
  expect_error(axis + R"("angle":1,"mask":{"vertices":[1,-2]}})", error_code::bad_argument,
               "mask.vertices[1]");
  expect_error(axis + R"("angle":1,"mask":{"sphere":{"centre":[0,0,0],"radius":0}}})",
               error_code::bad_argument, "mask.sphere.radius");
  expect_error(axis + R"("angle":1,"mask":{"sphere":{"center":[0,0,0],"radius":1}}})",
               error_code::bad_argument, "\"center\"");
  expect_error(axis + R"("angle":1,"axis":[0,0,1]})", error_code::bad_argument, "\"axis\"");
}

TEST(CommandJson, RejectsBadCommonFields) {
  expect_error(R"({"op":"undo","gesture":5})", error_code::bad_argument, "gesture");
  expect_error(R"({"op":"undo","gesture":""})", error_code::bad_argument, "gesture");
  expect_error(R"({"op":"undo","id":[1]})", error_code::bad_argument, "id");
  expect_error(R"({"op":"undo","id":{"a":1}})", error_code::bad_argument, "id");
  expect_error(R"({"op":"undo","steps":2})", error_code::bad_argument, "\"steps\"");
  expect_error(R"({"op":"undo","id":")" + std::string(200, 'x') + R"("})", error_code::too_large,
               "id");
  expect_error(R"({"op":"undo","gesture":")" + std::string(300, 'x') + R"("})",
               error_code::too_large, "gesture");
}

TEST(CommandJson, EnforcesSizeLimits) {
  CommandLimits limits;
  limits.max_points = 2;
  limits.max_mask_vertices = 3;
  limits.max_text_bytes = 200;
  EXPECT_TRUE(parse_command(
                  R"({"op":"move","points":[{"id":1,"by":[0,0,0]},{"id":2,"by":[0,0,0]}]})", limits)
                  .ok());
  EXPECT_EQ(parse_error(R"({"op":"move","points":[{"id":1,"by":[0,0,0]},{"id":2,"by":[0,0,0]},)"
                        R"({"id":3,"by":[0,0,0]}]})",
                        limits)
                .code,
            error_code::too_large);
  EXPECT_EQ(parse_error(R"({"op":"twist","from":[0,0,0],"to":[0,0,1],"angle":1,)"
                        R"("mask":{"vertices":[1,2,3,4]}})",
                        limits)
                .code,
            error_code::too_large);
  const std::string long_text = R"({"op":"undo","gesture":")" + std::string(190, 'g') + "\"}";
  EXPECT_EQ(parse_error(long_text, limits).code, error_code::too_large);
}

TEST(CommandJson, UnknownFieldNamesAreEchoedAsValidUtf8) {
  // A 100-byte key of 2-byte characters: quoted as printable ASCII (shown(): '?' for each
  // other byte), cut at 64 bytes, as every message quotes wire text.
  std::string key;
  for (int i = 0; i < 50; ++i) key += "\xc3\xa9";
  const Error error = parse_error(R"({"op":"undo",")" + key + R"(":1})");
  EXPECT_EQ(error.code, error_code::bad_argument);
  EXPECT_NO_THROW((void)error_json(error, nullptr).dump());
  EXPECT_EQ(error.message, "unknown field \"" + std::string(64, '?') + "...\"");
  EXPECT_EQ(parse_error(R"({"op":"tw\u00efst"})").message.rfind("op: unknown \"tw??st\" (", 0), 0u);
}

TEST(CommandJson, RequestIdOfAndErrorJson) {
  EXPECT_EQ(request_id_of(json::parse(R"({"op":"move","id":"x7"})")), "x7");
  EXPECT_TRUE(request_id_of(json::parse(R"({"op":"rotate","id":3})")).is_null());
  EXPECT_EQ(request_id_of(json::parse(R"({"op":"rotate","point":2,"id":3})")), 3);
  EXPECT_EQ(request_id_of(json::parse(R"({"op":"rotate","id":3})"), PointField::point), 3);
  EXPECT_TRUE(request_id_of(json::parse(R"({"op":"move","id":[1]})")).is_null());
  EXPECT_TRUE(request_id_of(json::parse("[1]")).is_null());

  const json reply = error_json(make_error(error_code::unknown_op, "op: unknown"), 7);
  EXPECT_EQ(
      reply,
      json::parse(
          R"({"type":"error","id":7,"error":{"code":"unknown_op","message":"op: unknown"}})"));
  EXPECT_TRUE(error_json(Error{"internal", "x"}, nullptr).at("id").is_null());
}

TEST(CommandJson, NeverThrowsOnGarbage) {
  // Every prefix of a valid command, and byte flips of it: an error value or a command.
  const std::string text =
      R"({"op":"twist","from":[0,0,0],"to":[0,0,1],"angle":1,"mask":{"sphere":{"centre":[0,0,0],"radius":1}},"id":"a"})";
  for (std::size_t n = 0; n <= text.size(); ++n) {
    EXPECT_NO_THROW((void)parse_command(std::string_view(text).substr(0, n)));
  }
  for (std::size_t i = 0; i < text.size(); ++i) {
    for (const char c : {'\0', '"', '{', ']', '-', 'e', '\xff'}) {
      std::string mutated = text;
      mutated[i] = c;
      EXPECT_NO_THROW((void)parse_command(mutated));
    }
  }
}

// Version 2 (PointField::point): "point" names the control point, "id" is only the request id.
TEST(CommandJson, PointFieldNamesTheControlPointInBothForms) {
  const auto point_only = [](const std::string& text) {
    return parse_command(text, CommandLimits{}, PointField::point);
  };
  for (const PointField form : {PointField::point_or_id, PointField::point}) {
    auto rotate = parse_command(R"({"op":"rotate","point":4,"axis":[0,1,0],"angle":0.5,"id":"r"})",
                                CommandLimits{}, form);
    ASSERT_TRUE(rotate.ok()) << rotate.error().message;
    EXPECT_EQ(std::get<RotateCommand>(rotate.value().command.body).points,
              (std::vector<std::uint32_t>{4}));
    EXPECT_EQ(rotate.value().request_id, "r");
    auto scale =
        parse_command(R"({"op":"scale","point":5,"factor":2,"id":9})", CommandLimits{}, form);
    ASSERT_TRUE(scale.ok()) << scale.error().message;
    EXPECT_EQ(std::get<ScaleCommand>(scale.value().command.body).points,
              (std::vector<std::uint32_t>{5}));
    EXPECT_EQ(scale.value().request_id, 9);
    auto move = parse_command(R"({"op":"move","points":[{"point":6,"by":[0,1,0]}],"id":1})",
                              CommandLimits{}, form);
    ASSERT_TRUE(move.ok()) << move.error().message;
    EXPECT_EQ(std::get<MoveCommand>(move.value().command.body).points[0].id, 6u);
  }
  // Version 1 also reads "id" as the point (then no request id); version 2 does not.
  auto v1 = parse_command(R"({"op":"scale","id":5,"factor":2})");
  ASSERT_TRUE(v1.ok());
  EXPECT_EQ(std::get<ScaleCommand>(v1.value().command.body).points,
            (std::vector<std::uint32_t>{5}));
  EXPECT_TRUE(v1.value().request_id.is_null());
  EXPECT_EQ(point_only(R"({"op":"scale","id":5,"factor":2})").error().message, "point: missing");
  EXPECT_EQ(point_only(R"({"op":"rotate","id":5,"axis":[0,1,0],"angle":1})").error().message,
            "point: missing");
  const Error unknown = point_only(R"({"op":"move","points":[{"id":6,"by":[0,1,0]}]})").error();
  EXPECT_EQ(unknown.code, error_code::bad_argument);
  EXPECT_NE(unknown.message.find("unknown field \"id\""), std::string::npos) << unknown.message;
  // Not both in one point.
  expect_error(R"({"op":"move","points":[{"point":6,"id":6,"by":[0,1,0]}]})",
               error_code::bad_argument, "not both");
  EXPECT_EQ(point_only(R"({"op":"rotate","point":-1,"axis":[0,1,0],"angle":1})")
                .error()
                .message.substr(0, 6),
            "point:");
}

TEST(CommandJson, CommandJsonNamesPointsAndReadsBackInBothForms) {
  for (const char* text :
       {R"({"op":"move","points":[{"id":3,"to":[1,2,3]},{"point":4,"by":[0,1,0]}]})",
        R"({"op":"rotate","id":3,"axis":[0,1,0],"angle":0.25,"gesture":"g"})",
        R"({"op":"scale","id":2,"factor":[1,2,3]})",
        R"({"op":"rotate","points":[3,1],"axis":[0,1,0],"angle":0.25,"pivot":[0.1,0.2,0.3]})",
        R"({"op":"scale","points":[2,5,8],"factor":1.5})",
        R"({"op":"scale","points":[2],"factor":[1,2,3],"pivot":[0,0,1]})"}) {
    auto parsed = parse_command(text);
    ASSERT_TRUE(parsed.ok()) << text;
    const json written = command_json(parsed.value().command);
    EXPECT_EQ(written.dump().find("\"id\""), std::string::npos) << written.dump();
    for (const PointField form : {PointField::point_or_id, PointField::point}) {
      auto back = parse_command(written, CommandLimits{}, form);
      ASSERT_TRUE(back.ok()) << written.dump() << ": " << back.error().message;
      EXPECT_EQ(command_json(back.value().command), written);
    }
  }
}

// One point without a pivot keeps the shape logs have always had, bit for bit; several
// points, or a pivot, are written as "points" (in order) and "pivot".
TEST(CommandJson, CommandJsonWritesOnePointAsPointAndSeveralAsPoints) {
  const auto written = [](const std::string& text) {
    auto parsed = parse_command(text);
    EXPECT_TRUE(parsed.ok()) << text;
    return parsed.ok() ? command_json(parsed.value().command).dump() : std::string();
  };
  const std::string single = written(R"({"op":"rotate","id":3,"axis":[0,1,0],"angle":0.5})");
  EXPECT_EQ(single, R"({"angle":0.5,"axis":[0.0,1.0,0.0],"op":"rotate","point":3})");
  EXPECT_EQ(written(R"({"op":"rotate","points":[3],"axis":[0,1,0],"angle":0.5})"), single);
  EXPECT_EQ(written(R"({"op":"scale","points":[3],"factor":2})"),
            R"({"factor":[2.0,2.0,2.0],"op":"scale","point":3})");
  const json several =
      json::parse(written(R"({"op":"rotate","points":[9,3],"axis":[0,1,0],"angle":0.5})"));
  EXPECT_EQ(several["points"], json::array({9, 3}));
  EXPECT_FALSE(several.contains("point"));
  EXPECT_FALSE(several.contains("pivot"));
  const json pivoted =
      json::parse(written(R"({"op":"scale","point":3,"factor":2,"pivot":[0.1,-2,3e10]})"));
  EXPECT_EQ(pivoted["points"], json::array({3}));
  EXPECT_EQ(pivoted["pivot"], json::array({0.1, -2.0, 3e10}));
  EXPECT_FALSE(pivoted.contains("point"));
}

}  // namespace
}  // namespace deformd::protocol
