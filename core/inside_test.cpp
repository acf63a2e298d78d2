#include "inside_test.hpp"
#include "csr.hpp"

#include <CGAL/Exact_predicates_inexact_constructions_kernel.h>
#include <tbb/blocked_range.h>
#include <tbb/parallel_for.h>

#include <algorithm>
#include <atomic>
#include <cmath>
#include <flann/flann.hpp>
#include <limits>
#include <memory>
#include <numeric>
#include <stdexcept>

namespace deformd {
namespace {

using Kernel = CGAL::Exact_predicates_inexact_constructions_kernel;

/// Sign of orient2d(a, b, p) in the (y, z) plane with p moved to p + (eps, eps^2): exact, and
/// never zero unless a == b. Antisymmetric in (a, b), so the two triangles of a shared edge
/// disagree on which side p lies: a ray through an edge or vertex crosses exactly one of them.
int perturbed_orientation(const Kernel::Point_2& a, const Kernel::Point_2& b,
                          const Kernel::Point_2& p) {
  const int sign = static_cast<int>(CGAL::orientation(a, b, p));
  if (sign != 0) return sign;
  if (a.y() != b.y()) return a.y() > b.y() ? 1 : -1;
  return b.x() > a.x() ? 1 : (b.x() < a.x() ? -1 : 0);
}

/// Calls body(begin, end) over [0, count) in chunks of `chunk` items on all cores, reporting
/// the items done to `progress` after each chunk. A task's range may hold many chunks (TBB
/// splits ranges only as far as it needs to).
template <typename Body>
void for_each_chunk(std::size_t count, std::size_t chunk, const detail::Progress& progress,
                    Body&& body) {
  std::atomic<std::size_t> done{0};
  tbb::parallel_for(tbb::blocked_range<std::size_t>(0, count, chunk),
                    [&](const tbb::blocked_range<std::size_t>& range) {
                      for (std::size_t begin = range.begin(); begin < range.end(); begin += chunk) {
                        const std::size_t end = std::min(range.end(), begin + chunk);
                        body(begin, end);
                        progress.report(done.fetch_add(end - begin) + (end - begin), count);
                      }
                    });
}

/// Triangles a task streams between two progress reports (~1-5 ms).
constexpr std::size_t triangle_chunk = 16384;

/// Ray parity along +x, the triangles streamed past the points: the points that can lie
/// inside (within the mesh's box in y and z, x at most its largest x) are bucketed in a
/// uniform grid over their (y, z), about one point a cell; each triangle then visits the cells
/// its (y, z) bounds cover and flips the parity of every point there whose ray +x crosses it.
/// The work is one pass over the triangles plus the (triangle, nearby point) pairs, with no
/// structure built over the triangles, so a finer mesh of the same surface costs about its
/// extra triangles, not more per point (docs/BENCHMARKS.md, Precompute).
class RayParity {
 public:
  RayParity(const Mesh& mesh, const double* points, std::size_t count) : mesh_(mesh) {
    const Box3 box = bounding_box(mesh);
    x_max_ = box.max[0];
    y0_ = box.min[1];
    z0_ = box.min[2];
    y1_ = box.max[1];
    z1_ = box.max[2];
    std::vector<std::uint32_t> candidates;
    for (std::size_t k = 0; k < count; ++k) {
      if (may_be_inside(points + 3 * k)) candidates.push_back(static_cast<std::uint32_t>(k));
    }
    const double height = std::max(y1_ - y0_, 1e-30);
    const double depth = std::max(z1_ - z0_, 1e-30);
    // About one point a cell, and no fewer cells than half the triangles, so that a fine mesh's
    // small triangles each meet few points (the cost stays the pass over the triangles).
    const double cells = std::max({1.0, static_cast<double>(candidates.size()),
                                   0.5 * static_cast<double>(mesh.face_count())});
    const double cell = std::sqrt(height * depth / cells);
    // Clamped as doubles: height / cell can be far beyond a long for a flat box.
    ny_ = static_cast<long>(std::clamp(std::floor(height / cell) + 1, 1.0, 4096.0));
    nz_ = static_cast<long>(std::clamp(std::floor(depth / cell) + 1, 1.0, 4096.0));
    inv_y_ = static_cast<double>(ny_) / height;
    inv_z_ = static_cast<double>(nz_) / depth;
    // The points in cell order: those of a cell, and of the cells next to it, side by side.
    offsets_ = count_rows(static_cast<std::size_t>(ny_ * nz_), [&](auto&& add) {
      for (const std::uint32_t k : candidates) add(cell_of(points + 3 * std::size_t{k}));
    });
    slots_.resize(candidates.size());
    fill_rows(offsets_, [&](auto&& slot_of) {
      for (const std::uint32_t k : candidates) {
        const double* q = points + 3 * std::size_t{k};
        slots_[slot_of(cell_of(q))] = Slot{{q[0], q[1], q[2]}, k};
      }
    });
  }

