// protocol/glb.hpp: the GLB container (RFC-like layout of the glTF 2.0 spec, read here by hand)
// and its content read back by tinygltf's loader: positions bit for bit, indices, normals.

#include "protocol/glb.hpp"

#include <gtest/gtest.h>
#include <tiny_gltf.h>

#include <cstring>

#include "core/generate.hpp"
#include "core/mesh.hpp"

namespace deformd::protocol {
namespace {

std::uint32_t u32_at(const std::string& bytes, std::size_t offset) {
  std::uint32_t v;
  std::memcpy(&v, bytes.data() + offset, 4);
  return v;
}

template <class T>
std::vector<T> read_accessor(const tinygltf::Model& model, int index) {
  const auto& accessor = model.accessors.at(index);
  const auto& view = model.bufferViews.at(accessor.bufferView);
  const auto& buffer = model.buffers.at(view.buffer);
  const std::size_t components = accessor.type == TINYGLTF_TYPE_VEC3 ? 3 : 1;
  std::vector<T> out(accessor.count * components);
  EXPECT_EQ(view.byteLength, out.size() * sizeof(T));
  std::memcpy(out.data(), buffer.data.data() + view.byteOffset + accessor.byteOffset,
              out.size() * sizeof(T));
  return out;
}

Mesh test_mesh() {
  Mesh mesh = make_sphere();
  compute_vertex_normals(mesh);
  mesh.positions[4] = 0.1f + 1e-7f;  // a value a decimal round trip would change
  return mesh;
}

TEST(Glb, TheContainerIsAsTheSpecSays) {
  const std::string glb = write_glb(test_mesh());
  ASSERT_GE(glb.size(), 28u);
  EXPECT_EQ(glb.substr(0, 4), "glTF");
  EXPECT_EQ(u32_at(glb, 4), 2u);          // version
  EXPECT_EQ(u32_at(glb, 8), glb.size());  // total length
  const std::uint32_t json_length = u32_at(glb, 12);
  EXPECT_EQ(glb.substr(16, 4), "JSON");
  EXPECT_EQ(json_length % 4, 0u);
  const std::size_t bin = 20 + json_length;
  ASSERT_LE(bin + 8, glb.size());
  EXPECT_EQ(glb.substr(bin + 4, 4), std::string("BIN\0", 4));
  EXPECT_EQ(bin + 8 + u32_at(glb, bin), glb.size());
}

TEST(Glb, TinygltfReadsBackTheSameMesh) {
  const Mesh mesh = test_mesh();
  const std::string glb = write_glb(mesh);
  tinygltf::Model model;
  tinygltf::TinyGLTF loader;
  std::string error, warning;
  ASSERT_TRUE(loader.LoadBinaryFromMemory(&model, &error, &warning,
                                          reinterpret_cast<const unsigned char*>(glb.data()),
                                          static_cast<unsigned>(glb.size())))
      << error;
  EXPECT_EQ(model.asset.version, "2.0");
  EXPECT_EQ(model.asset.generator, "deformd");
  ASSERT_EQ(model.meshes.size(), 1u);
  ASSERT_EQ(model.meshes[0].primitives.size(), 1u);
  const auto& primitive = model.meshes[0].primitives[0];
  EXPECT_EQ(primitive.mode, TINYGLTF_MODE_TRIANGLES);
  const auto positions = read_accessor<float>(model, primitive.attributes.at("POSITION"));
  ASSERT_EQ(positions.size(), mesh.positions.size());
  EXPECT_EQ(std::memcmp(positions.data(), mesh.positions.data(), positions.size() * 4), 0);
  EXPECT_EQ(read_accessor<std::uint32_t>(model, primitive.indices), mesh.triangles);
  EXPECT_EQ(read_accessor<float>(model, primitive.attributes.at("NORMAL")), mesh.normals);
  const auto& accessor = model.accessors[primitive.attributes.at("POSITION")];
  const Box3 box = bounding_box(mesh);
  EXPECT_EQ(accessor.minValues, (std::vector<double>{box.min[0], box.min[1], box.min[2]}));
  EXPECT_EQ(accessor.maxValues, (std::vector<double>{box.max[0], box.max[1], box.max[2]}));
  ASSERT_EQ(model.scenes.size(), 1u);
  EXPECT_EQ(model.nodes.at(model.scenes[0].nodes.at(0)).mesh, 0);
}

TEST(Glb, ZeroNormalsBecomeUnitAndNoNormalsNoAttribute) {
  Mesh mesh = test_mesh();
  mesh.normals[0] = mesh.normals[1] = mesh.normals[2] = 0;
  tinygltf::Model model;
  tinygltf::TinyGLTF loader;
  std::string error, warning;
  std::string glb = write_glb(mesh);
  ASSERT_TRUE(loader.LoadBinaryFromMemory(&model, &error, &warning,
                                          reinterpret_cast<const unsigned char*>(glb.data()),
                                          static_cast<unsigned>(glb.size())));
  const auto normals =
      read_accessor<float>(model, model.meshes[0].primitives[0].attributes.at("NORMAL"));
  EXPECT_EQ((std::vector<float>(normals.begin(), normals.begin() + 3)),
            (std::vector<float>{0, 0, 1}));
  mesh.normals.clear();
  glb = write_glb(mesh);
  tinygltf::Model bare;
  ASSERT_TRUE(loader.LoadBinaryFromMemory(&bare, &error, &warning,
                                          reinterpret_cast<const unsigned char*>(glb.data()),
                                          static_cast<unsigned>(glb.size())));
  EXPECT_EQ(bare.meshes[0].primitives[0].attributes.count("NORMAL"), 0u);
}

TEST(Glb, PreconditionsAreChecked) {
  Mesh mesh = test_mesh();
  mesh.triangles[5] = static_cast<std::uint32_t>(mesh.vertex_count());
  EXPECT_THROW(write_glb(mesh), std::invalid_argument);
  mesh = test_mesh();
  mesh.normals.pop_back();
  EXPECT_THROW(write_glb(mesh), std::invalid_argument);
  mesh = test_mesh();
  mesh.positions.pop_back();
  EXPECT_THROW(write_glb(mesh), std::invalid_argument);
}

}  // namespace
}  // namespace deformd::protocol
