#include "inside_test.hpp"
#include "csr.hpp"

#include <CGAL/Exact_predicates_inexact_constructions_kernel.h>
#include <tbb/blocked_range.h>
#include <tbb/parallel_for.h>

#include <algorithm>
#include <atomic>
#include <cmath>
#include <flann/flann.hpp>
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

/// Triangles between two progress reports while the grid is built (~1-5 ms).
constexpr std::size_t build_chunk = 16384;

/// One triangle as seen by the rays: its (y, z) bounds and largest x, for quick rejects.
struct GridEntry {
  float y_min, y_max, z_min, z_max, x_max;
  std::uint32_t triangle;
};

/// Ray parity along +x. The triangles are bucketed in a uniform grid over their (y, z)
/// projection; a ray from q meets only the triangles of q's grid cell.
class RayParity {
 public:
  RayParity(const Mesh& mesh, const detail::Progress& progress) : mesh_(mesh) {
    const Box3 box = bounding_box(mesh);
    y0_ = box.min[1];
    z0_ = box.min[2];
    x_max_ = box.max[0];
    const double height = std::max(box.max[1] - box.min[1], 1e-30);
    const double depth = std::max(box.max[2] - box.min[2], 1e-30);
    // About one cell per triangle in the projection: a few triangles per cell on each layer.
    const double cells = std::max<double>(1.0, static_cast<double>(mesh.face_count()));
    const double cell = std::sqrt(height * depth / cells);
    ny_ = std::clamp<long>(static_cast<long>(height / cell) + 1, 1, 4096);
    nz_ = std::clamp<long>(static_cast<long>(depth / cell) + 1, 1, 4096);
    inv_y_ = static_cast<double>(ny_) / height;
    inv_z_ = static_cast<double>(nz_) / depth;

    const std::vector<std::uint32_t>& tris = mesh.triangles;
    const float* pos = mesh.positions.data();
    auto for_each_cell = [&](std::size_t f, auto&& visit) {
      const float* a = pos + 3 * std::size_t{tris[3 * f]};
      const float* b = pos + 3 * std::size_t{tris[3 * f + 1]};
      const float* c = pos + 3 * std::size_t{tris[3 * f + 2]};
      const long y_lo = cell_y(std::min({a[1], b[1], c[1]}));
      const long y_hi = cell_y(std::max({a[1], b[1], c[1]}));
      const long z_lo = cell_z(std::min({a[2], b[2], c[2]}));
      const long z_hi = cell_z(std::max({a[2], b[2], c[2]}));
      for (long y = y_lo; y <= y_hi; ++y) {
        for (long z = z_lo; z <= z_hi; ++z) visit(static_cast<std::size_t>(y * nz_ + z));
      }
    };
    std::vector<std::uint8_t> flat(mesh.face_count(), 0);
    const double faces = static_cast<double>(mesh.face_count());
    offsets_ = count_rows(static_cast<std::size_t>(ny_ * nz_), [&](auto&& add) {
      for (std::size_t f = 0; f < mesh.face_count(); ++f) {
        // A triangle parallel to the ray (zero projected area) never holds the perturbed ray.
        flat[f] = CGAL::orientation(yz(tris[3 * f]), yz(tris[3 * f + 1]), yz(tris[3 * f + 2])) ==
                  CGAL::COLLINEAR;
        if (!flat[f]) for_each_cell(f, add);
        if (f % build_chunk == 0) progress.report(0.5 * static_cast<double>(f) / faces);
      }
    });
    // Every entry is written below: no zeroing pass (~0.2 s for 8M entries), and the pages are
    // touched while the loop reports.
    entries_ = std::make_unique_for_overwrite<GridEntry[]>(offsets_.back());
    fill_rows(offsets_, [&](auto&& slot_of) {
      for (std::size_t f = 0; f < mesh.face_count(); ++f) {
        if (flat[f]) continue;
        const float* a = pos + 3 * std::size_t{tris[3 * f]};
        const float* b = pos + 3 * std::size_t{tris[3 * f + 1]};
        const float* c = pos + 3 * std::size_t{tris[3 * f + 2]};
        const GridEntry entry{std::min({a[1], b[1], c[1]}), std::max({a[1], b[1], c[1]}),
                              std::min({a[2], b[2], c[2]}), std::max({a[2], b[2], c[2]}),
                              std::max({a[0], b[0], c[0]}), static_cast<std::uint32_t>(f)};
        for_each_cell(f, [&](std::size_t cell_index) { entries_[slot_of(cell_index)] = entry; });
        if (f % build_chunk == 0) progress.report(0.5 + 0.5 * static_cast<double>(f) / faces);
      }
    });
  }

