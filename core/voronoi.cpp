#include "voronoi.hpp"

// CGAL enables its TBB code paths (Parallel_tag triangulations) only with this macro; its
// CMake target CGAL::TBB_support would define it, core links TBB directly instead.
#ifndef CGAL_LINKED_WITH_TBB
#define CGAL_LINKED_WITH_TBB
#endif

#include <CGAL/Delaunay_triangulation_3.h>
#include <CGAL/Exact_predicates_inexact_constructions_kernel.h>
#include <CGAL/Triangulation_vertex_base_with_info_3.h>
#include <tbb/blocked_range.h>
#include <tbb/parallel_for.h>

#include <algorithm>
#include <array>
#include <cstdint>
#include <numeric>
#include <type_traits>
#include <utility>

namespace deformd {
namespace {

using Kernel = CGAL::Exact_predicates_inexact_constructions_kernel;
using Point = Kernel::Point_3;

template <typename ConcurrencyTag>
using Delaunay = CGAL::Delaunay_triangulation_3<
    Kernel, CGAL::Triangulation_data_structure_3<
                CGAL::Triangulation_vertex_base_with_info_3<std::uint32_t, Kernel>,
                CGAL::Delaunay_triangulation_cell_base_3<Kernel>, ConcurrencyTag>>;

using CellKey = std::array<std::uint32_t, 4>;

/// The distinct input points in lexicographic order. Giving CGAL distinct points with their rank
/// as info makes every vertex's info independent of the insertion order.
std::vector<Point> distinct_points_sorted(const float* points, std::size_t n) {
  std::vector<std::uint32_t> order(n);
  std::iota(order.begin(), order.end(), 0u);
  auto less = [points](std::uint32_t a, std::uint32_t b) {
    const float* p = points + 3 * std::size_t{a};
    const float* q = points + 3 * std::size_t{b};
    if (p[0] != q[0]) return p[0] < q[0];
    if (p[1] != q[1]) return p[1] < q[1];
    return p[2] < q[2];
  };
  std::sort(order.begin(), order.end(), less);
  std::vector<Point> distinct;
  distinct.reserve(n);
  for (std::size_t k = 0; k < n; ++k) {
    if (k > 0 && !less(order[k - 1], order[k])) continue;
    const float* p = points + 3 * std::size_t{order[k]};
    distinct.emplace_back(p[0], p[1], p[2]);
  }
  return distinct;
}

/// Sorted vertex ranks of every finite cell, ordered by (smallest rank, then the rest). CGAL's
/// symbolic perturbation makes the triangulation unique, so this set does not depend on the
/// insertion order or on the threads.
template <typename Dt>
std::vector<CellKey> unsorted_cell_keys(Dt& dt,
                                        std::vector<std::pair<Point, std::uint32_t>>& input) {
  dt.insert(input.begin(), input.end());
  input = {};
  if (dt.dimension() < 3) return {};
  std::vector<CellKey> keys;
  keys.reserve(dt.number_of_finite_cells());
  for (auto cell = dt.finite_cells_begin(); cell != dt.finite_cells_end(); ++cell) {
    CellKey key{cell->vertex(0)->info(), cell->vertex(1)->info(), cell->vertex(2)->info(),
                cell->vertex(3)->info()};
    std::sort(key.begin(), key.end());
    keys.push_back(key);
  }
  return keys;
}

/// Sorted vertex ranks of every finite cell, ordered by (smallest rank, then the rest). CGAL's
/// symbolic perturbation makes the triangulation unique, so this set does not depend on the
/// insertion order or on the threads.
template <typename ConcurrencyTag>
std::vector<CellKey> finite_cell_keys(const std::vector<Point>& distinct) {
  using Dt = Delaunay<ConcurrencyTag>;
  std::vector<std::pair<Point, std::uint32_t>> input(distinct.size());
  for (std::size_t k = 0; k < distinct.size(); ++k) {
    input[k] = {distinct[k], static_cast<std::uint32_t>(k)};
  }
  std::vector<CellKey> keys;
  if constexpr (std::is_same_v<ConcurrencyTag, CGAL::Parallel_tag>) {
    typename Dt::Lock_data_structure locks(CGAL::bbox_3(distinct.begin(), distinct.end()), 50);
    Dt dt(Kernel(), &locks);
    keys = unsorted_cell_keys(dt, input);
  } else {
    Dt dt;
    keys = unsorted_cell_keys(dt, input);
  }
  // Counting sort by the smallest rank, then the few cells of each rank by the other three.
  std::vector<std::uint32_t> start(distinct.size() + 1, 0);
  for (const CellKey& key : keys) ++start[key[0] + 1];
  std::partial_sum(start.begin(), start.end(), start.begin());
  std::vector<CellKey> sorted(keys.size());
  std::vector<std::uint32_t> fill(start.begin(), start.end() - 1);
  for (const CellKey& key : keys) sorted[fill[key[0]]++] = key;
  for (std::size_t r = 0; r < distinct.size(); ++r) {
    std::sort(sorted.begin() + start[r], sorted.begin() + start[r + 1]);
  }
  return sorted;
}

}  // namespace

std::vector<double> voronoi_vertices(const float* points, std::size_t n,
                                     const VoronoiOptions& options) {
  const std::vector<Point> distinct = distinct_points_sorted(points, n);
  if (distinct.size() < 4) return {};
  const std::vector<CellKey> keys = options.parallel
                                        ? finite_cell_keys<CGAL::Parallel_tag>(distinct)
                                        : finite_cell_keys<CGAL::Sequential_tag>(distinct);
  std::vector<double> centres(3 * keys.size());
  auto compute = [&](const tbb::blocked_range<std::size_t>& range) {
    for (std::size_t c = range.begin(); c != range.end(); ++c) {
      const CellKey& key = keys[c];
      const Point centre = CGAL::circumcenter(distinct[key[0]], distinct[key[1]], distinct[key[2]],
                                              distinct[key[3]]);
      centres[3 * c] = centre.x();
      centres[3 * c + 1] = centre.y();
      centres[3 * c + 2] = centre.z();
    }
  };
  const tbb::blocked_range<std::size_t> all(0, keys.size(), 4096);
  if (options.parallel) {
    tbb::parallel_for(all, compute);
  } else {
    compute(all);
  }
  return centres;
}

}  // namespace deformd
