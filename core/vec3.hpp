#pragma once
// Small double-precision vector helpers over Vec3d (std::array<double, 3>).

#include <cmath>
#include <cstddef>
#include <cstdint>

#include "mesh.hpp"

namespace deformd {

inline Vec3d sub(const Vec3d& a, const Vec3d& b) {
  return {a[0] - b[0], a[1] - b[1], a[2] - b[2]};
}
inline Vec3d scaled(const Vec3d& a, double s) {
  return {a[0] * s, a[1] * s, a[2] * s};
}
inline double dot(const Vec3d& a, const Vec3d& b) {
  return a[0] * b[0] + a[1] * b[1] + a[2] * b[2];
}
inline Vec3d cross(const Vec3d& a, const Vec3d& b) {
  return {a[1] * b[2] - a[2] * b[1], a[2] * b[0] - a[0] * b[2], a[0] * b[1] - a[1] * b[0]};
}
inline double norm(const Vec3d& a) {
  return std::sqrt(dot(a, a));
}
inline bool finite(const Vec3d& a) {
  return std::isfinite(a[0]) && std::isfinite(a[1]) && std::isfinite(a[2]);
}
/// Vertex v of 3*N packed floats, widened to double.
inline Vec3d vertex_at(const float* positions, std::size_t v) {
  const float* p = positions + 3 * v;
  return {p[0], p[1], p[2]};
}

}  // namespace deformd
