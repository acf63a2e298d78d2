#pragma once
// Meshes shared by the tests: the Stanford bunny (converted by the build) and generated ones.

#include <cmath>
#include <cstddef>
#include <string>
#include <vector>

#include "core/mesh.hpp"
#include "core/mesh_io.hpp"
#include "core/twist.hpp"

namespace deformd::test {

inline std::string testdata_path(const std::string& name) {
  return std::string(DEFORMD_TESTDATA_DIR) + "/" + name;
}

/// The Stanford bunny (1839 vertices), read through read_mesh.
/// Distance between two points given as 3 floats each, in double.
inline double distance(const float* a, const float* b) {
  const double dx = double{a[0]} - b[0], dy = double{a[1]} - b[1], dz = double{a[2]} - b[2];
  return std::sqrt(dx * dx + dy * dy + dz * dz);
}

inline Mesh bunny() {
  return read_mesh(testdata_path("bunny.off"));
}

/// An axis along one bunny ear, from the data: the ear tip is the highest vertex (y up); the
/// part of the ear above a height is the set of vertices joined to the tip through vertices
/// above it, and the centroid of its lowest slice lies inside the ear.
inline TwistAxis bunny_ear_axis(const Mesh& bunny) {
  const std::size_t n = bunny.vertex_count();
  std::size_t tip = 0;
  for (std::size_t v = 1; v < n; ++v) {
    if (bunny.positions[3 * v + 1] > bunny.positions[3 * tip + 1]) tip = v;
  }
  const double top = bunny.positions[3 * tip + 1];
  const VertexAdjacency adjacency = vertex_adjacency(bunny.triangles, n);
  auto slice_centre = [&](double depth) {
    std::vector<char> reached(n, 0);
    std::vector<std::size_t> stack{tip};
    reached[tip] = 1;
    Vec3d sum{0, 0, 0};
    int count = 0;
    while (!stack.empty()) {
      const std::size_t v = stack.back();
      stack.pop_back();
      if (bunny.positions[3 * v + 1] < top - depth + 0.25) {
        for (int k = 0; k < 3; ++k) sum[k] += bunny.positions[3 * v + k];
        ++count;
      }
      for (std::uint32_t j = adjacency.offsets[v]; j < adjacency.offsets[v + 1]; ++j) {
        const std::uint32_t w = adjacency.neighbours[j];
        if (!reached[w] && bunny.positions[3 * w + 1] > top - depth) {
          reached[w] = 1;
          stack.push_back(w);
        }
      }
    }
    return Vec3d{sum[0] / count, sum[1] / count, sum[2] / count};
  };
  return {slice_centre(1.7), slice_centre(0.4)};
}

}  // namespace deformd::test
