// The PLY reader of `deformd load`: the server's own binary PLY export read bit for bit, other
// valid layouts, and every truncation (and other damage) rejected without a crash.

#include <gtest/gtest.h>

#include <bit>
#include <cmath>
#include <cstdint>
#include <cstring>
#include <string>
#include <vector>

#include "core/generate.hpp"
#include "core/mesh_io.hpp"
#include "load/ply_reader.hpp"

namespace deformd::load {
namespace {

/// A small pillar, its vertices moved off the grid so that every float has many bits set.
Mesh test_mesh() {
  PillarOptions options;
  options.across = 2;
  options.along = 3;
  Mesh mesh = make_square_pillar(options);
  for (std::size_t i = 0; i < mesh.positions.size(); ++i) {
    mesh.positions[i] += static_cast<float>(i) * 1.0e-3f + 1.0f / 3.0f;
  }
  return mesh;
}

void append_float(std::string& out, float value) {
  const auto bits = std::bit_cast<std::uint32_t>(value);
  for (int k = 0; k < 4; ++k) out += static_cast<char>((bits >> (8 * k)) & 0xff);
}

TEST(PlyReader, ReadsTheServersExportBitForBit) {
  // The server exports with core's writer: this is the same code and format.
  const Mesh mesh = test_mesh();
  const std::string bytes = write_mesh(mesh, MeshFormat::ply);
  const PlyPositions ply = read_ply_positions(bytes);
  EXPECT_EQ(ply.vertex_count, mesh.vertex_count());
  EXPECT_EQ(ply.face_count, mesh.face_count());
  ASSERT_EQ(ply.positions.size(), mesh.positions.size());
  EXPECT_EQ(std::memcmp(ply.positions.data(), mesh.positions.data(),
                        mesh.positions.size() * sizeof(float)),
            0);
}

TEST(PlyReader, EveryTruncationIsRejected) {
  const std::string bytes = write_mesh(test_mesh(), MeshFormat::ply);
  ASSERT_GT(bytes.size(), 100u);
  for (std::size_t size = 0; size < bytes.size(); ++size) {
    EXPECT_THROW(read_ply_positions(std::string_view(bytes).substr(0, size)), PlyError)
        << "truncated to " << size << " of " << bytes.size() << " bytes";
  }
  // And a byte more.
  EXPECT_THROW(read_ply_positions(bytes + '\n'), PlyError);
}

TEST(PlyReader, OtherLayouts) {
  // Properties around x, y, z, a list in the vertex element, an element before the vertices,
  // CRLF lines and comments.
  std::string file =
      "ply\r\nformat binary_little_endian 1.0\r\ncomment made by hand\r\n"
      "element camera 1\r\nproperty double focal\r\n"
      "element vertex 2\r\nproperty uchar flag\r\nproperty list uchar int tags\r\n"
      "property float z\r\nproperty float x\r\nproperty float y\r\nproperty double w\r\n"
      "element face 1\r\nproperty list uchar int vertex_indices\r\nend_header\r\n";
  file += std::string(8, '\0');           // camera.focal
  file += '\x01';                         // flag
  file += '\x02' + std::string(8, '\0');  // two tags
  append_float(file, 3.0f);               // z
  append_float(file, 1.0f);               // x
  append_float(file, 2.0f);               // y
  file += std::string(8, '\0');           // w
  file += '\x00';                         // flag
  file += '\x00';                         // no tags
  append_float(file, -0.0f);
  append_float(file, 4.5f);
  append_float(file, 1e-30f);
  file += std::string(8, '\0');
  file += '\x03' + std::string(12, '\0');  // a face
  const PlyPositions ply = read_ply_positions(file);
  ASSERT_EQ(ply.vertex_count, 2u);
  EXPECT_EQ(ply.face_count, 1u);
  ASSERT_EQ(ply.positions.size(), 6u);
  EXPECT_EQ(ply.positions[0], 1.0f);
  EXPECT_EQ(ply.positions[1], 2.0f);
  EXPECT_EQ(ply.positions[2], 3.0f);
  EXPECT_EQ(ply.positions[3], 4.5f);
  EXPECT_EQ(ply.positions[4], 1e-30f);
  EXPECT_TRUE(std::signbit(ply.positions[5]));
  for (std::size_t size = 0; size < file.size(); ++size) {
    EXPECT_THROW(read_ply_positions(std::string_view(file).substr(0, size)), PlyError) << size;
  }
}

TEST(PlyReader, RejectsWhatItCannotReadExactly) {
  const std::string body(12, '\0');
  const auto header = [&](const std::string& lines) {
    return "ply\nformat binary_little_endian 1.0\n" + lines + "end_header\n";
  };
  const std::string vertex = "element vertex 1\nproperty float x\nproperty float y\n";
  for (const std::string& bad : std::vector<std::string>{
           "",
           "plx\n",
           "ply\nformat ascii 1.0\nelement vertex 1\nproperty float x\nproperty float y\n"
           "property float z\nend_header\n0 0 0\n",
           "ply\nformat binary_big_endian 1.0\n" + vertex + "property float z\nend_header\n" + body,
           "ply\nformat binary_little_endian 2.0\n" + vertex + "property float z\nend_header\n" +
               body,
           "ply\n" + vertex + "property float z\nend_header\n" + body,      // no format
           header(vertex) + body,                                           // no z
           header(vertex + "property double z\n") + std::string(16, '\0'),  // z not float32
           header(vertex + "property list uchar float z\n") + body,
           header(vertex + "property float z\nproperty float z\n") + body,
           header(vertex + "property float z\n" + vertex) + body,  // two vertex elements
           header("element face 0\nproperty list uchar int vertex_indices\n"),  // no vertices
           header(vertex + "property float z\nproperty list float int bad\n") + body + "\0",
           header(vertex + "property float z\nproperty weird q\n") + body,
           header(vertex + "property float z\nbogus line\n") + body,
           header(vertex + "property float z\n\n") + body,
           header("property float x\n" + vertex) + body,
           header("element vertex -1\nproperty float x\nproperty float y\nproperty float z\n"),
           header("element vertex 99999999999999999999999\nproperty float x\nproperty float y\n"
                  "property float z\n"),
           header("element vertex 4294967296\nproperty float x\nproperty float y\n"
                  "property float z\n") +
               body,
           // A negative (signed) list count, and one past the end.
           header(vertex + "property float z\nproperty list char int t\n") + body + "\xff",
           header(vertex + "property float z\nproperty list uint int t\n") + body +
               "\xff\xff\xff\xff",
           "ply\nformat binary_little_endian 1.0\n" + std::string(70000, 'c') + "\n",
           "ply\nformat binary_little_endian 1.0\ncomment \x01\nend_header\n",
       }) {
    EXPECT_THROW(read_ply_positions(bad), PlyError) << bad.substr(0, 120);
  }
  // No properties: records of no bytes, whatever their count.
  const PlyPositions ok = read_ply_positions(
      header("element nothing 18446744073709551615\n" + vertex + "property float z\n") + body);
  EXPECT_EQ(ok.vertex_count, 1u);
}

}  // namespace
}  // namespace deformd::load
