#include "protocol/log_record.hpp"

#include <gtest/gtest.h>

#include <algorithm>
#include <optional>
#include <random>
#include <string>
#include <variant>
#include <vector>

#include "protocol/crc32c.hpp"

namespace deformd::protocol {
namespace {

TEST(Crc32c, CheckValueAndContinuation) {
  // The check value of the CRC-32C catalogue entry (RFC 3720 B.4 uses the same polynomial).
  EXPECT_EQ(crc32c("123456789"), 0xE3069283u);
  EXPECT_EQ(crc32c_portable("123456789"), 0xE3069283u);
  EXPECT_EQ(crc32c(""), 0u);
  // RFC 3720 B.4: 32 bytes of zeros.
  EXPECT_EQ(crc32c(std::string(32, '\0')), 0x8A9136AAu);
  const std::string a = "the quick brown fox ", b = "jumps over the lazy dog";
  EXPECT_EQ(crc32c(b, crc32c(a)), crc32c(a + b));
  EXPECT_EQ(crc32c_portable(b, crc32c_portable(a)), crc32c_portable(a + b));
}

TEST(Crc32c, HardwareAgreesWithTableAtEveryLengthAndAlignment) {
  std::mt19937 rng(7);
  std::string bytes(300, '\0');
  for (char& c : bytes) c = static_cast<char>(rng());
  for (std::size_t start = 0; start < 9; ++start) {
    for (std::size_t length = 0; start + length <= bytes.size(); length += 1 + length / 8) {
      const std::string_view part = std::string_view(bytes).substr(start, length);
      ASSERT_EQ(crc32c(part), crc32c_portable(part)) << start << " " << length;
      ASSERT_EQ(crc32c(part, 0x12345678u), crc32c_portable(part, 0x12345678u));
    }
  }
}

/// Commands of every kind with random values (as parse_command could produce them).
Command random_command(std::mt19937& rng) {
  std::uniform_real_distribution<double> value(-10, 10);
  std::uniform_int_distribution<std::uint32_t> id(0, 5000);
  const auto vec = [&] { return Vec3d{value(rng), value(rng), value(rng)}; };
  // A rotate's or scale's points: 1 to 4 distinct ids (one most often, as editors send).
  const auto points = [&] {
    std::vector<std::uint32_t> out{id(rng)};
    const std::size_t n = rng() % 2 == 0 ? 1 : 1 + rng() % 4;
    while (out.size() < n) {
      const std::uint32_t j = id(rng);
      if (std::find(out.begin(), out.end(), j) == out.end()) out.push_back(j);
    }
    return out;
  };
  const auto pivot = [&]() -> std::optional<Vec3d> {
    if (rng() % 2) return std::nullopt;
    return vec();
  };
  Command c;
  switch (rng() % 8) {
    case 0: {
      MoveCommand move;
      for (unsigned i = 0; i <= rng() % 3; ++i)
        move.points.push_back({id(rng), rng() % 2 == 0, vec()});
      c.body = move;
      break;
    }
    case 1: {
      RotateCommand rotate{points(), Vec3d{1, value(rng), 0}, value(rng), pivot()};
      c.body = rotate;
      break;
    }
    case 2: {
      ScaleCommand scale{points(), Vec3d{0.5, 2.0 / 3.0, 1e-30}, pivot()};
      c.body = scale;
      break;
    }
    case 3:
    case 4: {
      TwistCommand twist;
      twist.axis = {vec(), vec()};
      twist.options.start_angle = value(rng);
      twist.options.end_angle = value(rng) / 3;
      if (rng() % 2) {
        twist.options.region.mode = TwistRegionMode::paper;
        twist.options.region.paper_distance = 0.1 + std::abs(value(rng));
      } else {
        twist.options.region.lower_limit = -0.25;
        twist.options.region.upper_limit = 0.75 + 1e-9;
        twist.options.region.smooth_ramp = rng() % 2 == 0;
        if (rng() % 2) twist.options.region.falloff = std::abs(value(rng));
      }
      if (rng() % 2) twist.options.region.mask_vertices = {id(rng), id(rng)};
      if (rng() % 2) twist.options.region.mask_sphere = TwistSphereMask{vec(), 0.5};
      c.body = twist;
      break;
    }
    case 5:
      c.body = UndoCommand{};
      break;
    case 6:
      c.body = RedoCommand{};
      break;
    default:
      c.body = ResetCommand{};
  }
  if (rng() % 2) c.gesture = "g-" + std::to_string(rng() % 100);
  return c;
}

/// Field by field (doubles compared bit for bit through ==, which -0.0 == 0.0 would fool, so
/// through their text as well in the log test below).
void expect_same(const Command& a, const Command& b) {
  ASSERT_EQ(a.body.index(), b.body.index());
  EXPECT_EQ(a.gesture, b.gesture);
  if (const auto* m = std::get_if<MoveCommand>(&a.body)) {
    const auto& n = std::get<MoveCommand>(b.body);
    ASSERT_EQ(m->points.size(), n.points.size());
    for (std::size_t i = 0; i < m->points.size(); ++i) {
      EXPECT_EQ(m->points[i].id, n.points[i].id);
      EXPECT_EQ(m->points[i].relative, n.points[i].relative);
      EXPECT_EQ(m->points[i].value, n.points[i].value);
    }
  } else if (const auto* r = std::get_if<RotateCommand>(&a.body)) {
    const auto& s = std::get<RotateCommand>(b.body);
    EXPECT_EQ(r->points, s.points);
    EXPECT_EQ(r->axis, s.axis);
    EXPECT_EQ(r->angle, s.angle);
    EXPECT_EQ(r->pivot, s.pivot);
  } else if (const auto* sc = std::get_if<ScaleCommand>(&a.body)) {
    const auto& t = std::get<ScaleCommand>(b.body);
    EXPECT_EQ(sc->points, t.points);
    EXPECT_EQ(sc->factors, t.factors);
    EXPECT_EQ(sc->pivot, t.pivot);
  } else if (const auto* tw = std::get_if<TwistCommand>(&a.body)) {
    const auto& u = std::get<TwistCommand>(b.body);
    EXPECT_EQ(tw->axis.from, u.axis.from);
    EXPECT_EQ(tw->axis.to, u.axis.to);
    const TwistOptions &o = tw->options, &p = u.options;
    EXPECT_EQ(o.region.mode, p.region.mode);
    EXPECT_EQ(o.region.paper_distance, p.region.paper_distance);
    EXPECT_EQ(o.start_angle, p.start_angle);
    EXPECT_EQ(o.end_angle, p.end_angle);
    EXPECT_EQ(o.region.lower_limit, p.region.lower_limit);
    EXPECT_EQ(o.region.upper_limit, p.region.upper_limit);
    EXPECT_EQ(o.region.smooth_ramp, p.region.smooth_ramp);
    EXPECT_EQ(o.region.falloff, p.region.falloff);
    EXPECT_EQ(o.region.mask_vertices, p.region.mask_vertices);
    ASSERT_EQ(o.region.mask_sphere.has_value(), p.region.mask_sphere.has_value());
    if (o.region.mask_sphere) {
      EXPECT_EQ(o.region.mask_sphere->centre, p.region.mask_sphere->centre);
      EXPECT_EQ(o.region.mask_sphere->radius, p.region.mask_sphere->radius);
    }
  }
}

TEST(CommandJson, WrittenCommandsParseBackEqual) {
  std::mt19937 rng(11);
  for (int i = 0; i < 500; ++i) {
    const Command command = random_command(rng);
    const std::string text = command_json(command).dump();
    const auto parsed = parse_command(text);
    ASSERT_TRUE(parsed.ok()) << text << ": " << parsed.error().message;
    expect_same(command, parsed.value().command);
    EXPECT_FALSE(command_json(command).contains("id") &&
                 !std::holds_alternative<RotateCommand>(command.body) &&
                 !std::holds_alternative<ScaleCommand>(command.body));
  }
}

TEST(LogRecord, RoundTripAndPlainJson) {
  std::mt19937 rng(5);
  for (std::uint64_t revision = 1; revision <= 300; ++revision) {
    const Command command = random_command(rng);
    const std::string line = encode_log_record(revision, command);
    ASSERT_EQ(line.back(), '\n');
    ASSERT_EQ(line.find('\n'), line.size() - 1) << "one line";
    const std::string_view text(line.data(), line.size() - 1);
    EXPECT_TRUE(looks_like_log_record(text));
    const auto record = decode_log_record(text);
    ASSERT_TRUE(record.ok()) << line << record.error().message;
    EXPECT_EQ(record.value().revision, revision);
    expect_same(command, record.value().command);
    // Plain JSON whose command part is a command.
    auto object = nlohmann::json::parse(text);
    EXPECT_EQ(object["revision"], revision);
    object.erase("revision");
    object.erase("crc32c");
    EXPECT_TRUE(parse_command(object).ok());
    // Written again from what was read: the same bytes.
    EXPECT_EQ(encode_log_record(revision, record.value().command), line);
  }
}

// "by" names the command's author right after the revision; without one there is none, and
// what is read back writes the same bytes again.
TEST(LogRecord, TheAuthorIsKeptAndLeftOutWhenThereIsNone) {
  Command command;
  command.body = UndoCommand{};
  const std::string line = encode_log_record(7, command, "s12");
  EXPECT_EQ(line.rfind(R"({"revision":7,"by":"s12","op":"undo",)", 0), 0u) << line;
  const std::string_view text(line.data(), line.size() - 1);
  const auto record = decode_log_record(text);
  ASSERT_TRUE(record.ok()) << record.error().message;
  EXPECT_EQ(record.value().author, "s12");
  EXPECT_EQ(encode_log_record(7, record.value().command, record.value().author), line);
  const std::string quoted = encode_log_record(8, command, "a \"b\"\n");
  const auto back = decode_log_record(std::string_view(quoted.data(), quoted.size() - 1));
  ASSERT_TRUE(back.ok()) << quoted;
  EXPECT_EQ(back.value().author, "a \"b\"\n");
  const std::string none = encode_log_record(7, command);
  EXPECT_EQ(none.find("\"by\""), std::string::npos);
  EXPECT_FALSE(
      decode_log_record(std::string_view(none.data(), none.size() - 1)).value().author.has_value());
  auto sign = [](std::string body) {
    char crc[16];
    std::snprintf(crc, sizeof crc, "%08x", static_cast<unsigned>(crc32c(body)));
    return body + R"(,"crc32c":")" + crc + "\"}";
  };
  EXPECT_EQ(decode_log_record(sign(R"({"revision":3,"by":5,"op":"undo")")).error().code,
            "bad_argument");
  EXPECT_EQ(decode_log_record(sign(R"({"revision":3,"by":null,"op":"undo")")).error().code,
            "bad_argument");
}

// "kept_region":true marks a twist that took a kept region; it is left out otherwise, and
// anything but true, or on another command, is refused.
TEST(LogRecord, AKeptRegionIsMarkedOnTheTwistThatTookIt) {
  Command command;
  command.body = TwistCommand{TwistAxis{{0, 0, 0}, {0, 0, 1}}, TwistOptions{}};
  const std::string line = encode_log_record(4, command, "s1", true);
  EXPECT_EQ(line.rfind(R"({"revision":4,"by":"s1","kept_region":true,)", 0), 0u) << line;
  const auto record = decode_log_record(std::string_view(line.data(), line.size() - 1));
  ASSERT_TRUE(record.ok()) << record.error().message;
  EXPECT_TRUE(record.value().kept_region);
  EXPECT_EQ(encode_log_record(4, record.value().command, record.value().author, true), line);
  const std::string plain = encode_log_record(4, command, "s1");
  EXPECT_EQ(plain.find("kept_region"), std::string::npos);
  const auto plain_record = decode_log_record(std::string_view(plain.data(), plain.size() - 1));
  ASSERT_TRUE(plain_record.ok());
  EXPECT_FALSE(plain_record.value().kept_region);
  auto sign = [](std::string body) {
    char crc[16];
    std::snprintf(crc, sizeof crc, "%08x", static_cast<unsigned>(crc32c(body)));
    return body + R"(,"crc32c":")" + crc + "\"}";
  };
  const std::string twist_fields = R"("op":"twist","from":[0,0,0],"to":[0,0,1],"angle":0.5)";
  ASSERT_TRUE(decode_log_record(sign(R"({"revision":3,"kept_region":true,)" + twist_fields)).ok());
  for (const std::string bad : {R"("kept_region":false,)", R"("kept_region":1,)",
                                R"("kept_region":"true",)", R"("kept_region":null,)"}) {
    const auto refused = decode_log_record(sign(R"({"revision":3,)" + bad + twist_fields));
    ASSERT_FALSE(refused.ok()) << bad;
    EXPECT_EQ(refused.error().code, "bad_argument") << bad;
  }
  const auto on_undo = decode_log_record(sign(R"({"revision":3,"kept_region":true,"op":"undo")"));
  ASSERT_FALSE(on_undo.ok());
  EXPECT_EQ(on_undo.error().code, "bad_argument");
}

