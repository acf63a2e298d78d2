#pragma once
// 3D Voronoi vertices of a point set (paper 2.2.1, step 1).

#include <cstddef>
#include <vector>

namespace deformd {

struct VoronoiOptions {
  /// Build the Delaunay triangulation with CGAL's parallel (TBB) algorithm.
  bool parallel = true;
};

/// Voronoi vertices of the points = circumcentres of the finite cells of their 3D Delaunay
/// triangulation (CGAL, exact predicates). `points` is 3*n floats. Returns 3*k doubles in a
/// deterministic order (the same input gives the same output, bit for bit, also in parallel).
/// Duplicate input points are allowed. Fewer than 4 affinely independent points give none.
std::vector<double> voronoi_vertices(const float* points, std::size_t n,
                                     const VoronoiOptions& options = {});

}  // namespace deformd
