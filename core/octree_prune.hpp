#pragma once
// Reducing a point set to a requested count (paper 2.2.1, step 3, and step 6).

#include <cstddef>
#include <vector>

namespace deformd {

struct PruneOptions {
  /// Octree leaves are split until they hold at most this many points.
  std::size_t leaf_capacity = 16;
};

/// Reduces `points` (3*n doubles) to min(n, target) points by repeatedly replacing the two
/// closest points of an octree cell by their midpoint (paper 2.2.1). Deterministic: the same
/// input gives the same output, bit for bit. Returns 3*count doubles.
std::vector<double> prune_points_octree(std::vector<double> points, std::size_t target,
                                        const PruneOptions& options = {});

}  // namespace deformd