TEST(LogRecord, EveryCutAndEveryFlippedByteIsRefused) {
  Command command;
  TwistCommand twist;
  twist.axis = {{0, 0, 0}, {0, 0.5, 1}};
  twist.options.end_angle = 1.25;
  command.body = twist;
  command.gesture = "scrub-1";
  const std::string line = encode_log_record(42, command, "s3");
  const std::string_view text(line.data(), line.size() - 1);
  for (std::size_t cut = 0; cut < text.size(); ++cut) {
    EXPECT_FALSE(decode_log_record(text.substr(0, cut)).ok()) << cut;
  }
  for (std::size_t i = 0; i < text.size(); ++i) {
    for (const unsigned char bit : {0x01, 0x20, 0x80}) {
      std::string damaged(text);
      damaged[i] = static_cast<char>(damaged[i] ^ bit);
      const auto record = decode_log_record(damaged);
      EXPECT_FALSE(record.ok()) << "byte " << i << " bit " << int(bit) << ": " << damaged;
    }
  }
}

TEST(LogRecord, RefusesPlainCommandsAndBadRevisions) {
  EXPECT_FALSE(looks_like_log_record(R"({"op":"undo"})"));
  EXPECT_FALSE(decode_log_record(R"({"op":"undo"})").ok());
  // A valid checksum over a record with a bad revision or a request id is still refused.
  auto sign = [](std::string body) {
    char crc[16];
    std::snprintf(crc, sizeof crc, "%08x", static_cast<unsigned>(crc32c(body)));
    return body + R"(,"crc32c":")" + crc + "\"}";
  };
  EXPECT_TRUE(decode_log_record(sign(R"({"revision":3,"op":"undo")")).ok());
  EXPECT_EQ(decode_log_record(sign(R"({"revision":0,"op":"undo")")).error().code, "bad_argument");
  EXPECT_EQ(decode_log_record(sign(R"({"revision":-1,"op":"undo")")).error().code, "bad_argument");
  EXPECT_EQ(decode_log_record(sign(R"({"op":"undo")")).error().code, "bad_argument");
  EXPECT_EQ(decode_log_record(sign(R"({"revision":3,"op":"undo","id":7)")).error().code,
            "bad_argument");
  EXPECT_EQ(decode_log_record(sign(R"({"revision":3,"op":"jump")")).error().code, "unknown_op");
  // The version 1 id of a rotate or scale names its one point; beside "points" it would be a
  // request id, which a record has not.
  EXPECT_TRUE(
      decode_log_record(sign(R"({"revision":3,"op":"scale","id":2,"factor":[2.0,2.0,2.0])")).ok());
  EXPECT_EQ(decode_log_record(
                sign(R"({"revision":3,"op":"scale","points":[2],"id":2,"factor":[2.0,2.0,2.0])"))
                .error()
                .code,
            "bad_argument");
}

