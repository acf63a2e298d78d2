#include "protocol/glb.hpp"

#include <tiny_gltf.h>

#include <algorithm>
#include <cmath>
#include <cstring>
#include <limits>
#include <sstream>
#include <stdexcept>

namespace deformd::protocol {
namespace {

/// Appends `bytes` to the buffer (4-byte aligned, as glTF asks of float and uint32 data) and
/// adds a buffer view over them; returns the view's index.
int add_view(tinygltf::Model& model, const void* bytes, std::size_t size, int target) {
  auto& data = model.buffers[0].data;
  data.resize((data.size() + 3) & ~std::size_t{3}, 0);
  tinygltf::BufferView view;
  view.buffer = 0;
  view.byteOffset = data.size();
  view.byteLength = size;
  view.target = target;
  const auto* begin = static_cast<const unsigned char*>(bytes);
  data.insert(data.end(), begin, begin + size);
  model.bufferViews.push_back(view);
  return static_cast<int>(model.bufferViews.size() - 1);
}

int add_accessor(tinygltf::Model& model, int view, int component, int type, std::size_t count) {
  tinygltf::Accessor accessor;
  accessor.bufferView = view;
  accessor.byteOffset = 0;
  accessor.componentType = component;
  accessor.type = type;
  accessor.count = count;
  model.accessors.push_back(accessor);
  return static_cast<int>(model.accessors.size() - 1);
}

void check(const Mesh& mesh) {
  const std::size_t n = mesh.vertex_count();
  if (mesh.positions.size() % 3 != 0) throw std::invalid_argument("glb: positions not 3 a vertex");
  if (mesh.triangles.size() % 3 != 0) throw std::invalid_argument("glb: triangles not 3 indices");
  if (!mesh.normals.empty() && mesh.normals.size() != mesh.positions.size()) {
    throw std::invalid_argument("glb: normals not 3 a vertex");
  }
  for (const std::uint32_t index : mesh.triangles) {
    if (index >= n) throw std::invalid_argument("glb: a triangle index beyond the vertices");
  }
}

}  // namespace

std::string write_glb(const Mesh& mesh) {
  check(mesh);
  const std::size_t n = mesh.vertex_count();
  tinygltf::Model model;
  model.asset.version = "2.0";
  model.asset.generator = "deformd";
  model.buffers.emplace_back();

  tinygltf::Primitive primitive;
  primitive.mode = TINYGLTF_MODE_TRIANGLES;
  const int positions = add_accessor(
      model,
      add_view(model, mesh.positions.data(), mesh.positions.size() * sizeof(float),
               TINYGLTF_TARGET_ARRAY_BUFFER),
      TINYGLTF_COMPONENT_TYPE_FLOAT, TINYGLTF_TYPE_VEC3, n);
  std::vector<double> lo(3, std::numeric_limits<double>::infinity());
  std::vector<double> hi(3, -std::numeric_limits<double>::infinity());
  for (std::size_t i = 0; i < n; ++i) {
    for (int k = 0; k < 3; ++k) {
      lo[k] = std::min(lo[k], double(mesh.positions[3 * i + k]));
      hi[k] = std::max(hi[k], double(mesh.positions[3 * i + k]));
    }
  }
  if (n == 0) lo = hi = {0, 0, 0};
  model.accessors[positions].minValues = lo;
  model.accessors[positions].maxValues = hi;
  primitive.attributes["POSITION"] = positions;

  if (!mesh.normals.empty()) {
    std::vector<float> normals = mesh.normals;
    for (std::size_t i = 0; i < n; ++i) {
      float* v = &normals[3 * i];
      const float length = std::sqrt(v[0] * v[0] + v[1] * v[1] + v[2] * v[2]);
      if (!(length > 0) || !std::isfinite(length)) {
        v[0] = v[1] = 0;
        v[2] = 1;
      }
    }
    primitive.attributes["NORMAL"] = add_accessor(
        model,
        add_view(model, normals.data(), normals.size() * sizeof(float),
                 TINYGLTF_TARGET_ARRAY_BUFFER),
        TINYGLTF_COMPONENT_TYPE_FLOAT, TINYGLTF_TYPE_VEC3, n);
  }
  primitive.indices = add_accessor(
      model,
      add_view(model, mesh.triangles.data(), mesh.triangles.size() * sizeof(std::uint32_t),
               TINYGLTF_TARGET_ELEMENT_ARRAY_BUFFER),
      TINYGLTF_COMPONENT_TYPE_UNSIGNED_INT, TINYGLTF_TYPE_SCALAR, mesh.triangles.size());

  tinygltf::Mesh gltf_mesh;
  gltf_mesh.primitives.push_back(primitive);
  model.meshes.push_back(gltf_mesh);
  tinygltf::Node node;
  node.mesh = 0;
  model.nodes.push_back(node);
  tinygltf::Scene scene;
  scene.nodes.push_back(0);
  model.scenes.push_back(scene);
  model.defaultScene = 0;

  std::ostringstream out;
  tinygltf::TinyGLTF writer;
  if (!writer.WriteGltfSceneToStream(&model, out, false, true)) {
    throw std::runtime_error("glb: tinygltf could not write the model");
  }
  return std::move(out).str();
}

}  // namespace deformd::protocol
