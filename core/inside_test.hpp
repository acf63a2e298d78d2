#pragma once
// Which points lie inside a closed triangle mesh (paper 2.2.1, step 2).

#include <cstddef>
#include <cstdint>
#include <vector>

#include "mesh.hpp"
#include "progress.hpp"

namespace deformd {

enum class InsideTest {
  /// Ray parity along +x, exact: the points are bucketed in a uniform grid over their (y, z)
  /// and the triangles streamed past them once (no structure over the triangles, so a finer
  /// mesh of the same surface costs its extra triangles, not more per point), crossings decided
  /// by exact orientation predicates (CGAL Epick) with the ray's (y, z) symbolically perturbed,
  /// so a ray through an edge or vertex crosses exactly one of the triangles there. Exact for
  /// every point off the surface of a closed (watertight) mesh; points on the surface may go
  /// either way.
  robust,
  /// The paper's heuristic: outside if any of (a) n.(q-r) > 0 for the nearest vertex r (FLANN
  /// kd-tree) and its normal n, (b) q outside the bounding box, (c) q-r on the outer side of a
  /// face around r (face normal . (q-r) > 0; the paper writes "cross product").
  paper,
};

/// result[k] = 1 when point k (points[3k..3k+3), doubles) is inside `mesh`, else 0. Runs on all
/// cores (TBB; limit with a tbb::task_arena). A mesh without triangles holds no point.
/// Pre-condition, checked: mesh.normals filled (compute_vertex_normals) for InsideTest::paper,
/// else std::invalid_argument; fewer than 2^32 points, else std::length_error.
/// `progress` (internal, for precompute_model) receives the fraction done, every few ms of work
/// (for InsideTest::paper not while FLANN builds its k-d tree of the vertices), and may throw
/// PrecomputeCancelled; it changes nothing computed.
std::vector<std::uint8_t> points_inside_mesh(const Mesh& mesh, const double* points,
                                             std::size_t count, InsideTest test,
                                             const detail::Progress& progress = {});

}  // namespace deformd
