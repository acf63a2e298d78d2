#include "server/demo_meshes.hpp"

#include "core/generate.hpp"
#include "core/mesh_io.hpp"

namespace deformd::server {

std::vector<DemoMesh> demo_meshes() {
  std::vector<DemoMesh> meshes;
  meshes.push_back({"bunny", read_mesh(demo_bunny_off(), MeshFormat::off, "built-in bunny")});
  meshes.push_back({"pillar", make_square_pillar({})});
  return meshes;
}

}  // namespace deformd::server