TEST(LogRecord, OnePointKeepsItsShapeAndSeveralPointsWithAPivotComeBack) {
  Command one{RotateCommand{{3}, {0, 1, 0}, 0.5, std::nullopt}, std::nullopt};
  const std::string line = encode_log_record(4, one);
  // The record of a one-point rotate as every log before "points" has it.
  EXPECT_EQ(line.substr(0, line.find(",\"crc32c\"")),
            R"({"revision":4,"angle":0.5,"axis":[0.0,1.0,0.0],"op":"rotate","point":3)");

  Command several{ScaleCommand{{8, 2, 5}, {1.5, 1, 0.25}, Vec3d{0.1, -2, 1e-7}}, "pinch"};
  const std::string record = encode_log_record(9, several);
  const auto object = nlohmann::json::parse(record);
  EXPECT_EQ(object["points"], nlohmann::json::array({8, 2, 5}));
  EXPECT_EQ(object["pivot"], nlohmann::json::array({0.1, -2.0, 1e-7}));
  const auto decoded = decode_log_record(std::string_view(record).substr(0, record.size() - 1));
  ASSERT_TRUE(decoded.ok()) << decoded.error().message;
  expect_same(several, decoded.value().command);
  EXPECT_EQ(encode_log_record(9, decoded.value().command), record);
}

}  // namespace
}  // namespace deformd::protocol
