#include "core/mesh_io.hpp"

#include <gtest/gtest.h>
#include <unistd.h>

#include <algorithm>
#include <array>
#include <cmath>
#include <cstring>
#include <filesystem>
#include <fstream>
#include <limits>
#include <random>
#include <sstream>
#include <string>
#include <thread>
#include <vector>

#include "core/generate.hpp"
#include "core/model.hpp"
#include "test_meshes.hpp"

namespace deformd {
namespace {

namespace fs = std::filesystem;

/// A fresh directory per test, removed afterwards.
class TempDir {
 public:
  TempDir() {
    const auto* info = testing::UnitTest::GetInstance()->current_test_info();
    path_ = fs::temp_directory_path() /
            ("deformd_mesh_io_" + std::to_string(::getpid()) + "_" + info->name());
    fs::remove_all(path_);
    fs::create_directories(path_);
  }
  ~TempDir() { fs::remove_all(path_); }
  std::string file(const std::string& name) const { return (path_ / name).string(); }
  std::string write(const std::string& name, const std::string& bytes) const {
    std::ofstream(file(name), std::ios::binary) << bytes;
    return file(name);
  }
  std::vector<std::string> entries() const {
    std::vector<std::string> names;
    for (const auto& entry : fs::directory_iterator(path_)) {
      names.push_back(entry.path().filename().string());
    }
    return names;
  }

