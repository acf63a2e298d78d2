#include "mesh.hpp"
#include "csr.hpp"

#include <algorithm>
#include <cmath>
#include <limits>

namespace deformd {

Vec3d Box3::centre() const {
  return {(min[0] + max[0]) / 2, (min[1] + max[1]) / 2, (min[2] + max[2]) / 2};
}

double Box3::diagonal() const {
  if (min[0] > max[0]) return 0.0;
  const double dx = max[0] - min[0], dy = max[1] - min[1], dz = max[2] - min[2];
  return std::sqrt(dx * dx + dy * dy + dz * dz);
}

Box3 bounding_box(const float* positions, std::size_t vertex_count) {
  Box3 box;
  constexpr double inf = std::numeric_limits<double>::infinity();
  box.min = {inf, inf, inf};
  box.max = {-inf, -inf, -inf};
  for (std::size_t i = 0; i < vertex_count; ++i) {
    for (int k = 0; k < 3; ++k) {
      const double c = positions[3 * i + k];
      box.min[k] = std::min(box.min[k], c);
      box.max[k] = std::max(box.max[k], c);
    }
  }
  return box;
}

void compute_vertex_normals(const float* positions, std::size_t vertex_count,
                            const std::uint32_t* triangles, std::size_t face_count,
                            float* normals) {
  std::fill(normals, normals + 3 * vertex_count, 0.0f);
  for (std::size_t f = 0; f < face_count; ++f) {
    const std::uint32_t* t = triangles + 3 * f;
    const float* a = positions + 3 * t[0];
    const float* b = positions + 3 * t[1];
    const float* c = positions + 3 * t[2];
    const float e1[3] = {b[0] - a[0], b[1] - a[1], b[2] - a[2]};
    const float e2[3] = {c[0] - a[0], c[1] - a[1], c[2] - a[2]};
    // The cross product's length is twice the area: summing it weights faces by area.
    const float n[3] = {e1[1] * e2[2] - e1[2] * e2[1], e1[2] * e2[0] - e1[0] * e2[2],
                        e1[0] * e2[1] - e1[1] * e2[0]};
    for (int corner = 0; corner < 3; ++corner) {
      float* out = normals + 3 * t[corner];
      out[0] += n[0];
      out[1] += n[1];
      out[2] += n[2];
    }
  }
  for (std::size_t i = 0; i < vertex_count; ++i) {
    float* n = normals + 3 * i;
    const float len = std::sqrt(n[0] * n[0] + n[1] * n[1] + n[2] * n[2]);
    if (len > 0.0f) {
      n[0] /= len;
      n[1] /= len;
      n[2] /= len;
    }
  }
}

void compute_vertex_normals(Mesh& mesh) {
  mesh.normals.resize(mesh.positions.size());
  compute_vertex_normals(mesh.positions.data(), mesh.vertex_count(), mesh.triangles.data(),
                         mesh.face_count(), mesh.normals.data());
}

std::vector<std::array<std::uint32_t, 2>> mesh_edges(const std::vector<std::uint32_t>& triangles) {
  std::vector<std::array<std::uint32_t, 2>> edges;
  edges.reserve(triangles.size());
  for (std::size_t f = 0; f + 2 < triangles.size(); f += 3) {
    for (int k = 0; k < 3; ++k) {
      const std::uint32_t a = triangles[f + k], b = triangles[f + (k + 1) % 3];
      if (a != b) edges.push_back({std::min(a, b), std::max(a, b)});
    }
  }
  std::sort(edges.begin(), edges.end());
  edges.erase(std::unique(edges.begin(), edges.end()), edges.end());
  return edges;
}

VertexAdjacency vertex_adjacency(const std::vector<std::uint32_t>& triangles,
                                 std::size_t vertex_count) {
  const auto edges = mesh_edges(triangles);
  VertexAdjacency adj;
  // Edges are sorted by (a, b): appending in this order leaves every list ascending once the
  // lower neighbours (from edges where i is the larger end) come first.
  build_rows(
      vertex_count,
      [&](auto&& emit) {
        for (const auto& e : edges) emit(e[1], e[0]);
        for (const auto& e : edges) emit(e[0], e[1]);
      },
      adj.offsets, adj.neighbours);
  return adj;
}

}  // namespace deformd
