// Binary glTF 2.0 (GLB) of a mesh, for `GET /api/meshes/{id}/mesh?format=glb` (PROTOCOL.md 3):
// written with tinygltf (Debian's libtinygltf-dev).
#pragma once

#include <string>

#include "core/mesh.hpp"

namespace deformd::protocol {

/// One scene, one node, one mesh of one triangle primitive: POSITION (float32 VEC3, with the
/// min and max glTF requires), NORMAL (float32 VEC3, when `mesh.normals` has 3 per vertex;
/// glTF asks for unit length, so zero normals are written as +Z) and uint32 indices, in one
/// buffer. Positions are written bit for bit. asset.generator is "deformd".
/// Pre-conditions (checked, std::invalid_argument): positions a multiple of 3, triangles a
/// multiple of 3 with every index below the vertex count, normals empty or 3 per vertex.
/// Throws std::runtime_error when tinygltf fails to write.
std::string write_glb(const Mesh& mesh);

}  // namespace deformd::protocol