  bool inside(const double* q) const {
    if (!(q[0] <= x_max_)) return false;
    const double qy = q[1], qz = q[2];
    if (!(qy >= y0_ && qz >= z0_)) return false;
    const long y = cell_y(qy), z = cell_z(qz);
    const std::size_t cell = static_cast<std::size_t>(y * nz_ + z);
    const Kernel::Point_2 p(qy, qz);
    bool parity = false;
    for (std::uint32_t k = offsets_[cell]; k < offsets_[cell + 1]; ++k) {
      const GridEntry& e = entries_[k];
      if (qy < e.y_min || qy > e.y_max || qz < e.z_min || qz > e.z_max || q[0] > e.x_max) continue;
      if (crosses(e.triangle, q, p)) parity = !parity;
    }
    return parity;
  }

 private:
  // Monotone in the coordinate, so a triangle's cell range always holds the cell of any point
  // inside its (y, z) bounds, whatever the rounding.
  static long clamped_cell(double scaled, long count) {
    return static_cast<long>(std::clamp(std::floor(scaled), 0.0, static_cast<double>(count - 1)));
  }
  long cell_y(double y) const { return clamped_cell((y - y0_) * inv_y_, ny_); }
  long cell_z(double z) const { return clamped_cell((z - z0_) * inv_z_, nz_); }
  Kernel::Point_2 yz(std::uint32_t v) const {
    return {mesh_.positions[3 * std::size_t{v} + 1], mesh_.positions[3 * std::size_t{v} + 2]};
  }
  Kernel::Point_3 xyz(std::uint32_t v) const {
    const float* p = mesh_.positions.data() + 3 * std::size_t{v};
    return {p[0], p[1], p[2]};
  }

  /// Whether the ray q + t (1, 0, 0), t >= 0, with q's (y, z) perturbed, crosses triangle f.
  bool crosses(std::uint32_t f, const double* q, const Kernel::Point_2& p) const {
    const std::uint32_t* t = mesh_.triangles.data() + 3 * std::size_t{f};
    const Kernel::Point_2 a = yz(t[0]), b = yz(t[1]), c = yz(t[2]);
    const int side = static_cast<int>(CGAL::orientation(a, b, c));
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
  double y0_ = 0, z0_ = 0, x_max_ = 0, inv_y_ = 1, inv_z_ = 1;
  long ny_ = 1, nz_ = 1;
  std::vector<std::uint32_t> offsets_;
  std::unique_ptr<GridEntry[]> entries_;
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
  std::atomic<std::size_t> done{0};
  // A task's range may hold many chunks (TBB splits ranges only as far as it needs to).
  tbb::parallel_for(tbb::blocked_range<std::size_t>(0, count, classify_chunk),
                    [&](const tbb::blocked_range<std::size_t>& range) {
                      for (std::size_t begin = range.begin(); begin < range.end();
                           begin += classify_chunk) {
                        const std::size_t end = std::min(range.end(), begin + classify_chunk);
                        for (std::size_t k = begin; k != end; ++k) {
                          result[k] = classifier.inside(points + 3 * k) ? 1 : 0;
                        }
                        progress.report(done.fetch_add(end - begin) + (end - begin), count);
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
  const RayParity parity(mesh, building);
  building.report(1.0);
  return classify(parity, points, count, classifying);
}

}  // namespace deformd
