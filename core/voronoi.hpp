#pragma once
// 3D Voronoi vertices of a point set (paper 2.2.1, step 1).

#include <cstddef>
#include <vector>

#include "progress.hpp"

namespace deformd {

struct VoronoiOptions {
  /// Build the Delaunay triangulation with CGAL's parallel (TBB, Parallel_tag) algorithm. Off by
  /// default: its lock-based insertion spins when the cores are busy, and on a loaded machine it
  /// was slower than the sequential build (docs/BENCHMARKS.md, Precompute). The output is the
  /// same either way.
  bool parallel = false;
};

/// Voronoi vertices of the points = circumcentres of the finite cells of their 3D Delaunay
/// triangulation (CGAL Epick, exact predicates; its symbolic perturbation makes the triangulation
/// unique for cospherical points). `points` is 3*n floats. Returns 3*k doubles, one per finite
/// cell (cospherical points give repeated vertices), ordered by the cell's vertices' ranks in the
/// lexicographic order of the distinct points: the same point set gives the same output, bit for
/// bit, whatever its order, its duplicates, or `parallel`. Fewer than 4 affinely independent
/// points give none. With `parallel` the circumcentres are computed on all cores too (the
/// threads of the calling tbb::task_arena; in an arena of one thread the sequential build runs,
/// the same output at less cost).
/// `progress` (internal, for precompute_model) receives the fraction done, every few ms of work
/// but while the triangulation is freed (one call, no reports), and may throw
/// PrecomputeCancelled; it changes nothing computed.
std::vector<double> voronoi_vertices(const float* points, std::size_t n,
                                     const VoronoiOptions& options = {},
                                     const detail::Progress& progress = {});

}  // namespace deformd
