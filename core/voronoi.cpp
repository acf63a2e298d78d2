#include "voronoi.hpp"
#include "csr.hpp"

// CGAL enables its TBB code paths (Parallel_tag triangulations) only with this macro; its
// CMake target CGAL::TBB_support would define it, core links TBB directly instead.
#ifndef CGAL_LINKED_WITH_TBB
#define CGAL_LINKED_WITH_TBB
#endif

#include <CGAL/Delaunay_triangulation_3.h>
#include <CGAL/Exact_predicates_inexact_constructions_kernel.h>
#include <CGAL/Spatial_sort_traits_adapter_3.h>
#include <CGAL/Triangulation_vertex_base_with_info_3.h>
#include <CGAL/spatial_sort.h>
#include <tbb/blocked_range.h>
#include <tbb/enumerable_thread_specific.h>
#include <tbb/parallel_for.h>
#include <tbb/task_arena.h>

#include <algorithm>
#include <array>
#include <atomic>
#include <cmath>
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

/// Points between two progress reports while inserting (~3-30 ms of work), and failed attempts
/// to lock a point's zone between two while inserting in parallel.
constexpr std::size_t insert_chunk = 256;
constexpr std::size_t retry_chunk = 64;

/// The spatial sort's share of building the triangulation (~3%; more on a cubic lattice).
constexpr double sort_share = 0.04;

/// Comparisons between two progress reports while sorting (~0.1-1 ms).
constexpr std::size_t sort_chunk = 8192;

/// Cells or points between two progress reports in the simple loops (~1-10 ms).
constexpr std::size_t report_chunk = 65536;

/// The distinct input points in lexicographic order. Giving CGAL distinct points with their rank
/// as info makes every vertex's info independent of the insertion order.
std::vector<Point> distinct_points_sorted(const float* points, std::size_t n,
                                          const detail::Progress& progress) {
  std::vector<std::uint32_t> order(n);
  std::iota(order.begin(), order.end(), 0u);
  auto less = [points](std::uint32_t a, std::uint32_t b) {
    const float* p = points + 3 * std::size_t{a};
    const float* q = points + 3 * std::size_t{b};
    if (p[0] != q[0]) return p[0] < q[0];
    if (p[1] != q[1]) return p[1] < q[1];
    return p[2] < q[2];
  };
  if (progress.active()) {
    // The same comparisons, counted (std::sort makes ~1.5 n log2 n of them).
    const double expected = 1.5 * static_cast<double>(n) * std::log2(std::max<double>(2, n));
    std::size_t comparisons = 0;
    std::sort(order.begin(), order.end(), [&](std::uint32_t a, std::uint32_t b) {
      if (++comparisons % sort_chunk == 0) {
        progress.report(std::min(1.0, static_cast<double>(comparisons) / expected));
      }
      return less(a, b);
    });
  } else {
    std::sort(order.begin(), order.end(), less);
  }
  std::vector<Point> distinct;
  distinct.reserve(n);
  for (std::size_t k = 0; k < n; ++k) {
    if (k > 0 && !less(order[k - 1], order[k])) continue;
    const float* p = points + 3 * std::size_t{order[k]};
    distinct.emplace_back(p[0], p[1], p[2]);
  }
  return distinct;
}

/// About how many comparisons CGAL's spatial sort of n points makes (Hilbert median sort:
/// nth_element at every level, ~2 n log2 n, a little more for the multiscale passes).
double sort_comparisons(std::size_t n) {
  return 2.2 * static_cast<double>(n) * std::log2(static_cast<double>(std::max<std::size_t>(n, 2)));
}

/// Where the comparisons of a spatial sort are counted, from every thread.
struct SortProgress {
  detail::Progress progress;
  double expected = 1;
  std::atomic<std::size_t> done{0};
};

using SortTraitsBase =
    CGAL::Spatial_sort_traits_adapter_3<Kernel, CGAL::Pointer_property_map<Point>::const_type>;

/// CGAL's traits for sorting indices of points (what Delaunay_triangulation_3::insert uses),
/// counting the comparisons so that the sort (~0.2 s for 470k points) reports too. The
/// comparisons and so the order are CGAL's own; the counting costs a thread-local increment.
class CountingSortTraits : public SortTraitsBase {
 public:
  CountingSortTraits(const std::vector<Point>& points, SortProgress& progress)
      : SortTraitsBase(CGAL::make_property_map(points)), progress_(&progress) {}

  template <typename Less>
  class Counting : public Less {
   public:
    Counting(const Less& less, SortProgress* progress) : Less(less), progress_(progress) {}
    bool operator()(Arg_type p, Arg_type q) const {
      thread_local std::size_t comparisons = 0;
      if (++comparisons % sort_chunk == 0) {
        const std::size_t done = progress_->done.fetch_add(sort_chunk) + sort_chunk;
        progress_->progress.report(std::min(1.0, static_cast<double>(done) / progress_->expected));
      }
      return Less::operator()(p, q);
    }

