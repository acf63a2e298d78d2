#pragma once
// Triangle meshes as plain contiguous arrays, and the few queries every algorithm needs.

#include <array>
#include <cstddef>
#include <cstdint>
#include <vector>

namespace deformd {

using Vec3f = std::array<float, 3>;
using Vec3d = std::array<double, 3>;

/// A triangle mesh as plain arrays.
/// - positions: 3*V floats, x y z of vertex i at [3i, 3i+3).
/// - triangles: 3*F vertex indices, counter-clockwise seen from outside (outward normals).
/// - normals:   3*V floats, unit area-weighted vertex normals; zero for a vertex that no
///              triangle references. Filled by compute_vertex_normals().
struct Mesh {
  std::vector<float> positions;
  std::vector<std::uint32_t> triangles;
  std::vector<float> normals;

  std::size_t vertex_count() const { return positions.size() / 3; }
  std::size_t face_count() const { return triangles.size() / 3; }
};

/// Axis-aligned box. An empty point set gives min > max.
struct Box3 {
  Vec3d min{0, 0, 0};
  Vec3d max{0, 0, 0};
  Vec3d centre() const;
  /// Length of the diagonal; 0 for an empty box.
  double diagonal() const;
};

/// Bounding box of 3*N packed floats.
Box3 bounding_box(const float* positions, std::size_t vertex_count);
inline Box3 bounding_box(const Mesh& mesh) {
  return bounding_box(mesh.positions.data(), mesh.vertex_count());
}

/// Fills mesh.normals with unit area-weighted vertex normals (zero for unreferenced vertices).
/// Pre-condition: every triangle index < vertex_count().
void compute_vertex_normals(Mesh& mesh);

/// Same, into a caller-owned array of 3*vertex_count floats (no allocation).
void compute_vertex_normals(const float* positions, std::size_t vertex_count,
                            const std::uint32_t* triangles, std::size_t face_count, float* normals);

/// Vertex-to-vertex adjacency in CSR form: the neighbours of vertex i are
/// neighbours[offsets[i] .. offsets[i+1]), ascending, without duplicates.
struct VertexAdjacency {
  std::vector<std::uint32_t> offsets;     ///< vertex_count + 1 entries
  std::vector<std::uint32_t> neighbours;  ///< 2 * edge count entries
};
VertexAdjacency vertex_adjacency(const std::vector<std::uint32_t>& triangles,
                                 std::size_t vertex_count);

/// Unique undirected edges {a, b} with a < b, sorted.
std::vector<std::array<std::uint32_t, 2>> mesh_edges(const std::vector<std::uint32_t>& triangles);

}  // namespace deformd
