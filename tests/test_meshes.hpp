#pragma once
// Meshes shared by the tests: the Stanford bunny (converted by the build) and generated ones.

#include <string>

#include "core/mesh.hpp"
#include "core/mesh_io.hpp"

namespace deformd::test {

inline std::string testdata_path(const std::string& name) {
  return std::string(DEFORMD_TESTDATA_DIR) + "/" + name;
}

/// The Stanford bunny (1839 vertices), read through read_mesh.
inline Mesh bunny() { return read_mesh(testdata_path("bunny.off")); }

}  // namespace deformd::test
