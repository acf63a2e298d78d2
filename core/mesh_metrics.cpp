#include "mesh_metrics.hpp"

#include <algorithm>
#include <array>
#include <cmath>
#include <limits>
#include <numbers>
#include <stdexcept>

#include "mesh.hpp"
#include "vec3.hpp"

namespace deformd {
namespace {

void check(const std::vector<float>& rest, const std::vector<float>& deformed,
           const std::vector<std::uint32_t>& triangles) {
  if (rest.size() != deformed.size() || rest.size() % 3 != 0 || triangles.size() % 3 != 0) {
    throw std::invalid_argument("mesh metrics: arrays of different or wrong sizes");
  }
  const std::size_t n = rest.size() / 3;
  for (const std::uint32_t v : triangles) {
    if (v >= n) throw std::invalid_argument("mesh metrics: triangle index out of range");
  }
}

/// Signed dihedral angle across edge a-b between faces (a, b, c) and (b, a, d): the angle
/// between their normals, signed about the edge direction; NaN for a face of zero area.
double dihedral(const std::vector<float>& p, std::uint32_t a, std::uint32_t b, std::uint32_t c,
                std::uint32_t d) {
  const Vec3d pa = vertex_at(p.data(), a), pb = vertex_at(p.data(), b);
  const Vec3d e = sub(pb, pa);
  const Vec3d n1 = cross(e, sub(vertex_at(p.data(), c), pa));
  const Vec3d n2 = cross(sub(vertex_at(p.data(), d), pa), e);
  const double l1 = norm(n1), l2 = norm(n2), le = norm(e);
  if (l1 == 0 || l2 == 0 || le == 0) return std::numeric_limits<double>::quiet_NaN();
  return std::atan2(dot(cross(n1, n2), e) / le, dot(n1, n2));
}

}  // namespace

double max_edge_stretch(const std::vector<float>& rest, const std::vector<float>& deformed,
                        const std::vector<std::uint32_t>& triangles) {
  check(rest, deformed, triangles);
  double worst = 1;
  for (const auto& [a, b] : mesh_edges(triangles)) {
    const double l0 = norm(sub(vertex_at(rest.data(), a), vertex_at(rest.data(), b)));
    const double l1 = norm(sub(vertex_at(deformed.data(), a), vertex_at(deformed.data(), b)));
    if (l0 == 0) continue;
    if (l1 == 0) return std::numeric_limits<double>::infinity();
    worst = std::max({worst, l1 / l0, l0 / l1});
  }
  return worst;
}

double max_dihedral_change(const std::vector<float>& rest, const std::vector<float>& deformed,
                           const std::vector<std::uint32_t>& triangles) {
  check(rest, deformed, triangles);
  // Half-edges keyed by their undirected edge; an interior edge has exactly two.
  struct HalfEdge {
    std::uint32_t lo, hi, from, to, opposite;
  };
  std::vector<HalfEdge> half;
  half.reserve(triangles.size());
  for (std::size_t f = 0; f < triangles.size(); f += 3) {
    for (int k = 0; k < 3; ++k) {
      const std::uint32_t a = triangles[f + k], b = triangles[f + (k + 1) % 3],
                          c = triangles[f + (k + 2) % 3];
      half.push_back({std::min(a, b), std::max(a, b), a, b, c});
    }
  }
  std::sort(half.begin(), half.end(), [](const HalfEdge& x, const HalfEdge& y) {
    return x.lo != y.lo ? x.lo < y.lo : x.hi < y.hi;
  });
  double worst = 0;
  for (std::size_t i = 0; i < half.size();) {
    std::size_t j = i + 1;
    while (j < half.size() && half[j].lo == half[i].lo && half[j].hi == half[i].hi) ++j;
    if (j - i == 2) {
      const HalfEdge& h = half[i];
      const std::uint32_t other = half[i + 1].opposite;
      const double before = dihedral(rest, h.from, h.to, h.opposite, other);
      const double after = dihedral(deformed, h.from, h.to, h.opposite, other);
      if (!std::isnan(before) && !std::isnan(after)) {
        const double change = std::abs(std::remainder(after - before, 2 * std::numbers::pi));
        worst = std::max(worst, change);
      }
    }
    i = j;
  }
  return worst;
}

}  // namespace deformd
