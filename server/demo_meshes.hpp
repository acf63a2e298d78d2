#pragma once
// The meshes `deformd serve` shows when it is given none: the Stanford bunny (built into the
// binary) and the paper's square pillar.

#include <string>
#include <string_view>
#include <vector>

#include "core/mesh.hpp"

namespace deformd::server {

struct DemoMesh {
  std::string id;
  Mesh mesh;
};

/// {"bunny", "pillar"}. Throws MeshError only if the built-in bunny were corrupt.
std::vector<DemoMesh> demo_meshes();

/// The built-in bunny as an OFF file (generated at build time from the npm package `bunny`).
std::string_view demo_bunny_off();

}  // namespace deformd::server
