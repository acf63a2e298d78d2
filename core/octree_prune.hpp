#pragma once
// Reducing a point set to a requested count (paper 2.2.1, step 3, and step 6).

#include <cstddef>
#include <vector>

#include "progress.hpp"

namespace deformd {

struct PruneOptions {
  /// Depth of the finest octree level (1..21): the root cube (the points' bounding cube) is cut
  /// into cells of edge root / 2^max_depth at most.
  int max_depth = 21;
};

/// Reduces `points` (3*n doubles, finite) to exactly min(n, target) points, returned as
/// 3*count doubles. The paper's rule "in each octree cell, replace the two closest points by
/// their midpoint until the count is reached" (2.2.1), made well defined:
///  1. n <= target: the points are returned unchanged (same order).
///  2. Take the coarsest octree level L whose non-empty cells number c_L >= target (the points
///     themselves count as level max_depth + 1). Replace the points of every level-L cell by
///     their centroid. target == 1 gives the centroid of all points.
///  3. Merge c_L - target times: each time, the globally closest pair of points that lie in the
///     same level-(L-1) cell is replaced by its midpoint (ties: the lower cell in Morton order,
///     then the lower pair). Since c_(L-1) < target, every level-(L-1) cell keeps a point.
///     (Only at level max_depth + 1 can a cell hold more than 8 points; those are all within
///     root / 2^max_depth of each other and are merged from the back of the cell.)
/// So every input point lies within the diagonal of a level-(L-1) cell of some output point,
/// and the output is well spread: at most one octree cell's worth of points per level-L cell.
/// Output order: by the Morton order of the level-(L-1) cells. Deterministic, bit for bit.
/// Cost O(n) (radix sort of Morton codes) plus O(c_L log c_L).
/// Throws std::invalid_argument for a non-finite coordinate or max_depth out of range.
/// `progress` (internal, for precompute_model) receives the fraction done, at least every few
/// ms of work, and may throw PrecomputeCancelled; it changes nothing computed.
std::vector<double> prune_points_octree(std::vector<double> points, std::size_t target,
                                        const PruneOptions& options = {},
                                        const detail::Progress& progress = {});

}  // namespace deformd
