#include "control_points.hpp"

#include <tbb/task_arena.h>

#include <algorithm>
#include <chrono>
#include <cmath>
#include <limits>
#include <numeric>
#include <stdexcept>

#include "model.hpp"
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

ControlPoints place(const Mesh& mesh, const ControlPointOptions& options, PlacementStats& stats,
                    detail::ProgressReporter& reporter) {
  ControlPoints points;
  const std::size_t vertex_count = mesh.vertex_count();
  const Box3 box = bounding_box(mesh);
  const detail::Progress progress(&reporter);

  std::vector<double> inner;
  if (options.inner_count > 0) {
    reporter.begin_stage(PrecomputeStage::voronoi);
    auto start = std::chrono::steady_clock::now();
    const std::vector<double> voronoi = voronoi_vertices(
        mesh.positions.data(), vertex_count,
        VoronoiOptions{.parallel = options.parallel && options.parallel_delaunay}, progress);
    stats.voronoi_ms = elapsed_ms(start);
    stats.voronoi_vertices = voronoi.size() / 3;
    reporter.end_stage();

    reporter.begin_stage(PrecomputeStage::inside);
    start = std::chrono::steady_clock::now();
    const std::vector<std::uint8_t> inside = points_inside_mesh(
        mesh, voronoi.data(), voronoi.size() / 3, options.inside_test, progress.part(0, 0.97));
    inner.reserve(3 * static_cast<std::size_t>(std::count(inside.begin(), inside.end(), 1)));
    const detail::Progress keeping = progress.part(0.97, 1);
    for (std::size_t k = 0; k < inside.size(); ++k) {
      if (inside[k]) inner.insert(inner.end(), &voronoi[3 * k], &voronoi[3 * k + 3]);
      if (k % 65536 == 0) keeping.report(k, inside.size());
    }
    stats.inside_ms = elapsed_ms(start);
    stats.inside_vertices = inner.size() / 3;
    reporter.end_stage();
  }

  reporter.begin_stage(PrecomputeStage::prune);
  // The two prunings share the stage's fraction by their points (at most one outer point a
  // vertex); the rest takes little time.
  const std::size_t inner_points = inner.size() / 3;
  const std::size_t outer_points = options.outer_count > 0 ? vertex_count : 0;
  const double inner_share =
      static_cast<double>(inner_points) /
      static_cast<double>(std::max<std::size_t>(1, inner_points + outer_points));
  if (options.inner_count > 0) {
    const auto start = std::chrono::steady_clock::now();
    append_points(points,
                  prune_points_octree(std::move(inner), std::min(options.inner_count, vertex_count),
                                      {}, progress.part(0, inner_share)),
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
    append_points(points,
                  prune_points_octree(std::move(outer), options.outer_count, {},
                                      progress.part(inner_share, 1)),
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
  reporter.end_stage();
  return points;
}

}  // namespace

std::size_t ControlPoints::count(ControlPointKind kind) const {
  return static_cast<std::size_t>(std::count(kinds.begin(), kinds.end(), kind));
}

ControlPoints place_control_points(const Mesh& mesh, const ControlPointOptions& options,
                                   PlacementStats* stats, detail::ProgressReporter* progress) {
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
  const PrecomputeControl no_control;
  detail::ProgressReporter no_reporter(no_control);
  // An arena of its own isolates the stages' tasks from the caller's; it is never larger than
  // the caller's arena (outside any arena: the default one, all cores).
  tbb::task_arena arena(options.parallel ? tbb::this_task_arena::max_concurrency() : 1);
  ControlPoints points = arena.execute(
      [&] { return place(mesh, options, local_stats, progress ? *progress : no_reporter); });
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
