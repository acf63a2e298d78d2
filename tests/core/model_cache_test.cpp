#include "core/model_cache.hpp"

#include <gtest/gtest.h>

#include <cstdint>
#include <cstring>
#include <random>
#include <stdexcept>
#include <string>
#include <string_view>
#include <utility>
#include <vector>

#include "core/editor.hpp"
#include "core/generate.hpp"

namespace deformd {
namespace {

/// A precomputed model of a small sphere (the whole pipeline: control points, weights,
/// timings).
DeformationModel sphere_model(int subdivisions) {
  ModelOptions options;
  options.control_points.inner_count = 12;
  options.control_points.outer_count = 12;
  return precompute_model(make_sphere({.radius = 1.0, .subdivisions = subdivisions}), options);
}

template <typename T>
bool same_bits(const std::vector<T>& a, const std::vector<T>& b) {
  return a.size() == b.size() &&
         (a.empty() || std::memcmp(a.data(), b.data(), a.size() * sizeof(T)) == 0);
}

void expect_same_model(const DeformationModel& a, const DeformationModel& b) {
  EXPECT_TRUE(same_bits(a.mesh.positions, b.mesh.positions));
  EXPECT_TRUE(same_bits(a.mesh.normals, b.mesh.normals));
  EXPECT_TRUE(same_bits(a.mesh.triangles, b.mesh.triangles));
  EXPECT_TRUE(same_bits(a.points.positions, b.points.positions));
  EXPECT_TRUE(same_bits(a.points.radii, b.points.radii));
  EXPECT_TRUE(same_bits(a.points.kinds, b.points.kinds));
  EXPECT_EQ(a.weights.vertex_count, b.weights.vertex_count);
  EXPECT_EQ(a.weights.point_count, b.weights.point_count);
  EXPECT_TRUE(same_bits(a.weights.row_offsets, b.weights.row_offsets));
  EXPECT_TRUE(same_bits(a.weights.row_points, b.weights.row_points));
  EXPECT_TRUE(same_bits(a.weights.row_weights, b.weights.row_weights));
  EXPECT_TRUE(same_bits(a.weights.column_offsets, b.weights.column_offsets));
  EXPECT_TRUE(same_bits(a.weights.column_vertices, b.weights.column_vertices));
  EXPECT_TRUE(same_bits(a.weights.column_weights, b.weights.column_weights));
  EXPECT_EQ(std::memcmp(&a.timings.voronoi_ms, &b.timings.voronoi_ms, sizeof(double)), 0);
  EXPECT_EQ(a.timings.inside_ms, b.timings.inside_ms);
  EXPECT_EQ(a.timings.prune_ms, b.timings.prune_ms);
  EXPECT_EQ(a.timings.weights_ms, b.timings.weights_ms);
  EXPECT_EQ(a.timings.voronoi_vertices, b.timings.voronoi_vertices);
  EXPECT_EQ(a.timings.inside_vertices, b.timings.inside_vertices);
}

/// The message of decode_model's std::invalid_argument ("" if it decoded).
std::string refusal(std::string_view bytes) {
  try {
    decode_model(bytes);
  } catch (const std::invalid_argument& error) {
    return error.what();
  }
  return "";
}

TEST(ModelCache, RoundTripGivesTheSameArrays) {
  const DeformationModel model = sphere_model(2);
  ASSERT_GT(model.timings.voronoi_vertices, 0u);
  const std::string bytes = encode_model(model);
  const DeformationModel decoded = decode_model(bytes);
  expect_same_model(model, decoded);
  EXPECT_TRUE(encode_model(decoded) == bytes);

  // Without normals too.
  DeformationModel bare = model;
  bare.mesh.normals.clear();
  const DeformationModel bare_decoded = decode_model(encode_model(bare));
  expect_same_model(bare, bare_decoded);
}

TEST(ModelCache, DecodedModelEditsExactlyAsTheOriginal) {
  const DeformationModel model = sphere_model(2);
  MeshEditor original(model);
  MeshEditor decoded(decode_model(encode_model(model)));
  const auto id = [&](std::size_t j) { return static_cast<std::uint32_t>(j); };
  std::vector<Command> commands;
  for (std::size_t j = 0; j < model.points.size(); j += 3) {
    commands.push_back(Command{MoveCommand{{PointMove{id(j), true, {0.05, -0.02, 0.01}}}}, {}});
  }
  commands.push_back(Command{RotateCommand{{1}, {0, 1, 1}, 0.4, std::nullopt}, {}});
  commands.push_back(Command{ScaleCommand{{2}, {1.3, 1, 0.8}, std::nullopt}, std::string("g")});
  TwistCommand twist;
  twist.axis = {{0, 0, -0.8}, {0, 0, 0.8}};
  twist.options.end_angle = 0.9;
  commands.push_back(Command{twist, std::string("g")});
  commands.push_back(Command{UndoCommand{}, {}});
  commands.push_back(Command{RedoCommand{}, {}});
  commands.push_back(
      Command{MoveCommand{{PointMove{id(model.points.size() - 1), true, {0.1, 0, 0}}}}, {}});
  for (const Command& command : commands) {
    const EditResult a = original.apply(command);
    const EditResult b = decoded.apply(command);
    EXPECT_EQ(a.changed, b.changed);
    ASSERT_TRUE(same_bits(original.positions(), decoded.positions()));
  }
  for (std::uint32_t j = 0; j < model.points.size(); ++j) {
    EXPECT_EQ(std::memcmp(&original.pose(j), &decoded.pose(j), sizeof(PointPose)), 0) << j;
  }
  EXPECT_EQ(original.weight_count(), decoded.weight_count());
}

TEST(ModelCache, EveryTruncationIsRefused) {
  const std::string bytes = encode_model(sphere_model(1));
  for (std::size_t length = 0; length < bytes.size(); ++length) {
    EXPECT_THROW(decode_model(std::string_view(bytes).substr(0, length)), std::invalid_argument)
        << "cut at " << length << " of " << bytes.size();
  }
  EXPECT_NE(refusal(bytes + '\0').find("after the end"), std::string::npos);
}

TEST(ModelCache, ByteFlipsNeverCrash) {
  const std::string bytes = encode_model(sphere_model(1));
  std::mt19937 random(3);
  int decoded = 0, refused = 0;
  for (int trial = 0; trial < 3000; ++trial) {
    std::string bad = bytes;
    for (int flips = 1 + random() % 4; flips > 0; --flips) {
      bad[random() % bad.size()] ^= static_cast<char>(1 + random() % 255);
    }
    DeformationModel model;
    try {
      model = decode_model(bad);
    } catch (const std::invalid_argument&) {
      ++refused;
      continue;
    }
    ++decoded;
    // What decodes is consistent: an editor takes it, and edits run (or are refused).
    MeshEditor editor(std::move(model));
    for (std::uint32_t j = 0; j < editor.control_points().size(); j += 5) {
      try {
        editor.apply(Command{MoveCommand{{PointMove{j, true, {0.1, 0, 0}}}}, {}});
      } catch (const CommandError&) {
      }
    }
  }
  EXPECT_GT(decoded, 0);
  EXPECT_GT(refused, 0);
}

TEST(ModelCache, BadContentsAreRefused) {
  const DeformationModel model = sphere_model(1);
  // Each spoils one array's contents (its size kept, so that encode_model takes it).
  struct Spoil {
    const char* message;  ///< what decode_model's error must say
    void (*spoil)(DeformationModel&);
  };
  const Spoil spoils[] = {
      {"triangle index",
       [](DeformationModel& m) {
         m.mesh.triangles[4] = static_cast<std::uint32_t>(m.mesh.vertex_count());
       }},
      {"kind", [](DeformationModel& m) { m.points.kinds[0] = ControlPointKind{7}; }},
      {"start at 0", [](DeformationModel& m) { m.weights.row_offsets[0] = 1; }},
      {"decrease",
       [](DeformationModel& m) { m.weights.row_offsets[1] = m.weights.row_offsets[2] + 1; }},
      {"end at", [](DeformationModel& m) { --m.weights.row_offsets.back(); }},
      {"ascending", [](DeformationModel& m) { m.weights.row_points[0] = m.weights.point_count; }},
      {"ascending",
       [](DeformationModel& m) {
         // Row 0 holds more than one point: put two of them out of order.
         std::swap(m.weights.row_points[0], m.weights.row_points[1]);
       }},
  };
  ASSERT_GE(model.weights.row_offsets[1], 2u);
  for (const Spoil& spoil : spoils) {
    DeformationModel bad = model;
    spoil.spoil(bad);
    const std::string error = refusal(encode_model(bad));
    EXPECT_NE(error.find(spoil.message), std::string::npos) << spoil.message << ": " << error;
  }

  std::string bytes = encode_model(model);
  bytes[0] ^= 1;
  EXPECT_NE(refusal(bytes).find("magic"), std::string::npos);
  bytes = encode_model(model);
  bytes[8] = 9;
  EXPECT_NE(refusal(bytes).find("version"), std::string::npos);
  EXPECT_NE(refusal("").find("magic"), std::string::npos);
}

TEST(ModelCache, EncodeRefusesArraysOfDisagreeingSizes) {
  const DeformationModel model = sphere_model(1);
  DeformationModel bad = model;
  bad.mesh.normals.pop_back();
  EXPECT_THROW(encode_model(bad), std::invalid_argument);
  bad = model;
  bad.weights.vertex_count += 1;
  EXPECT_THROW(encode_model(bad), std::invalid_argument);
  bad = model;
  bad.points.kinds.pop_back();
  EXPECT_THROW(encode_model(bad), std::invalid_argument);
  bad = model;
  bad.weights.row_points.pop_back();
  EXPECT_THROW(encode_model(bad), std::invalid_argument);
}

}  // namespace
}  // namespace deformd