 private:
  fs::path path_;
};

std::string slurp(const std::string& path) {
  std::ifstream in(path, std::ios::binary);
  return std::string(std::istreambuf_iterator<char>(in), {});
}

void append_u32(std::string& out, std::uint32_t v) {
  for (int k = 0; k < 4; ++k) out.push_back(static_cast<char>((v >> (8 * k)) & 0xff));
}
void append_f32(std::string& out, float f) {
  std::uint32_t bits;
  std::memcpy(&bits, &f, 4);
  append_u32(out, bits);
}

// A unit square in z = 0 as two triangles; corners 0 (0,0) 1 (1,0) 2 (1,1) 3 (0,1).
const std::vector<float> square_positions = {0, 0, 0, 1, 0, 0, 1, 1, 0, 0, 1, 0};

const std::string square_obj = "# square\nv 0 0 0\nv 1 0 0\nv 1 1 0\nv 0 1 0\nf 1 2 3 4\n";
const std::string square_off = "OFF\n4 1 0\n0 0 0\n1 0 0\n1 1 0\n0 1 0\n4 0 1 2 3\n";
const std::string square_ply_ascii =
    "ply\nformat ascii 1.0\nelement vertex 4\nproperty float x\nproperty float y\n"
    "property float z\nelement face 2\nproperty list uchar int vertex_indices\nend_header\n"
    "0 0 0\n1 0 0\n1 1 0\n0 1 0\n3 0 1 2\n3 0 2 3\n";
const std::string square_stl_ascii =
    "solid square\n"
    " facet normal 0 0 1\n  outer loop\n   vertex 0 0 0\n   vertex 1 0 0\n   vertex 1 1 0\n"
    "  endloop\n endfacet\n"
    " facet normal 0 0 1\n  outer loop\n   vertex 0 0 0\n   vertex 1 1 0\n   vertex 0 1 0\n"
    "  endloop\n endfacet\n"
    "endsolid square\n";

std::string square_ply_binary(float first_x = 0.0f) {
  std::string out =
      "ply\nformat binary_little_endian 1.0\nelement vertex 4\nproperty float x\n"
      "property float y\nproperty float z\nelement face 2\n"
      "property list uchar int vertex_indices\nend_header\n";
  std::vector<float> p = square_positions;
  p[0] = first_x;
  for (const float f : p) append_f32(out, f);
  for (const auto& face : {std::array<std::uint32_t, 3>{0, 1, 2}, {0, 2, 3}}) {
    out.push_back(3);
    for (const std::uint32_t corner : face) append_u32(out, corner);
  }
  return out;
}

/// The square as binary PLY with a header OpenMesh's own parser gets wrong (CRLF, comments
/// before end_header, stray spaces) and extra vertex and face properties.
std::string square_ply_binary_variant() {
  std::string out =
      "ply\r\nformat binary_little_endian 1.0\r\ncomment by hand\r\nelement vertex 4\r\n"
      "property float x\r\nproperty float y\r\nproperty float   z\r\nproperty float nx\r\n"
      "property uchar red\r\nelement face 2\r\nproperty list uint8 uint vertex_indices\r\n"
      "property uchar flags\r\nelement edge 0\r\nproperty list uchar int vertex1\r\n"
      "comment last\r\nend_header\r\n";
  for (std::size_t i = 0; i < 4; ++i) {
    for (int k = 0; k < 3; ++k) append_f32(out, square_positions[3 * i + k]);
    append_f32(out, 0.5f);
    out.push_back('\x7f');
  }
  for (const auto& face : {std::array<std::uint32_t, 3>{0, 1, 2}, {0, 2, 3}}) {
    out.push_back(3);
    for (const std::uint32_t corner : face) append_u32(out, corner);
    out.push_back('\x01');
  }
  return out;
}

std::string square_off_binary() {
  std::string out = "OFF BINARY\n";
  for (const std::uint32_t count : {4u, 1u, 0u}) append_u32(out, count);
  for (const float p : square_positions) append_f32(out, p);
  for (const std::uint32_t v : {4u, 0u, 1u, 2u, 3u}) append_u32(out, v);
  return out;
}

std::string square_stl_binary(float first_x = 0.0f) {
  std::string out(80, ' ');
  out.replace(0, 13, "binary square");
  append_u32(out, 2);
  const float corners[2][9] = {{first_x, 0, 0, 1, 0, 0, 1, 1, 0}, {0, 0, 0, 1, 1, 0, 0, 1, 0}};
  for (const auto& triangle : corners) {
    for (const float n : {0.0f, 0.0f, 1.0f}) append_f32(out, n);
    for (const float c : triangle) append_f32(out, c);
    out.append(2, '\0');
  }
  return out;
}

/// The two triangles of the square, whichever diagonal and rotation the reader produced:
/// both triangles counter-clockwise seen from +z, together covering area 1.
void expect_square(const Mesh& mesh) {
  ASSERT_EQ(mesh.positions, square_positions);
  ASSERT_EQ(mesh.face_count(), 2u);
  double area = 0;
  for (std::size_t f = 0; f < 2; ++f) {
    const std::uint32_t* t = &mesh.triangles[3 * f];
    const float* a = &mesh.positions[3 * t[0]];
    const float* b = &mesh.positions[3 * t[1]];
    const float* c = &mesh.positions[3 * t[2]];
    const double z = (b[0] - a[0]) * (c[1] - a[1]) - (b[1] - a[1]) * (c[0] - a[0]);
    EXPECT_GT(z, 0.0);
    area += z / 2;
  }
  EXPECT_DOUBLE_EQ(area, 1.0);
  ASSERT_EQ(mesh.normals.size(), mesh.positions.size());
  for (std::size_t i = 0; i < mesh.vertex_count(); ++i)
    EXPECT_FLOAT_EQ(mesh.normals[3 * i + 2], 1.0f);
}

void expect_valid(const Mesh& mesh) {
  ASSERT_GT(mesh.vertex_count(), 0u);
  ASSERT_GT(mesh.face_count(), 0u);
  ASSERT_EQ(mesh.positions.size() % 3, 0u);
  ASSERT_EQ(mesh.normals.size(), mesh.positions.size());
  for (const float p : mesh.positions) ASSERT_TRUE(std::isfinite(p));
  for (const std::uint32_t v : mesh.triangles) ASSERT_LT(v, mesh.vertex_count());
}

/// Runs `read` and checks that it throws a MeshError whose message names `source` and
/// contains `word`.
template <typename Read>
void expect_mesh_error(Read read, const std::string& source, const std::string& word) {
  try {
    read();
    ADD_FAILURE() << "no MeshError; expected one about '" << word << "' for " << source;
  } catch (const MeshError& e) {
    const std::string what = e.what();
    EXPECT_NE(what.find(source), std::string::npos) << what;
    EXPECT_NE(what.find(word), std::string::npos) << what;
    EXPECT_EQ(e.source(), source);
    // Sizes over MeshLimits (the only errors tested by the word "limit") say so by kind too.
    EXPECT_EQ(e.kind(), word == "limit" ? MeshError::Kind::over_limit : MeshError::Kind::malformed)
        << what;
  }
}

void expect_file_error(const std::string& path, const std::string& word,
                       const MeshLimits& limits = {}) {
  expect_mesh_error([&] { read_mesh(path, limits); }, path, word);
}

TEST(MeshFormat, NamesAndExtensions) {
  EXPECT_EQ(parse_mesh_format("OBJ"), MeshFormat::obj);
  EXPECT_EQ(parse_mesh_format("stl"), MeshFormat::stl);
  EXPECT_EQ(parse_mesh_format("gltf"), std::nullopt);
  EXPECT_EQ(mesh_format_from_path("/a.b/mesh.Ply"), MeshFormat::ply);
  EXPECT_EQ(mesh_format_from_path("/a.off/mesh"), std::nullopt);
  EXPECT_EQ(mesh_format_from_path("mesh.off.gz"), std::nullopt);
  for (const MeshFormat f : {MeshFormat::obj, MeshFormat::off, MeshFormat::ply, MeshFormat::stl}) {
    EXPECT_EQ(parse_mesh_format(mesh_format_name(f)), f);
  }
}

TEST(MeshIo, GeneratedMeshesRoundTripExactlyThroughEveryWritableFormat) {
  std::vector<Mesh> meshes = {make_sphere({.radius = 1.3, .subdivisions = 2}), make_torus(),
                              make_square_pillar(), make_cylinder()};
  // Values whose shortest decimal form needs all nine digits, and the extremes of float.
  meshes[0].positions[0] = 1.0f / 3.0f;
  meshes[0].positions[1] = std::numeric_limits<float>::max();
  meshes[0].positions[2] = -std::numeric_limits<float>::min();
  meshes[0].positions[3] = std::numeric_limits<float>::denorm_min();
  meshes[0].positions[4] = -0.0f;
  meshes[0].positions[5] = 16777217.0f;
  for (const MeshFormat format : {MeshFormat::obj, MeshFormat::off, MeshFormat::ply}) {
    for (const Mesh& mesh : meshes) {
      SCOPED_TRACE(mesh_format_name(format));
      const Mesh back = read_mesh(write_mesh(mesh, format), format, "round trip");
      ASSERT_EQ(back.positions.size(), mesh.positions.size());
      EXPECT_EQ(std::memcmp(back.positions.data(), mesh.positions.data(),
                            mesh.positions.size() * sizeof(float)),
                0);
      EXPECT_EQ(back.triangles, mesh.triangles);
    }
  }
}

// OBJ carries the vertex normals: a `vn` per vertex, faces `f a//a ...`; read independently
// line by line, every value is the mesh's float exactly, and the file reads back as it was.
TEST(MeshIo, ObjWritesTheVertexNormalsAndFacesThatNameThem) {
  Mesh mesh = make_torus();
  compute_vertex_normals(mesh);
  ASSERT_EQ(mesh.normals.size(), mesh.positions.size());
  const std::string text = write_mesh(mesh, MeshFormat::obj);
  std::istringstream lines(text);
  std::vector<float> positions, normals;
  std::vector<std::uint32_t> triangles;
  std::string line;
  while (std::getline(lines, line)) {
    std::istringstream in(line);
    std::string tag;
    in >> tag;
    if (tag == "v" || tag == "vn") {
      for (int k = 0; k < 3; ++k) {
        std::string value;
        in >> value;
        (tag == "v" ? positions : normals).push_back(std::strtof(value.c_str(), nullptr));
      }
    } else if (tag == "f") {
      for (int k = 0; k < 3; ++k) {
        std::string corner;
        in >> corner;
        const std::size_t slashes = corner.find("//");
        ASSERT_NE(slashes, std::string::npos) << line;
        EXPECT_EQ(corner.substr(0, slashes), corner.substr(slashes + 2)) << line;
        triangles.push_back(static_cast<std::uint32_t>(std::stoul(corner.substr(0, slashes)) - 1));
      }
    }
  }
  EXPECT_EQ(positions, mesh.positions);
  EXPECT_EQ(normals, mesh.normals);
  EXPECT_EQ(triangles, mesh.triangles);
  const Mesh back = read_mesh(text, MeshFormat::obj, "normals");
  EXPECT_EQ(back.positions, mesh.positions);
  EXPECT_EQ(back.triangles, mesh.triangles);

  // Without normals (or with the wrong count) no vn.
  Mesh bare = mesh;
  bare.normals.clear();
  const std::string plain = write_mesh(bare, MeshFormat::obj);
  EXPECT_EQ(plain.find("vn"), std::string::npos);
  EXPECT_EQ(plain.find("//"), std::string::npos);
  bare.normals.assign(3, 0.0f);
  EXPECT_EQ(write_mesh(bare, MeshFormat::obj), plain);
  // A normal that overflowed (coordinates near float's range) is written as 0 0 0, and the
  // other formats do not mind it.
  Mesh broken = mesh;
  broken.normals[7] = std::numeric_limits<float>::quiet_NaN();
  std::istringstream again(write_mesh(broken, MeshFormat::obj));
  std::size_t k = 0;
  while (std::getline(again, line)) {
    if (line.rfind("vn ", 0) != 0) continue;
    if (k == 2) {
      EXPECT_EQ(line, "vn 0 0 0");
    } else {
      EXPECT_NE(line, "vn 0 0 0") << k;
    }
    ++k;
  }
  EXPECT_EQ(k, mesh.vertex_count());
  EXPECT_NO_THROW(write_mesh(broken, MeshFormat::ply));
  // OFF and PLY keep positions and faces only.
  EXPECT_EQ(write_mesh(mesh, MeshFormat::off),
            write_mesh(Mesh{mesh.positions, mesh.triangles, {}}, MeshFormat::off));
}

TEST(MeshIo, WritesFilesThatReadBack) {
  const TempDir dir;
  const Mesh torus = make_torus();
  for (const std::string name : {"t.obj", "t.off", "t.ply"}) {
    write_mesh(torus, dir.file(name));
    const Mesh back = read_mesh(dir.file(name));
    EXPECT_EQ(back.positions, torus.positions) << name;
    EXPECT_EQ(back.triangles, torus.triangles) << name;
  }
  EXPECT_EQ(slurp(dir.file("t.ply")).substr(0, 36), "ply\nformat binary_little_endian 1.0\n");
  std::vector<std::string> names = dir.entries();
  std::sort(names.begin(), names.end());
  EXPECT_EQ(names, (std::vector<std::string>{"t.obj", "t.off", "t.ply"}))
      << "a temporary file was left behind";
}

TEST(MeshIo, FailedWriteLeavesTheTargetAsItWas) {
  const TempDir dir;
  const std::string target = dir.write("keep.off", "old content");
  Mesh broken = make_sphere({.subdivisions = 0});
  broken.triangles[4] = 999;
  expect_mesh_error([&] { write_mesh(broken, target); }, target, "missing vertex");
  Mesh not_finite = make_sphere({.subdivisions = 0});
  not_finite.positions[7] = std::nanf("");
  expect_mesh_error([&] { write_mesh(not_finite, target); }, target, "NaN");
  const std::string stl = dir.file("keep.stl");
  expect_mesh_error([&] { write_mesh(not_finite, stl); }, stl, "STL");
  const std::string unknown = dir.file("keep.xyz");
  expect_mesh_error([&] { write_mesh(make_torus(), unknown); }, unknown, "unknown");
  const std::string nowhere = dir.file("missing_dir/mesh.obj");
  expect_mesh_error([&] { write_mesh(make_torus(), nowhere); }, nowhere, "temporary");
  EXPECT_EQ(slurp(target), "old content");
  EXPECT_EQ(dir.entries(), std::vector<std::string>{"keep.off"});
  EXPECT_THROW(write_mesh(make_torus(), MeshFormat::stl), MeshError);
}

TEST(MeshIo, ReadsEveryFormatKeepingTheFileVertices) {
  const TempDir dir;
  MeshReadReport report;
  expect_square(read_mesh(dir.write("q.obj", square_obj), {}, &report));
  EXPECT_EQ(report.polygons_triangulated, 1u);
  expect_square(read_mesh(dir.write("q.off", square_off), {}, &report));
  EXPECT_EQ(report.polygons_triangulated, 1u);
  expect_square(read_mesh(dir.write("a.ply", square_ply_ascii), {}, &report));
  EXPECT_EQ(report.polygons_triangulated, 0u);
  expect_square(read_mesh(dir.write("b.ply", square_ply_binary())));
  // STL has no shared vertices: OpenMesh's reader merges corners at exactly equal positions,
  // numbering them in order of first appearance (here the file's corners 0 1 2 _ _ 5).
  expect_square(read_mesh(dir.write("a.stl", square_stl_ascii)));
  expect_square(read_mesh(dir.write("b.stl", square_stl_binary())));
  EXPECT_EQ(read_mesh(square_stl_binary(), MeshFormat::stl, "upload").triangles,
            (std::vector<std::uint32_t>{0, 1, 2, 0, 2, 3}));
}

TEST(MeshIo, ReadsCommonTextVariants) {
  MeshReadReport report;
  // OBJ: negative (relative) indices, texture/normal references, CRLF, colours after x y z.
  expect_square(
      read_mesh("v 0 0 0 1 0 0\r\nv 1 0 0\r\nv 1 1 0\r\nv 0 1 0\r\nvt 0 0\r\nvn 0 0 1\r\n"
                "f -4/1/1 -3/1/1 -2/1/1\r\nf 1//1 3//1 4//1\r\nmtllib /dev/zero\r\n",
                MeshFormat::obj, "variants.obj"));
  // OFF: comments, colours, no final newline.
  expect_square(
      read_mesh("# made by hand\nOFF # header\n4 2 0\n0 0 0\n1 0 0 # corner\n1 1 0\n0 1 0\n"
                "3 0 1 2\n3 0 2 3",
                MeshFormat::off, "variants.off"));
  expect_square(read_mesh("OFF 4 1 0\n0 0 0\n1 0 0\n1 1 0\n0 1 0\n4 0 1 2 3\n", MeshFormat::off,
                          "one_line_header.off"));
  expect_square(read_mesh(square_ply_binary_variant(), MeshFormat::ply, "variant.ply"));
  expect_square(
      read_mesh("COFF\n4 1 0\n0 0 0 255 0 0 255\n1 0 0 0 255 0 255\n1 1 0 0 0 255 255\n"
                "0 1 0 9 9 9 255\n4 0 1 2 3\n",
                MeshFormat::off, "colours.off", {}, &report));
  EXPECT_EQ(report.polygons_triangulated, 1u);
}

TEST(MeshIo, PolygonsAreFanTriangulatedInOrder) {
  MeshReadReport report;
  const Mesh hexagon = read_mesh(
      "OFF\n6 1 0\n1 0 0\n0.5 0.8 0\n-0.5 0.8 0\n-1 0 0\n-0.5 -0.8 0\n0.5 -0.8 0\n6 0 1 2 3 4 5\n",
      MeshFormat::off, "hexagon.off", {}, &report);
  EXPECT_EQ(hexagon.triangles, (std::vector<std::uint32_t>{0, 1, 2, 0, 2, 3, 0, 3, 4, 0, 4, 5}));
  EXPECT_EQ(report.polygons_triangulated, 1u);
}

TEST(MeshIo, NonManifoldMeshesKeepEveryFaceAndVertex) {
  // Three triangles on one edge (a "complex edge" OpenMesh's half-edge mesh refuses), one of
  // them wound the other way, and a vertex shared by two fans (a non-manifold vertex).
  const std::string off =
      "OFF\n8 5 0\n0 0 0\n1 0 0\n0 1 0\n0 -1 0\n0 0 1\n2 1 0\n2 -1 0\n3 0 0\n"
      "3 0 1 2\n3 0 3 1\n3 1 0 4\n3 1 5 6\n3 7 6 5\n";
  for (const MeshFormat format : {MeshFormat::off, MeshFormat::obj, MeshFormat::ply}) {
    const Mesh source = read_mesh(off, MeshFormat::off, "fin.off");
    const Mesh mesh = read_mesh(write_mesh(source, format), format, "fin");
    EXPECT_EQ(mesh.vertex_count(), 8u);
    EXPECT_EQ(mesh.triangles,
              (std::vector<std::uint32_t>{0, 1, 2, 0, 3, 1, 1, 0, 4, 1, 5, 6, 7, 6, 5}));
  }
}

TEST(MeshIo, DegenerateFacesAreRemovedAndUnreferencedVerticesKept) {
  MeshReadReport report;
  // Faces: good, repeated corner, zero area (collinear), fewer than three corners. Vertex 3
  // is used only by the zero-area face and vertex 4 by none.
  const Mesh mesh =
      read_mesh("OFF\n5 4 0\n0 0 0\n1 0 0\n0 1 0\n2 0 0\n5 5 5\n3 0 1 2\n3 0 1 1\n3 0 1 3\n2 0 1\n",
                MeshFormat::off, "degenerate.off", {}, &report);
  EXPECT_EQ(mesh.vertex_count(), 5u);
  EXPECT_EQ(mesh.triangles, (std::vector<std::uint32_t>{0, 1, 2}));
  EXPECT_EQ(report.degenerate_faces_removed, 3u);
  EXPECT_EQ(report.unreferenced_vertices, 2u);
  for (int k = 9; k < 15; ++k) EXPECT_EQ(mesh.normals[k], 0.0f);
  // OpenMesh's OBJ reader drops a face of fewer than three distinct corners itself: counted.
  const Mesh obj = read_mesh("v 0 0 0\nv 1 0 0\nv 0 1 0\nf 1 2 3\nf 1 2 2\n", MeshFormat::obj,
                             "degenerate.obj", {}, &report);
  EXPECT_EQ(obj.face_count(), 1u);
  EXPECT_EQ(report.degenerate_faces_removed, 1u);
  EXPECT_EQ(report.unreferenced_vertices, 0u);
  // So does its STL reader for a triangle whose corners coincide.
  std::string stl = square_stl_ascii;
  stl.insert(stl.rfind("endsolid"),
             "facet normal 0 0 1\nouter loop\nvertex 1 1 0\nvertex 1 1 0\nvertex 0 1 0\n"
             "endloop\nendfacet\n");
  EXPECT_EQ(read_mesh(stl, MeshFormat::stl, "degenerate.stl", {}, &report).face_count(), 2u);
  EXPECT_EQ(report.degenerate_faces_removed, 1u);
}

TEST(MeshIo, ReadsTheBunny) {
  MeshReadReport report;
  const Mesh bunny = read_mesh(test::testdata_path("bunny.off"), {}, &report);
  EXPECT_EQ(bunny.vertex_count(), 1839u);
  EXPECT_EQ(bunny.face_count(), 3674u);
  EXPECT_EQ(report.degenerate_faces_removed, 0u);
  EXPECT_EQ(report.unreferenced_vertices, 0u);
  expect_valid(bunny);
}

TEST(MeshIoErrors, MissingFileUnknownExtensionAndNotAFile) {
  const TempDir dir;
  expect_file_error(dir.file("absent.obj"), "not found");
  expect_file_error(dir.write("mesh.xyz", square_off), "unknown mesh format");
  expect_file_error(dir.write("mesh", square_off), "unknown mesh format");
  fs::create_directories(dir.file("folder.off"));
  expect_file_error(dir.file("folder.off"), "not a regular file");
}

TEST(MeshIoErrors, EmptyAndGarbageFiles) {
  const TempDir dir;
  std::string garbage;
  for (int i = 0; i < 300; ++i) garbage.push_back(static_cast<char>((i * 7919 + 13) % 256));
  const std::vector<std::pair<std::string, std::string>> not_a_mesh = {{"obj", "no vertices"},
                                                                       {"off", "not an OFF file"},
                                                                       {"ply", "not a PLY file"},
                                                                       {"stl", "not an STL file"}};
  for (const auto& [ext, word] : not_a_mesh) {
    expect_file_error(dir.write("empty." + ext, ""), "empty");
    expect_file_error(dir.write("blank." + ext, "\n\n  \n"), word);
    expect_file_error(dir.write("garbage." + ext, garbage), word);
  }
  expect_file_error(dir.write("text.off", "hello world\n"), "not an OFF file");
  expect_file_error(dir.write("binary.off", square_off_binary()), "binary OFF");
  expect_file_error(dir.write("text.ply", "hello world\n"), "not a PLY file");
  expect_file_error(dir.write("text.stl", "hello world\n"), "not an STL file");
  expect_file_error(dir.write("text.obj", "hello world\n"), "no vertices");
  expect_file_error(dir.write("points.obj", "v 0 0 0\nv 1 0 0\nv 0 1 0\n"), "no faces");
  expect_file_error(dir.write("points.off", "OFF\n3 0 0\n0 0 0\n1 0 0\n0 1 0\n"), "no faces");
  expect_file_error(dir.write("flat.off", "OFF\n3 1 0\n0 0 0\n1 0 0\n2 0 0\n3 0 1 2\n"),
                    "degenerate");
}

TEST(MeshIoErrors, NotFiniteCoordinates) {
  const TempDir dir;
  expect_file_error(dir.write("nan.obj", "v nan 0 0\nv 1 0 0\nv 0 1 0\nf 1 2 3\n"), "NaN");
  expect_file_error(dir.write("inf.obj", "v 0 0 0\nv 1e39 0 0\nv 0 1 0\nf 1 2 3\n"), "infinite");
  expect_file_error(dir.write("nan.off", "OFF\n3 1 0\n0 0 0\n1 nan 0\n0 1 0\n3 0 1 2\n"), "NaN");
  expect_file_error(dir.write("inf.off", "OFF\n3 1 0\n0 0 0\n1 0 -inf\n0 1 0\n3 0 1 2\n"),
                    "infinite");
  std::string ply = square_ply_ascii;
  ply.replace(ply.find("1 1 0"), 5, "1 NaN 0");
  expect_file_error(dir.write("nan.ply", ply), "NaN");
  expect_file_error(dir.write("nanb.ply", square_ply_binary(std::nanf(""))), "NaN");
  expect_file_error(dir.write("infb.ply", square_ply_binary(INFINITY)), "infinite");
  std::string stl = square_stl_ascii;
  stl.replace(stl.find("vertex 1 0 0"), 12, "vertex 1 0 nan");
  expect_file_error(dir.write("nan.stl", stl), "NaN");
  expect_file_error(dir.write("nanb.stl", square_stl_binary(std::nanf(""))), "NaN");
}

TEST(MeshIoErrors, FacesIndexingMissingVertices) {
  const TempDir dir;
  expect_file_error(dir.write("big.obj", "v 0 0 0\nv 1 0 0\nv 0 1 0\nf 1 2 4\n"), "missing vertex");
  expect_file_error(dir.write("neg.obj", "v 0 0 0\nv 1 0 0\nv 0 1 0\nf 1 2 -4\n"),
                    "missing vertex");
  expect_file_error(dir.write("zero.obj", "v 0 0 0\nv 1 0 0\nv 0 1 0\nf 0 1 2\n"), "from 1");
  expect_file_error(dir.write("word.obj", "v 0 0 0\nv 1 0 0\nv 0 1 0\nf 1 2 x\n"), "bad face");
  expect_file_error(dir.write("big.off", "OFF\n3 1 0\n0 0 0\n1 0 0\n0 1 0\n3 0 1 3\n"),
                    "missing vertex");
  expect_file_error(dir.write("huge.off", "OFF\n3 1 0\n0 0 0\n1 0 0\n0 1 0\n3 0 1 4000000000\n"),
                    "missing vertex");
  std::string ply = square_ply_ascii;
  ply.replace(ply.find("3 0 2 3"), 7, "3 0 2 9");
  expect_file_error(dir.write("big.ply", ply), "missing vertex");
}

TEST(MeshIoErrors, TruncatedAndMalformedData) {
  const TempDir dir;
  expect_file_error(dir.write("short.off", "OFF\n4 2 0\n0 0 0\n1 0 0\n1 1 0\n0 1 0\n3 0 1 2\n"),
                    "ends early");
  expect_file_error(dir.write("word.off", "OFF\n3 1 0\n0 0 0\n1 zero 0\n0 1 0\n3 0 1 2\n"),
                    "'zero' at line 4");
  expect_file_error(dir.write("short.obj", "v 0 0\nv 1 0 0\nv 0 1 0\nf 1 2 3\n"),
                    "three coordinates at line 1");
  const std::string binary = square_ply_binary();
  expect_file_error(dir.write("short.ply", binary.substr(0, binary.size() - 3)), "truncated");
  const std::string stl = square_stl_ascii;
  expect_file_error(dir.write("short.stl", stl.substr(0, stl.find("vertex 0 1 0"))), "ends early");
}

TEST(MeshIoErrors, PlyLayoutsOpenMeshCannotRead) {
  const std::string vertices =
      "ply\nformat ascii 1.0\nelement vertex 3\nproperty float x\nproperty float y\n"
      "property float z\n";
  const std::string body = "end_header\n0 0 0\n1 0 0\n0 1 0\n3 0 1 2\n";
  const auto expect_rejected = [&](const std::string& bytes, const std::string& word) {
    expect_mesh_error([&] { read_mesh(bytes, MeshFormat::ply, "layout.ply"); }, "layout.ply", word);
  };
  expect_rejected(vertices +
                      "element face 1\nproperty uchar flags\n"
                      "property list uchar int vertex_indices\n" +
                      body,
                  "before 'vertex_indices'");
  expect_rejected(vertices +
                      "property list uchar float weights\nelement face 1\n"
                      "property list uchar int vertex_indices\n" +
                      body,
                  "unsupported list property 'weights'");
  expect_rejected(vertices + body, "no faces");
  expect_rejected(
      "ply\nformat ascii 1.0\nelement vertex 3\nproperty float x\nproperty float y\n"
      "element face 1\nproperty list uchar int vertex_indices\n" +
          body,
      "x, y and z");
  std::string big_endian = square_ply_binary();
  big_endian.replace(big_endian.find("little"), 6, "big");
  expect_rejected(big_endian, "big-endian");
  expect_rejected("ply\nformat ascii 1.0\nelement vertex 3\n", "no end_header");
  expect_rejected("ply\nformat ascii 1.0\nelement padding 4000000000\n" +
                      vertices.substr(vertices.find("element")) +
                      "element face 1\nproperty list uchar int vertex_indices\n" + body,
                  "without properties");
}

TEST(MeshIoErrors, Limits) {
  const TempDir dir;
  const std::string off = dir.write("square.off", square_off);
  expect_file_error(off, "limit", {.max_bytes = 10});
  expect_file_error(off, "limit", {.max_vertices = 3});
  expect_file_error(off, "limit", {.max_faces = 1});  // the quad makes two triangles
  // Header counts are checked before anything is allocated for them.
  expect_file_error(dir.write("claims.off", "OFF\n4000000000 1 0\n0 0 0\n"), "limit");
  expect_file_error(dir.write("claims.ply",
                              "ply\nformat ascii 1.0\nelement vertex 3000000000\n"
                              "property float x\nproperty float y\n"
                              "property float z\nend_header\n0 0 0\n"),
                    "limit");
  std::string stl = square_stl_binary();
  expect_file_error(dir.write("claims.stl", stl), "limit", {.max_faces = 1});
  for (const std::string name : {"square.obj", "square.ply", "square.stl"}) {
    const std::string bytes = name == "square.obj"   ? square_obj
                              : name == "square.ply" ? square_ply_ascii
                                                     : square_stl_ascii;
    const std::string path = dir.write(name, bytes);
    expect_file_error(path, "limit", {.max_vertices = 3});
    expect_file_error(path, "limit", {.max_faces = 1});
  }
  expect_mesh_error([] { read_mesh(square_off, MeshFormat::off, "upload", {.max_bytes = 5}); },
                    "upload", "limit");
}

TEST(MeshIoErrors, OpenMeshPrintsNothing) {
  testing::internal::CaptureStderr();
  testing::internal::CaptureStdout();
  const std::vector<std::string> bad_ply = {"ply\nformat ascii 1.0\nnonsense\n",
                                            "ply\nformat ascii 9.0\nend_header\n",
                                            square_ply_binary().substr(0, 200)};
  for (const std::string& bad : bad_ply) {
    EXPECT_THROW(read_mesh(bad, MeshFormat::ply, "bad.ply"), MeshError);
  }
  EXPECT_THROW(read_mesh("v 0 0 0\nvt x\nf 1 1 1\n", MeshFormat::obj, "bad.obj"), MeshError);
  EXPECT_EQ(testing::internal::GetCapturedStdout(), "");
  EXPECT_EQ(testing::internal::GetCapturedStderr(), "");
}

/// Every prefix of a small valid file, a few byte values at every position and random
/// corruptions must read as a valid mesh or throw MeshError: no crash, hang or other exception.
TEST(MeshIoRobustness, EveryTruncationAndByteCorruption) {
  const MeshLimits limits{.max_bytes = 1 << 20, .max_vertices = 10'000, .max_faces = 10'000};
  const Mesh sphere = make_sphere({.subdivisions = 0});
  const std::vector<std::pair<MeshFormat, std::string>> fixtures = {
      {MeshFormat::obj, square_obj},
      {MeshFormat::obj, write_mesh(sphere, MeshFormat::obj)},
      {MeshFormat::off, square_off},
      {MeshFormat::off, write_mesh(sphere, MeshFormat::off)},
      {MeshFormat::ply, square_ply_binary_variant()},
      {MeshFormat::ply, square_ply_ascii},
      {MeshFormat::ply, square_ply_binary()},
      {MeshFormat::ply, write_mesh(sphere, MeshFormat::ply)},
      {MeshFormat::stl, square_stl_ascii},
      {MeshFormat::stl, square_stl_binary()},
  };
  std::size_t reads = 0, valid = 0;
  const auto try_read = [&](const std::string& bytes, MeshFormat format) {
    ++reads;
    try {
      const Mesh mesh = read_mesh(bytes, format, "fuzz", limits);
      expect_valid(mesh);
      ++valid;
    } catch (const MeshError& e) {
      EXPECT_EQ(e.source(), "fuzz");
    }
  };
  for (const auto& [format, bytes] : fixtures) {
    SCOPED_TRACE(bytes.substr(0, 20));
    EXPECT_NO_THROW(expect_valid(read_mesh(bytes, format, "fuzz", limits)));
    for (std::size_t length = 0; length <= bytes.size(); ++length) {
      try_read(bytes.substr(0, length), format);
    }
    for (std::size_t i = 0; i < bytes.size(); ++i) {
      for (const char value : {'\0', '9', '-', ' ', '\n', '#', '\xff', '\x7f'}) {
        std::string corrupted = bytes;
        corrupted[i] = value;
        try_read(corrupted, format);
      }
    }
    std::mt19937 random(7);
    for (int trial = 0; trial < 300; ++trial) {
      std::string corrupted = bytes;
      for (int k = 0; k < 1 + trial % 4; ++k) {
        corrupted[random() % corrupted.size()] = static_cast<char>(random() % 256);
      }
      try_read(corrupted, format);
    }
  }
  EXPECT_GT(valid, 0u);
  EXPECT_LT(valid, reads);
}

TEST(MeshIo, ValidationAloneThrowsWhatTheReadThrowsBeforeParsing) {
  const MeshLimits limits{.max_bytes = 1 << 20, .max_vertices = 10'000, .max_faces = 10'000};
  const Mesh sphere = make_sphere({.subdivisions = 0});
  const std::vector<std::pair<MeshFormat, std::string>> fixtures = {
      {MeshFormat::obj, write_mesh(sphere, MeshFormat::obj)},
      {MeshFormat::off, square_off},
      {MeshFormat::ply, square_ply_ascii},
      {MeshFormat::ply, square_ply_binary()},
      {MeshFormat::stl, square_stl_ascii},
      {MeshFormat::stl, square_stl_binary()},
  };
  // The pre-scan's own refusals, one per format (and the size).
  EXPECT_THROW(validate_mesh_bytes("", MeshFormat::off, "u"), MeshError);
  EXPECT_THROW(validate_mesh_bytes(square_off, MeshFormat::off, "u", {.max_bytes = 5}), MeshError);
  EXPECT_THROW(validate_mesh_bytes("v 0 0\nf 1 2 3\n", MeshFormat::obj, "u"), MeshError);
  EXPECT_THROW(validate_mesh_bytes("OFF BINARY\n", MeshFormat::off, "u"), MeshError);
  EXPECT_THROW(validate_mesh_bytes("ply\nformat ascii 1.0\n", MeshFormat::ply, "u"), MeshError);
  EXPECT_THROW(validate_mesh_bytes("solid s\nouter loop\nvertex 0 0 nan\n", MeshFormat::stl, "u"),
               MeshError);
  // Data only the parse reads: the pre-scan lets it through, the read refuses it.
  const std::string short_off = "OFF\n4 2 0\n0 0 0\n1 0 0\n1 1 0\n0 1 0\n3 0 1 2\n";
  EXPECT_NO_THROW(validate_mesh_bytes(short_off, MeshFormat::off, "u"));
  EXPECT_THROW(read_mesh(short_off, MeshFormat::off, "u"), MeshError);
  // On every truncation of the fixtures: a refusal by validation alone is the read's refusal,
  // with the same message; what validation passes, the read may still refuse.
  std::size_t refused = 0, passed = 0;
  for (const auto& [format, bytes] : fixtures) {
    SCOPED_TRACE(bytes.substr(0, 20));
    EXPECT_NO_THROW(validate_mesh_bytes(bytes, format, "v", limits));
    for (std::size_t length = 0; length <= bytes.size(); ++length) {
      const std::string cut = bytes.substr(0, length);
      try {
        validate_mesh_bytes(cut, format, "v", limits);
        ++passed;
      } catch (const MeshError& e) {
        ++refused;
        try {
          read_mesh(cut, format, "v", limits);
          ADD_FAILURE() << "validation refused what the read accepts: " << e.what();
        } catch (const MeshError& read_error) {
          EXPECT_STREQ(read_error.what(), e.what());
          EXPECT_EQ(read_error.kind(), e.kind());
        }
      }
    }
  }
  EXPECT_GT(refused, 0u);
  EXPECT_GT(passed, 0u);
}

TEST(MeshIo, ConcurrentReadsAgree) {
  const std::string bunny = slurp(test::testdata_path("bunny.off"));
  const std::string obj = write_mesh(read_mesh(bunny, MeshFormat::off, "bunny"), MeshFormat::obj);
  const Mesh expected = read_mesh(bunny, MeshFormat::off, "bunny");
  std::vector<int> agreed(4, 0);
  std::vector<std::thread> threads;
  for (int t = 0; t < 4; ++t) {
    threads.emplace_back([&, t] {
      for (int i = 0; i < 5; ++i) {
        const Mesh mesh = t % 2 ? read_mesh(bunny, MeshFormat::off, "bunny")
                                : read_mesh(obj, MeshFormat::obj, "bunny.obj");
        agreed[t] += mesh.positions == expected.positions && mesh.triangles == expected.triangles;
      }
    });
  }
  for (auto& thread : threads) thread.join();
  EXPECT_EQ(agreed, (std::vector<int>{5, 5, 5, 5}));
}

TEST(MeshIo, IndicesAndCountsThatDoNotFitAreRefusedNamingTheLine) {
  const std::string obj_head = "v 0 0 0\nv 1 0 0\nv 0 1 0\n";
  for (const std::string corner :
       {"2147483648", "-2147483648", "99999999999999999999", "4294967297"}) {
    SCOPED_TRACE(corner);
    const std::string text = obj_head + "f 1 2 " + corner + "\n";
    expect_mesh_error([&] { read_mesh(text, MeshFormat::obj, "upload"); }, "upload", "line 4");
  }
  EXPECT_NO_THROW(read_mesh(obj_head + "f 1 2 -1\n", MeshFormat::obj, "upload"));

  for (const std::string counts : {"-3 1 0", "3 -1 0", "3 1 -1", "3 x 0", "3 1.5 0"}) {
    SCOPED_TRACE(counts);
    const std::string text = "OFF\n" + counts + "\n0 0 0\n1 0 0\n0 1 0\n3 0 1 2\n";
    expect_mesh_error([&] { read_mesh(text, MeshFormat::off, "upload"); }, "upload", "count");
  }
  EXPECT_NO_THROW(read_mesh("OFF 3 1 0\n0 0 0\n1 0 0\n0 1 0\n3 0 1 2\n", MeshFormat::off, "u"));
}

TEST(MeshIo, CoordinatesBeyondTheLimitAreRefused) {
  MeshLimits limits;
  limits.max_coordinate = max_model_coordinate;
  for (const std::string value : {"1e30", "-1e16", "3e38"}) {
    SCOPED_TRACE(value);
    const std::string obj = "v 0 0 0\nv " + value + " 0 0\nv 0 1 0\nf 1 2 3\n";
    expect_mesh_error([&] { read_mesh(obj, MeshFormat::obj, "upload", limits); }, "upload",
                      "vertex 1");
    const std::string off = "OFF\n3 1 0\n0 0 0\n0 " + value + " 0\n0 1 0\n3 0 1 2\n";
    expect_mesh_error([&] { read_mesh(off, MeshFormat::off, "upload", limits); }, "upload",
                      "beyond");
  }
  EXPECT_NO_THROW(
      read_mesh("v 0 0 0\nv 1e15 0 0\nv 0 1 0\nf 1 2 3\n", MeshFormat::obj, "u", limits));
  // Without the bound every float is read (the round trips of extreme values rely on it).
  EXPECT_NO_THROW(read_mesh("v 0 0 0\nv 1e30 0 0\nv 0 1 0\nf 1 2 3\n", MeshFormat::obj, "u"));
}

namespace off_reference {

/// What reading `text` as OFF gives: the mesh and report, or that it failed and how.
struct Outcome {
  bool ok = false;
  MeshError::Kind kind = MeshError::Kind::malformed;
  Mesh mesh;
  MeshReadReport report;
};

Outcome read_with(const std::string& text, bool openmesh) {
  Outcome out;
  try {
    out.mesh = openmesh ? read_off_with_openmesh(text, "t.off", {}, &out.report)
                        : read_mesh(text, MeshFormat::off, "t.off", {}, &out.report);
    out.ok = true;
  } catch (const MeshError& error) {
    out.kind = error.kind();
  }
  return out;
}

bool same_floats(const std::vector<float>& a, const std::vector<float>& b) {
  return a.size() == b.size() && std::memcmp(a.data(), b.data(), a.size() * sizeof(float)) == 0;
}

/// The one-pass reader and OpenMesh's agree on `text`: both read the same arrays and report,
/// or both fail with the same kind. With `stricter_allowed`, the one-pass reader may also fail
/// alone (on malformed numbers the stream reads partly), but never read what OpenMesh does not.
::testing::AssertionResult agree(const std::string& text, bool stricter_allowed = false) {
  const Outcome native = read_with(text, false);
  const Outcome reference = read_with(text, true);
  if (!native.ok && !reference.ok) {
    if (native.kind == reference.kind) return ::testing::AssertionSuccess();
    return ::testing::AssertionFailure() << "both fail, of different kinds";
  }
  if (!native.ok && stricter_allowed) return ::testing::AssertionSuccess();
  if (native.ok != reference.ok) {
    return ::testing::AssertionFailure()
           << (native.ok ? "only the one-pass reader reads it" : "only OpenMesh reads it");
  }
  if (!same_floats(native.mesh.positions, reference.mesh.positions) ||
      native.mesh.triangles != reference.mesh.triangles ||
      !same_floats(native.mesh.normals, reference.mesh.normals)) {
    return ::testing::AssertionFailure() << "different arrays";
  }
  if (native.report.polygons_triangulated != reference.report.polygons_triangulated ||
      native.report.degenerate_faces_removed != reference.report.degenerate_faces_removed ||
      native.report.unreferenced_vertices != reference.report.unreferenced_vertices) {
    return ::testing::AssertionFailure() << "different reports";
  }
  return ::testing::AssertionSuccess();
}

/// A random plain OFF file in the forms a well-formed file takes: comments anywhere, counts on
/// the header line or not, any whitespace (CRLF, tabs, faces over several lines), numbers with
/// signs, exponents, many digits, underflowing and denormal values, extra values on vertex
/// lines, polygons, short and degenerate faces, no final newline.
std::string random_off(std::mt19937& random) {
  auto pick = [&](int n) { return int(random() % unsigned(n)); };
  const char* spaces[] = {" ", "  ", "\t", " \t "};
  const char* breaks[] = {"\n", "\r\n", " # note\n", "\n\n", "\n# a comment line\n"};
  auto space = [&] { return std::string(spaces[pick(4)]); };
  auto line_break = [&] { return std::string(breaks[pick(5)]); };
  auto number = [&]() -> std::string {
    std::uniform_real_distribution<double> unit(-1, 1);
    char buffer[64];
    switch (pick(8)) {
      case 0:
        return std::to_string(pick(10) - 5);
      case 1:
        std::snprintf(buffer, sizeof buffer, "%.3e", unit(random) * 1e4);
        return buffer;
      case 2:
        std::snprintf(buffer, sizeof buffer, "+%.9f", std::abs(unit(random)));
        return buffer;
      case 3:
        std::snprintf(buffer, sizeof buffer, "%.25f", unit(random));  // beyond float's digits
        return buffer;
      case 4:
        return pick(2) ? "1e-50" : "-1.4e-45";  // underflow to zero, the least denormal
      case 5:
        return pick(2) ? ".5" : "-3.";
      default:
        std::snprintf(buffer, sizeof buffer, "%.9g", unit(random));
        return buffer;
    }
  };
  const int vertices = 3 + pick(12);
  const int faces = 1 + pick(10);
  std::string text = pick(3) == 0 ? "# header comment\n" : "";
  text += "OFF";
  text += pick(2) ? space() + std::to_string(vertices) + space() + std::to_string(faces) + " 0"
                  : line_break() + std::to_string(vertices) + space() + std::to_string(faces) +
                        space() + "0";
  text += line_break();
  for (int v = 0; v < vertices; ++v) {
    text += number() + space() + number() + (pick(6) == 0 ? "\n" : space()) + number();
    if (pick(4) == 0) text += space() + std::to_string(pick(256)) + " 0 0";  // colours, ignored
    text += line_break();
  }
  for (int f = 0; f < faces; ++f) {
    const int corners = pick(8) == 0 ? pick(3) : 3 + pick(3);
    if (pick(5) == 0) text += '+';
    text += std::to_string(corners);
    for (int k = 0; k < corners; ++k) {
      text += (pick(10) == 0 ? line_break() : space()) + std::to_string(pick(vertices));
    }
    if (f + 1 < faces || pick(2)) text += line_break();
  }
  return text;
}

}  // namespace off_reference

// The one-pass plain OFF reader reads what OpenMesh's reads: the test meshes, a written scan-like
// mesh, 3,000 random well-formed files; every truncation of some of them; corruptions that keep
// the numbers well-formed (whitespace, '#', a digit for a digit) agree exactly, any other byte may
// make the one-pass reader refuse what the stream reads partly, never read something else.
TEST(MeshIo, PlainOffReaderReadsWhatOpenMeshReads) {
  using off_reference::agree;
  for (const char* name : {"bunny.off"}) {
    EXPECT_TRUE(agree(slurp(test::testdata_path(name)))) << name;
  }
  EXPECT_TRUE(agree(write_mesh(subdivide_midpoint(make_torus(), 1), MeshFormat::off)));

  std::mt19937 random(7);
  int read_by_both = 0;
  for (int i = 0; i < 3000; ++i) {
    const std::string text = off_reference::random_off(random);
    const auto result = agree(text);
    ASSERT_TRUE(result) << text;
    read_by_both += off_reference::read_with(text, false).ok;
  }
  EXPECT_GT(read_by_both, 1500) << "most random files are meshes (some only degenerate faces)";

  // Bytes that keep a file well-formed token by token: whitespace or '#' for any byte, a digit
  // for a digit (a digit for a space could join "1" and "-7" into "1-7", which the stream reads
  // as two numbers).
  const std::string blanks = " \t\n#";
  for (int i = 0; i < 40; ++i) {
    const std::string text = off_reference::random_off(random);
    for (std::size_t cut = 0; cut < text.size(); ++cut) {
      ASSERT_TRUE(agree(text.substr(0, cut))) << "cut at " << cut << " of\n" << text;
    }
    for (int c = 0; c < 200; ++c) {
      std::string bad = text;
      const std::size_t at = random() % bad.size();
      bad[at] = std::isdigit(static_cast<unsigned char>(text[at])) && random() % 2
                    ? char('0' + random() % 10)
                    : blanks[random() % blanks.size()];
      ASSERT_TRUE(agree(bad)) << "byte " << at << " of\n" << bad;
      bad[at] = char(random() % 256);
      ASSERT_TRUE(agree(bad, true)) << "byte " << at << " of\n" << bad;
    }
  }
}

}  // namespace
}  // namespace deformd