   private:
    SortProgress* progress_;
  };
  using Less_x_3 = Counting<SortTraitsBase::Less_x_3>;
  using Less_y_3 = Counting<SortTraitsBase::Less_y_3>;
  using Less_z_3 = Counting<SortTraitsBase::Less_z_3>;
  Less_x_3 less_x_3_object() const { return {SortTraitsBase::less_x_3_object(), progress_}; }
  Less_y_3 less_y_3_object() const { return {SortTraitsBase::less_y_3_object(), progress_}; }
  Less_z_3 less_z_3_object() const { return {SortTraitsBase::less_z_3_object(), progress_}; }

 private:
  SortProgress* progress_;
};

/// Inserts `points` with their index as info as Delaunay_triangulation_3::insert(first, last)
/// does for (point, info) pairs, step by step so that it can report: CGAL's spatial sort of the
/// indices, then one point at a time with the last vertex as hint; with Parallel_tag the first
/// 100 points so (or more, until the dimension is 3), then the rest on the arena's threads,
/// each with its own hint, under CGAL's locks (its Insert_point_with_info).
template <typename ConcurrencyTag, typename Dt>
void insert_points(Dt& dt, const std::vector<Point>& points, const detail::Progress& progress) {
  using Vertex_handle = typename Dt::Vertex_handle;
  const std::size_t n = points.size();
  std::vector<std::size_t> indices(n);
  std::iota(indices.begin(), indices.end(), std::size_t{0});
  SortProgress sort_progress{progress.part(0, sort_share), sort_comparisons(n)};
  CGAL::spatial_sort<ConcurrencyTag>(indices.begin(), indices.end(),
                                     CountingSortTraits(points, sort_progress));
  const detail::Progress inserting = progress.part(sort_share, 1);
  progress.report(sort_share);

  Vertex_handle hint;
  std::size_t k = 0;
  auto insert_next = [&] {
    hint = dt.insert(points[indices[k]], hint);
    if (hint != Vertex_handle()) hint->info() = static_cast<std::uint32_t>(indices[k]);
    if (++k % insert_chunk == 0) inserting.report(k, n);
  };
  if constexpr (std::is_same_v<ConcurrencyTag, CGAL::Parallel_tag>) {
    while (k < std::min<std::size_t>(n, 100) || (dt.dimension() < 3 && k < n)) insert_next();
    std::atomic<std::size_t> done{k};
    tbb::enumerable_thread_specific<Vertex_handle> hints(hint);
    auto insert_range = [&](const tbb::blocked_range<std::size_t>& range) {
      Vertex_handle& local_hint = hints.local();
      std::size_t since_report = 0, retries = 0;
      for (std::size_t i = range.begin(); i != range.end(); ++i) {
        const Point& p = points[indices[i]];
        for (bool inserted = false; !inserted;) {
          if (dt.try_lock_vertex(local_hint) && dt.try_lock_point(p)) {
            bool could_lock_zone = false;
            const Vertex_handle v = dt.insert(p, local_hint, &could_lock_zone);
            dt.unlock_all_elements();
            if (could_lock_zone) {
              local_hint = v;
              if (v != Vertex_handle()) v->info() = static_cast<std::uint32_t>(indices[i]);
              inserted = true;
            }
          } else {
            dt.unlock_all_elements();
          }
          // A thread waiting for another one's locks reports too (holding none).
          if (!inserted && ++retries % retry_chunk == 0) {
            inserting.report(done.load(std::memory_order_relaxed), n);
          }
        }
        if (++since_report == insert_chunk) {
          inserting.report(done.fetch_add(since_report) + since_report, n);
          since_report = 0;
        }
      }
      done.fetch_add(since_report);
    };
    tbb::parallel_for(tbb::blocked_range<std::size_t>(k, n), insert_range);
  } else {
    while (k < n) insert_next();
  }
}

/// The sorted vertex ranks of every finite cell of the Delaunay triangulation of `distinct`
/// (inserted into the empty `dt`), in CGAL's order.
template <typename ConcurrencyTag, typename Dt>
std::vector<CellKey> unsorted_cell_keys(Dt& dt, const std::vector<Point>& distinct,
                                        const detail::Progress& progress) {
  insert_points<ConcurrencyTag>(dt, distinct, progress.part(0, 0.93));
  if (dt.dimension() < 3) return {};
  const detail::Progress listing = progress.part(0.93, 1);
  const std::size_t cells = dt.number_of_cells();  // the infinite ones too, but O(1)
  std::vector<CellKey> keys;
  keys.reserve(cells);
  for (auto cell = dt.finite_cells_begin(); cell != dt.finite_cells_end(); ++cell) {
    CellKey key{cell->vertex(0)->info(), cell->vertex(1)->info(), cell->vertex(2)->info(),
                cell->vertex(3)->info()};
    std::sort(key.begin(), key.end());
    keys.push_back(key);
    if (keys.size() % report_chunk == 0) listing.report(keys.size(), cells);
  }
  return keys;
}