  /// result[k] = 1 for the points inside, 0 for the others (result: count entries, zeroed).
  void classify(std::uint8_t* result, const detail::Progress& progress) const {
    std::vector<std::uint8_t> parity(slots_.size(), 0);
    for_each_chunk(mesh_.face_count(), triangle_chunk, progress,
                   [&](std::size_t begin, std::size_t end) {
                     for (std::size_t f = begin; f != end; ++f) flip_crossed(f, parity);
                   });
    for (std::size_t s = 0; s < slots_.size(); ++s) result[slots_[s].point] = parity[s];
  }

 private:
  struct Slot {
    double q[3];
    std::uint32_t point;  ///< its index in the caller's points
  };

  /// Whether a ray +x from q can meet the mesh at all (inside its box in y and z, not past its
  /// largest x); a point that fails is outside.
  bool may_be_inside(const double* q) const {
    return q[0] <= x_max_ && q[1] >= y0_ && q[1] <= y1_ && q[2] >= z0_ && q[2] <= z1_;
  }

  /// Flips the parity of every bucketed point whose ray crosses triangle f.
  void flip_crossed(std::size_t f, std::vector<std::uint8_t>& parity) const {
    const std::uint32_t* t = mesh_.triangles.data() + 3 * f;
    const float* a = mesh_.positions.data() + 3 * std::size_t{t[0]};
    const float* b = mesh_.positions.data() + 3 * std::size_t{t[1]};
    const float* c = mesh_.positions.data() + 3 * std::size_t{t[2]};
    const float y_min = std::min({a[1], b[1], c[1]}), y_max = std::max({a[1], b[1], c[1]});
    const float z_min = std::min({a[2], b[2], c[2]}), z_max = std::max({a[2], b[2], c[2]});
    const float x_max = std::max({a[0], b[0], c[0]});
    const long y_lo = cell_y(y_min), y_hi = cell_y(y_max);
    const long z_lo = cell_z(z_min), z_hi = cell_z(z_max);
    int side = 2;  // the triangle's (y, z) orientation, found at its first nearby point
    for (long y = y_lo; y <= y_hi; ++y) {
      const std::size_t row = static_cast<std::size_t>(y * nz_);
      for (std::uint32_t s = offsets_[row + z_lo]; s < offsets_[row + z_hi + 1]; ++s) {
        const double* q = slots_[s].q;
        if (q[1] < y_min || q[1] > y_max || q[2] < z_min || q[2] > z_max || q[0] > x_max) {
          continue;
        }
        if (side == 2) side = static_cast<int>(CGAL::orientation(yz(t[0]), yz(t[1]), yz(t[2])));
        // A triangle parallel to the ray (zero projected area) never holds the perturbed ray.
        if (side == 0) return;
        if (crosses(t, side, q)) std::atomic_ref<std::uint8_t>(parity[s]).fetch_xor(1);
      }
    }
  }

  // Monotone in the coordinate, so a triangle's cell range always holds the cell of any point
  // inside its (y, z) bounds, whatever the rounding.
  static long clamped_cell(double scaled, long count) {
    return static_cast<long>(std::clamp(std::floor(scaled), 0.0, static_cast<double>(count - 1)));
  }
  long cell_y(double y) const { return clamped_cell((y - y0_) * inv_y_, ny_); }
  long cell_z(double z) const { return clamped_cell((z - z0_) * inv_z_, nz_); }
  std::size_t cell_of(const double* q) const {
    return static_cast<std::size_t>(cell_y(q[1]) * nz_ + cell_z(q[2]));
  }
  Kernel::Point_2 yz(std::uint32_t v) const {
    return {mesh_.positions[3 * std::size_t{v} + 1], mesh_.positions[3 * std::size_t{v} + 2]};
  }
  Kernel::Point_3 xyz(std::uint32_t v) const {
    const float* p = mesh_.positions.data() + 3 * std::size_t{v};
    return {p[0], p[1], p[2]};
  }

  /// Whether the ray q + t (1, 0, 0), t >= 0, with q's (y, z) perturbed, crosses the triangle
  /// t (corner ids) whose (y, z) orientation is `side` (not 0).
  bool crosses(const std::uint32_t* t, int side, const double* q) const {
    const Kernel::Point_2 a = yz(t[0]), b = yz(t[1]), c = yz(t[2]);
    const Kernel::Point_2 p(q[1], q[2]);
    if (perturbed_orientation(a, b, p) != side || perturbed_orientation(b, c, p) != side ||
        perturbed_orientation(c, a, p) != side) {
      return false;
    }
    // orient3d(a, b, c, q + t x) = orient3d(a, b, c, q) + t * orient2d_yz(a, b, c): the plane is
    // met at t >= 0 when the two signs differ (q on the triangle counts as inside).
    const int height =
        static_cast<int>(CGAL::orientation(xyz(t[0]), xyz(t[1]), xyz(t[2]), {q[0], q[1], q[2]}));
    return height * side <= 0;
  }

