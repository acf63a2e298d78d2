#pragma once
// Automatic control points (paper 2.2): inner Voronoi points, outer offset points, a master.

#include <cstddef>
#include <cstdint>
#include <vector>

#include "inside_test.hpp"
#include "mesh.hpp"
#include "progress.hpp"

namespace deformd {

enum class ControlPointKind : std::uint8_t { inner, outer, master };

/// "inner", "outer" or "master" (the names used on the wire and by `deformd info`).
const char* control_point_kind_name(ControlPointKind kind);

/// Settings for place_control_points(); the defaults are the paper's where it gives one.
/// The counts (the paper leaves them to the user) are chosen so that a vertex lies in about 6-7
/// local regions and no vertex is held by the master alone (the figures per mesh are
/// bench_precompute's local/v, docs/BENCHMARKS.md). More outer points than inner ones lower
/// that overlap: their radii shrink while their offset from the surface stays.
/// The largest radius_factor accepted: 10 x the distance to the nearest other point already
/// makes most regions hold most of a mesh (the weights grow with its cube).
inline constexpr double max_radius_factor = 10;

struct ControlPointOptions {
  /// Inner points wanted (fewer if fewer Voronoi points lie inside; more than the mesh's vertex
  /// count counts as the vertex count).
  std::size_t inner_count = 64;
  std::size_t outer_count = 64;  ///< outer points wanted (at most one per vertex)
  /// Offset of an outer point along its vertex normal, as a fraction of the bounding-box
  /// diagonal (paper: 10%).
  double outer_offset = 0.1;
  /// Influence radius = radius_factor x distance to the nearest other control point (paper: 1.5);
  /// in (0, max_radius_factor].
  double radius_factor = 1.5;
  InsideTest inside_test = InsideTest::robust;
  /// Use all cores (TBB) for the inside test: as many threads as the calling tbb::task_arena
  /// has (outside any arena: all cores); false runs every stage on the calling thread.
  /// The result is the same either way.
  bool parallel = true;
  /// Also build the Delaunay triangulation in parallel (see VoronoiOptions::parallel; only
  /// with `parallel`). The result is the same either way.
  bool parallel_delaunay = false;
};

/// The control points of a mesh. Ids are indices: inner points first, then outer, then the
/// master point last. positions: 3*N floats; radii: N (influence radius, mesh units).
struct ControlPoints {
  std::vector<float> positions;
  std::vector<float> radii;
  std::vector<ControlPointKind> kinds;

  std::size_t size() const { return radii.size(); }
  std::size_t count(ControlPointKind kind) const;
};

/// How long each stage took (ms), and how many points it saw. prune_ms also covers making the
/// outer points, the radii and the master point.
struct PlacementStats {
  double voronoi_ms = 0, inside_ms = 0, prune_ms = 0;
  std::size_t voronoi_vertices = 0;  ///< before the inside test
  std::size_t inside_vertices = 0;   ///< after it, before pruning
};

/// Places control points for `mesh` (paper 2.2.1 steps 1-8, plus the master point of 2.2.2).
/// - inner: the Voronoi vertices of the mesh vertices that lie inside (options.inside_test),
///   pruned to inner_count by prune_points_octree (inner_count 0 skips the Voronoi stage);
/// - outer: v_i + outer_offset * bbox diagonal * n_i for every vertex with a nonzero normal,
///   pruned to outer_count;
/// - radius of a local point: radius_factor x the distance to the nearest other local point at a
///   nonzero distance (the master radius if there is none);
/// - master: the bounding-box centre; radius = (1 + 1e-6) x the largest vertex distance, rounded
///   up to float, so |v_i - p_master| <= radius in double for every vertex.
/// Pre-condition: mesh has vertices and normals. Throws std::invalid_argument for bad options
/// (radius_factor outside (0, max_radius_factor], outer_offset < 0, both counts 0). The same mesh
/// and options give the same control points, bit for bit, whatever the thread count.
/// Runs in a tbb::task_arena of its own, of the calling arena's concurrency (1 without
/// options.parallel).
/// `progress` (internal, for precompute_model): the stages voronoi and inside (when inner points
/// are wanted) and prune are begun, reported on and ended on it, and it may throw
/// PrecomputeCancelled; it changes nothing computed.
ControlPoints place_control_points(const Mesh& mesh, const ControlPointOptions& options = {},
                                   PlacementStats* stats = nullptr,
                                   detail::ProgressReporter* progress = nullptr);

}  // namespace deformd