/// Sorted vertex ranks of every finite cell, ordered by (smallest rank, then the rest). CGAL's
/// symbolic perturbation makes the triangulation unique, so this set does not depend on the
/// insertion order or on the threads.
template <typename ConcurrencyTag>
std::vector<CellKey> finite_cell_keys(const std::vector<Point>& distinct,
                                      const detail::Progress& progress) {
  using Dt = Delaunay<ConcurrencyTag>;
  const detail::Progress triangulating = progress.part(0, 0.95);
  std::vector<CellKey> keys;
  if constexpr (std::is_same_v<ConcurrencyTag, CGAL::Parallel_tag>) {
    typename Dt::Lock_data_structure locks(CGAL::bbox_3(distinct.begin(), distinct.end()), 50);
    Dt dt(Kernel(), &locks);
    keys = unsorted_cell_keys<ConcurrencyTag>(dt, distinct, triangulating);
  } else {
    Dt dt;
    keys = unsorted_cell_keys<ConcurrencyTag>(dt, distinct, triangulating);
  }
  progress.report(0.95);
  // Counting sort by the smallest rank, then the few cells of each rank by the other three.
  const detail::Progress counting = progress.part(0.95, 0.96);
  const detail::Progress allocating = progress.part(0.96, 0.97);
  const detail::Progress filling = progress.part(0.97, 0.985);
  const detail::Progress sorting = progress.part(0.985, 1);
  const std::vector<std::uint32_t> start = count_rows(distinct.size(), [&](auto&& add) {
    for (std::size_t c = 0; c < keys.size(); ++c) {
      add(keys[c][0]);
      if (c % report_chunk == 0) counting.report(c, keys.size());
    }
  });
  std::vector<CellKey> sorted;
  detail::resize_reporting(sorted, keys.size(), allocating);
  fill_rows(start, [&](auto&& slot_of) {
    for (std::size_t c = 0; c < keys.size(); ++c) {
      sorted[slot_of(keys[c][0])] = keys[c];
      if (c % report_chunk == 0) filling.report(c, keys.size());
    }
  });
  for (std::size_t r = 0; r < distinct.size(); ++r) {
    std::sort(sorted.begin() + start[r], sorted.begin() + start[r + 1]);
    if (r % report_chunk == 0) sorting.report(r, distinct.size());
  }
  return sorted;
}

}  // namespace

std::vector<double> voronoi_vertices(const float* points, std::size_t n,
                                     const VoronoiOptions& options,
                                     const detail::Progress& progress) {
  const std::vector<Point> distinct = distinct_points_sorted(points, n, progress.part(0, 0.03));
  if (distinct.size() < 4) return {};
  // On one thread CGAL's parallel build would only add its locks: the same triangulation.
  const bool parallel = options.parallel && tbb::this_task_arena::max_concurrency() > 1;
  const detail::Progress triangulating = progress.part(0.03, 0.9);
  const std::vector<CellKey> keys =
      parallel ? finite_cell_keys<CGAL::Parallel_tag>(distinct, triangulating)
               : finite_cell_keys<CGAL::Sequential_tag>(distinct, triangulating);
  std::vector<double> centres;
  detail::resize_reporting(centres, 3 * keys.size(), progress.part(0.9, 0.92));
  const detail::Progress computing = progress.part(0.92, 1);
  std::atomic<std::size_t> done{0};
  constexpr std::size_t chunk = 4096;
  // A range may hold many chunks (TBB splits ranges only as far as it needs to).
  auto compute = [&](const tbb::blocked_range<std::size_t>& range) {
    for (std::size_t begin = range.begin(); begin < range.end(); begin += chunk) {
      const std::size_t end = std::min(range.end(), begin + chunk);
      for (std::size_t c = begin; c != end; ++c) {
        const CellKey& key = keys[c];
        const Point centre = CGAL::circumcenter(distinct[key[0]], distinct[key[1]],
                                                distinct[key[2]], distinct[key[3]]);
        centres[3 * c] = centre.x();
        centres[3 * c + 1] = centre.y();
        centres[3 * c + 2] = centre.z();
      }
      computing.report(done.fetch_add(end - begin) + (end - begin), keys.size());
    }
  };
  const tbb::blocked_range<std::size_t> all(0, keys.size(), chunk);
  if (options.parallel) {
    tbb::parallel_for(all, compute);
  } else {
    compute(all);
  }
  return centres;
}

}  // namespace deformd
