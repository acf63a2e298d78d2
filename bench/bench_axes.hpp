#pragma once
// The twist axis the benchmarks use for a mesh file (bench_twist, bench_frames).

#include "core/mesh.hpp"
#include "core/mesh_metrics.hpp"
#include "core/twist.hpp"

namespace deformd::bench {

/// The axis along the longest side of the mesh's bounding box, through its centre, from one
/// face of the box to the other.
inline TwistAxis long_axis(const Mesh& mesh) {
  const Box3 box = bounding_box(mesh);
  int longest = 0;
  for (int k = 1; k < 3; ++k) {
    if (box.max[k] - box.min[k] > box.max[longest] - box.min[longest]) longest = k;
  }
  TwistAxis axis;
  for (int k = 0; k < 3; ++k) axis.from[k] = axis.to[k] = 0.5 * (box.min[k] + box.max[k]);
  axis.from[longest] = box.min[longest];
  axis.to[longest] = box.max[longest];
  return axis;
}

}  // namespace deformd::bench
