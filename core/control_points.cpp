#include "control_points.hpp"

#include <tbb/task_arena.h>

#include <algorithm>
#include <chrono>
#include <cmath>
#include <limits>
#include <numeric>
#include <stdexcept>

#include "octree_prune.hpp"
#include "voronoi.hpp"

namespace deformd {
namespace {

double elapsed_ms(std::chrono::steady_clock::time_point since) {
  return std::chrono::duration<double, std::milli>(std::chrono::steady_clock::now() - since)
      .count();
}

/// Distance from each point (3*n floats) to its nearest other point at a nonzero distance;
/// `fallback` when there is none. A sweep along x: a point's search stops once the x gap alone
/// exceeds the best distance found.
std::vector<double> nearest_distances(const std::vector<float>& positions, std::size_t n,
                                      double fallback) {
  std::vector<std::uint32_t> order(n);
  std::iota(order.begin(), order.end(), 0u);
  std::sort(order.begin(), order.end(), [&](std::uint32_t a, std::uint32_t b) {
    return positions[3 * a] != positions[3 * b] ? positions[3 * a] < positions[3 * b] : a < b;
  });
  std::vector<double> nearest(n);
  for (std::size_t k = 0; k < n; ++k) {
    const float* p = positions.data() + 3 * std::size_t{order[k]};
    double best = std::numeric_limits<double>::infinity();
    auto visit = [&](std::size_t other) {
      const float* q = positions.data() + 3 * std::size_t{order[other]};
      const double dx = double{q[0]} - p[0];
      if (dx * dx >= best) return false;
      const double dy = double{q[1]} - p[1], dz = double{q[2]} - p[2];
      const double d = dx * dx + dy * dy + dz * dz;
      if (d > 0 && d < best) best = d;
      return true;
    };
    for (std::size_t other = k + 1; other < n && visit(other); ++other) {
    }
    for (std::size_t other = k; other-- > 0 && visit(other);) {
    }
    nearest[order[k]] = std::isfinite(best) ? std::sqrt(best) : fallback;
  }
  return nearest;
}

void append_points(ControlPoints& points, const std::vector<double>& coordinates,
                   ControlPointKind kind) {
  for (double c : coordinates) points.positions.push_back(static_cast<float>(c));
  points.kinds.insert(points.kinds.end(), coordinates.size() / 3, kind);
}

ControlPoints place(const Mesh& mesh, const ControlPointOptions& options, PlacementStats& stats) {
  ControlPoints points;
  const std::size_t vertex_count = mesh.vertex_count();
  const Box3 box = bounding_box(mesh);

  if (options.inner_count > 0) {
    auto start = std::chrono::steady_clock::now();
    const std::vector<double> voronoi =
        voronoi_vertices(mesh.positions.data(), vertex_count,
                         VoronoiOptions{.parallel = options.parallel && options.parallel_delaunay});
    stats.voronoi_ms = elapsed_ms(start);
    stats.voronoi_vertices = voronoi.size() / 3;

    start = std::chrono::steady_clock::now();
    const std::vector<std::uint8_t> inside =
        points_inside_mesh(mesh, voronoi.data(), voronoi.size() / 3, options.inside_test);
    std::vector<double> inner;
    inner.reserve(3 * static_cast<std::size_t>(std::count(inside.begin(), inside.end(), 1)));
    for (std::size_t k = 0; k < inside.size(); ++k) {
      if (inside[k]) inner.insert(inner.end(), &voronoi[3 * k], &voronoi[3 * k + 3]);
    }
    stats.inside_ms = elapsed_ms(start);
    stats.inside_vertices = inner.size() / 3;

    start = std::chrono::steady_clock::now();
    append_points(points,
                  prune_points_octree(std::move(inner), std::min(options.inner_count, vertex_count)),
                  ControlPointKind::inner);
    stats.prune_ms += elapsed_ms(start);
  }

  const auto start = std::chrono::steady_clock::now();
  if (options.outer_count > 0) {
    const double offset = options.outer_offset * box.diagonal();
    std::vector<double> outer;
    outer.reserve(3 * vertex_count);
    for (std::size_t i = 0; i < vertex_count; ++i) {
      const float* v = mesh.positions.data() + 3 * i;
      const float* n = mesh.normals.data() + 3 * i;
      if (n[0] == 0 && n[1] == 0 && n[2] == 0) continue;
      for (int k = 0; k < 3; ++k) outer.push_back(v[k] + offset * n[k]);
    }
    append_points(points, prune_points_octree(std::move(outer), options.outer_count),
                  ControlPointKind::outer);
  }

  // The master point: its radius reaches every vertex, measured as compute_weights measures.
  const Vec3d centre = box.centre();
  const float master[3] = {static_cast<float>(centre[0]), static_cast<float>(centre[1]),
                           static_cast<float>(centre[2])};
  double reach = 0;
  for (std::size_t i = 0; i < vertex_count; ++i) {
    const float* v = mesh.positions.data() + 3 * i;
    const double dx = double{v[0]} - master[0], dy = double{v[1]} - master[1],
                 dz = double{v[2]} - master[2];
    reach = std::max(reach, dx * dx + dy * dy + dz * dz);
  }
  reach = std::sqrt(reach) * (1 + 1e-6);

  const std::size_t local_count = points.kinds.size();
  const std::vector<double> nearest = nearest_distances(points.positions, local_count, reach);
  points.radii.resize(local_count);
  for (std::size_t j = 0; j < local_count; ++j) {
    points.radii[j] = static_cast<float>(options.radius_factor * nearest[j]);
  }
  points.positions.insert(points.positions.end(), master, master + 3);
  points.kinds.push_back(ControlPointKind::master);
  float master_radius = static_cast<float>(reach);
  if (master_radius < reach) {
    master_radius = std::nextafter(master_radius, std::numeric_limits<float>::infinity());
  }
  points.radii.push_back(master_radius);
  stats.prune_ms += elapsed_ms(start);
  return points;
}

}  // namespace

std::size_t ControlPoints::count(ControlPointKind kind) const {
  return static_cast<std::size_t>(std::count(kinds.begin(), kinds.end(), kind));
}

ControlPoints place_control_points(const Mesh& mesh, const ControlPointOptions& options,
                                   PlacementStats* stats) {
  if (!(options.radius_factor > 0 && options.radius_factor <= max_radius_factor)) {
    throw std::invalid_argument("place_control_points: radius_factor must be in (0, 10]");
  }
  if (!(options.outer_offset >= 0)) {
    throw std::invalid_argument("place_control_points: outer_offset must be >= 0");
  }
  if (options.inner_count == 0 && options.outer_count == 0) {
    throw std::invalid_argument("place_control_points: inner_count and outer_count are both 0");
  }
  if (mesh.vertex_count() == 0 || mesh.normals.size() != mesh.positions.size()) {
    throw std::invalid_argument("place_control_points: the mesh needs vertices and normals");
  }
  PlacementStats local_stats;
  tbb::task_arena arena(options.parallel ? tbb::task_arena::automatic : 1);
  ControlPoints points = arena.execute([&] { return place(mesh, options, local_stats); });
  if (stats) *stats = local_stats;
  return points;
}

const char* control_point_kind_name(ControlPointKind kind) {
  switch (kind) {
    case ControlPointKind::inner:
      return "inner";
    case ControlPointKind::outer:
      return "outer";
    case ControlPointKind::master:
      return "master";
  }
  return "unknown";
}

}  // namespace deformd