  const Mesh& mesh_;
  double x_max_ = 0, y0_ = 0, z0_ = 0, y1_ = 0, z1_ = 0, inv_y_ = 1, inv_z_ = 1;
  long ny_ = 1, nz_ = 1;
  std::vector<std::uint32_t> offsets_;
  std::vector<Slot> slots_;
};

/// The paper's three conditions (2.2.1) around the nearest vertex r of q.
class PaperHeuristic {
 public:
  explicit PaperHeuristic(const Mesh& mesh)
      : mesh_(mesh),
        box_(bounding_box(mesh)),
        data_(const_cast<float*>(mesh.positions.data()), mesh.vertex_count(), 3),
        index_(data_, flann::KDTreeSingleIndexParams(12)) {
    index_.buildIndex();
    build_rows(
        mesh.vertex_count(),
        [&](auto&& emit) {
          for (std::size_t k = 0; k < mesh.triangles.size(); ++k) {
            emit(mesh.triangles[k], static_cast<std::uint32_t>(k / 3));
          }
        },
        face_offsets_, faces_);
  }

  bool inside(const double* q) const {
    for (int k = 0; k < 3; ++k) {
      if (q[k] < box_.min[k] || q[k] > box_.max[k]) return false;  // (b)
    }
    float query[3] = {static_cast<float>(q[0]), static_cast<float>(q[1]), static_cast<float>(q[2])};
    flann::KNNSimpleResultSet<float> result(1);
    index_.findNeighbors(result, query, flann::SearchParams(flann::FLANN_CHECKS_UNLIMITED));
    std::size_t nearest = 0;
    float distance = 0;
    result.copy(&nearest, &distance, 1);
    const float* r = mesh_.positions.data() + 3 * nearest;
    const double d[3] = {q[0] - r[0], q[1] - r[1], q[2] - r[2]};
    const float* n = mesh_.normals.data() + 3 * nearest;
    if (n[0] * d[0] + n[1] * d[1] + n[2] * d[2] > 0) return false;  // (a)
    for (std::uint32_t k = face_offsets_[nearest]; k < face_offsets_[nearest + 1]; ++k) {
      const std::uint32_t* t = mesh_.triangles.data() + 3 * std::size_t{faces_[k]};
      const float* a = mesh_.positions.data() + 3 * std::size_t{t[0]};
      const float* b = mesh_.positions.data() + 3 * std::size_t{t[1]};
      const float* c = mesh_.positions.data() + 3 * std::size_t{t[2]};
      const double e1[3] = {double{b[0]} - a[0], double{b[1]} - a[1], double{b[2]} - a[2]};
      const double e2[3] = {double{c[0]} - a[0], double{c[1]} - a[1], double{c[2]} - a[2]};
      const double face_normal[3] = {e1[1] * e2[2] - e1[2] * e2[1], e1[2] * e2[0] - e1[0] * e2[2],
                                     e1[0] * e2[1] - e1[1] * e2[0]};
      if (face_normal[0] * d[0] + face_normal[1] * d[1] + face_normal[2] * d[2] > 0) {
        return false;  // (c)
      }
    }
    return true;
  }

 private:
  const Mesh& mesh_;
  Box3 box_;
  flann::Matrix<float> data_;
  flann::KDTreeSingleIndex<flann::L2_Simple<float>> index_;
  std::vector<std::uint32_t> face_offsets_;
  std::vector<std::uint32_t> faces_;
};

/// Points a task classifies between two progress reports (~1-10 ms).
constexpr std::size_t classify_chunk = 8192;

template <typename Classifier>
std::vector<std::uint8_t> classify(const Classifier& classifier, const double* points,
                                   std::size_t count, const detail::Progress& progress) {
  std::vector<std::uint8_t> result(count, 0);
  for_each_chunk(count, classify_chunk, progress, [&](std::size_t begin, std::size_t end) {
    for (std::size_t k = begin; k != end; ++k) {
      result[k] = classifier.inside(points + 3 * k) ? 1 : 0;
    }
  });
  return result;
}

/// The share of the stage that building a classifier takes, before the points.
constexpr double build_share = 0.05;

}  // namespace

std::vector<std::uint8_t> points_inside_mesh(const Mesh& mesh, const double* points,
                                             std::size_t count, InsideTest test,
                                             const detail::Progress& progress) {
  if (mesh.vertex_count() == 0 || mesh.face_count() == 0)
    return std::vector<std::uint8_t>(count, 0);
  const detail::Progress building = progress.part(0, build_share);
  const detail::Progress classifying = progress.part(build_share, 1);
  if (test == InsideTest::paper) {
    if (mesh.normals.size() != mesh.positions.size()) {
      throw std::invalid_argument(
          "points_inside_mesh: the paper heuristic needs one normal per vertex "
          "(compute_vertex_normals)");
    }
    const PaperHeuristic heuristic(mesh);
    building.report(1.0);
    return classify(heuristic, points, count, classifying);
  }
  if (count > std::numeric_limits<std::uint32_t>::max()) {
    throw std::length_error("points_inside_mesh: 2^32 points or more");
  }
  std::vector<std::uint8_t> result(count, 0);
  if (count == 0) return result;
  const RayParity parity(mesh, points, count);
  building.report(1.0);
  parity.classify(result.data(), classifying);
  return result;
}

}  // namespace deformd
