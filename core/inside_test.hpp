#pragma once
// Which points lie inside a closed triangle mesh (paper 2.2.1, step 2).

#include <cstddef>
#include <cstdint>
#include <vector>

#include "mesh.hpp"

namespace deformd {

enum class InsideTest {
  /// Ray parity against an AABB tree of the triangles (CGAL Side_of_triangle_mesh): exact for
  /// closed meshes whatever their shape.
  robust,
  /// The paper's heuristic: outside if any of (a) n.(q-r) > 0 for the nearest vertex r and its
  /// normal n, (b) q outside the bounding box, (c) q-r on the outer side of a face around r.
  paper,
};

/// result[k] = 1 when point k (points[3k..3k+3), doubles) is inside `mesh`, else 0.
/// Pre-condition: mesh.normals filled (compute_vertex_normals).
std::vector<std::uint8_t> points_inside_mesh(const Mesh& mesh, const double* points,
                                             std::size_t count, InsideTest test);

}  // namespace deformd
