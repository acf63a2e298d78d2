#include "weights.hpp"
#include "csr.hpp"

#include <tbb/blocked_range.h>
#include <tbb/parallel_for.h>

#include <algorithm>
#include <atomic>
#include <cmath>
#include <cstdint>
#include <flann/flann.hpp>
#include <limits>
#include <memory>
#include <numeric>
#include <stdexcept>
#include <string>

namespace deformd {
namespace {

/// Radius queries over the vertices: FLANN k-d trees find the candidates, and the distance
/// test itself is exact in double, so that which vertices a region holds does not depend on
/// FLANN's float arithmetic, nor on its trees.
class VertexSearch {
 public:
  /// One k-d tree per `piece_size` consecutive vertices, built on the calling arena's threads:
  /// a tree of 470k vertices takes ~0.1 s to build, too long without a report.
  VertexSearch(const float* positions, std::size_t vertex_count, const detail::Progress& progress)
      : positions_(positions),
        vertex_count_(vertex_count),
        box_(bounding_box(positions, vertex_count)),
        trees_((vertex_count + piece_size - 1) / piece_size) {
    std::atomic<std::size_t> built{0};
    tbb::parallel_for(
        tbb::blocked_range<std::size_t>(0, trees_.size(), 1),
        [&](const tbb::blocked_range<std::size_t>& range) {
          for (std::size_t t = range.begin(); t != range.end(); ++t) {
            const std::size_t first = t * piece_size;
            const std::size_t count = std::min(piece_size, vertex_count - first);
            trees_[t] = std::make_unique<Tree>(
                flann::Matrix<float>(const_cast<float*>(positions) + 3 * first, count, 3),
                flann::KDTreeSingleIndexParams(leaf_size));
            trees_[t]->buildIndex();
            progress.report(built.fetch_add(1) + 1, trees_.size());
          }
        });
  }

  /// Calls visit(vertex, squared distance) for every vertex with |v - centre|^2 <= radius^2
  /// (doubles from the float coordinates), in no particular order. Thread-safe.
  template <typename Visit>
  void for_each_within(const float* centre, double radius, Visit&& visit) const {
    const double radius_squared = radius * radius;
    const auto test = [&](std::size_t vertex) {
      const float* v = positions_ + 3 * vertex;
      const double dx = double{v[0]} - centre[0], dy = double{v[1]} - centre[1],
                   dz = double{v[2]} - centre[2];
      const double d = dx * dx + dy * dy + dz * dz;
      if (d <= radius_squared) visit(static_cast<std::uint32_t>(vertex), d);
    };
    if (vertex_count_ == 0) return;
    if (holds_box(centre, radius_squared)) {
      // A region holding the whole bounding box (the master's): no tree walk needed.
      for (std::size_t vertex = 0; vertex < vertex_count_; ++vertex) test(vertex);
      return;
    }
    // FLANN compares float squared distances: a slightly larger radius lets no vertex on the
    // boundary slip through its rounding, and the exact test above decides.
    const float search_radius = static_cast<float>(radius_squared * (1 + 1e-5)) + 1e-30f;
    std::vector<std::vector<std::size_t>> found;
    std::vector<std::vector<float>> distances;
    flann::SearchParams params(flann::FLANN_CHECKS_UNLIMITED);
    params.sorted = false;
    const flann::Matrix<float> query(const_cast<float*>(centre), 1, 3);
    for (std::size_t t = 0; t < trees_.size(); ++t) {
      trees_[t]->radiusSearch(query, found, distances, search_radius, params);
      for (const std::size_t vertex : found[0]) test(t * piece_size + vertex);
    }
  }

  /// The vertices for_each_within visits (the test is the same, exact: a tree walk only
  /// finds candidates), by testing every vertex, in ascending order; after every `chunk`
  /// vertices, between(vertices tested). For a region holding most vertices (the master's),
  /// where a tree walk gains nothing and its output would need sorting.
  template <typename Visit, typename Between>
  void for_each_within_by_scan(const float* centre, double radius, std::size_t chunk, Visit&& visit,
                               Between&& between) const {
    const double radius_squared = radius * radius;
    for (std::size_t begin = 0; begin < vertex_count_; begin += chunk) {
      const std::size_t end = std::min(vertex_count_, begin + chunk);
      for (std::size_t vertex = begin; vertex < end; ++vertex) {
        const float* v = positions_ + 3 * vertex;
        const double dx = double{v[0]} - centre[0], dy = double{v[1]} - centre[1],
                     dz = double{v[2]} - centre[2];
        const double d = dx * dx + dy * dy + dz * dz;
        if (d <= radius_squared) visit(static_cast<std::uint32_t>(vertex), d);
      }
      between(end);
    }
  }

 private:
  using Tree = flann::KDTreeSingleIndex<flann::L2_Simple<float>>;

  // Large leaves: a region holds thousands of vertices, so fewer nodes to walk pays.
  static constexpr int leaf_size = 48;
  /// Vertices per tree (one tree builds in ~10 ms).
  static constexpr std::size_t piece_size = std::size_t{1} << 16;

  bool holds_box(const float* centre, double radius_squared) const {
    double farthest = 0;
    for (int k = 0; k < 3; ++k) {
      const double reach = std::max(centre[k] - box_.min[k], box_.max[k] - centre[k]);
      farthest += reach * reach;
    }
    return farthest <= radius_squared;
  }

  const float* positions_;
  std::size_t vertex_count_;
  Box3 box_;
  std::vector<std::unique_ptr<Tree>> trees_;
};

struct Entry {
  std::uint32_t vertex;
  double phi;
};

/// Vertices the master's region tests between two progress reports (~1 ms).
constexpr std::size_t scan_chunk = 65536;

/// Shares of the stage's fraction: the k-d tree, then the regions' searches (the rest: rows).
constexpr double search_share = 0.1;
constexpr double columns_share = 0.75;

/// The most nonzeros W may have: options.max_nonzeros (0: no bound), within the 32-bit format.
std::size_t nonzero_bound(const WeightOptions& options) {
  return std::min<std::size_t>(options.max_nonzeros == 0 ? SIZE_MAX : options.max_nonzeros,
                               std::numeric_limits<std::uint32_t>::max());
}

/// What the searches of all columns share: the vertices, the control points, the options, the
/// bound on the entries, and the counters the threads update.
struct ColumnSearch {
  const VertexSearch& search;
  const ControlPoints& points;
  std::size_t vertex_count;
  const WeightOptions& options;
  std::size_t max_nonzeros;
  const detail::Progress& searching;
  std::atomic<std::size_t> points_done{0};
  std::atomic<std::size_t> found{0};
  std::atomic<bool> over{false};
};

/// Fills `column` with the master's entries: every vertex of its region, in ascending order,
/// with phi = master_phi; reports progress after every scan_chunk vertices tested.
void fill_master_column(ColumnSearch& context, const float* centre, double radius,
                        std::vector<Entry>& column) {
  const WeightOptions& options = context.options;
  // Every vertex, already in order.
  column.reserve(context.vertex_count);
  context.search.for_each_within_by_scan(
      centre, radius, scan_chunk,
      [&](std::uint32_t v, double) {
        column.push_back({v, options.master_phi});
      },
      [&](std::size_t) {
        context.searching.report(context.points_done.load(std::memory_order_relaxed),
                                 context.points.size());
      });
}

/// Fills `column` with a local point's entries: the vertices of its region whose phi, by eq.
/// (2) with sigma = sigma_factor x radius (times the fade for Falloff::smooth), is > 0, in no
/// particular order.
void fill_local_column(const VertexSearch& search, const float* centre, double radius,
                       const WeightOptions& options, std::vector<Entry>& column) {
  const double sigma = options.sigma_factor * radius;
  const double gauss = -0.5 / (sigma * sigma);
  const double inv_r2 = 1.0 / (radius * radius);
  search.for_each_within(centre, radius, [&](std::uint32_t v, double d2) {
    double phi = std::exp(gauss * d2);  // eq. (2), tau sigma sqrt(2pi) = 1
    if (options.falloff == Falloff::smooth) {
      const double fade = 1.0 - d2 * inv_r2;
      phi *= fade * fade;
    }
    if (phi > 0) column.push_back({v, phi});
  });
}

/// Fills `column` with control point j's entries, sorted by vertex, and reports progress.
/// Returns false, with the column released and context.over set, when the entries of all
/// columns found so far are more than context.max_nonzeros.
bool fill_column(ColumnSearch& context, std::size_t j, std::vector<Entry>& column) {
  const float* centre = context.points.positions.data() + 3 * j;
  const double radius = context.points.radii[j];
  if (context.points.kinds[j] == ControlPointKind::master) {
    fill_master_column(context, centre, radius, column);
  } else {
    fill_local_column(context.search, centre, radius, context.options, column);
  }
  if (context.found.fetch_add(column.size()) + column.size() > context.max_nonzeros) {
    context.over = true;
    std::vector<Entry>().swap(column);
    return false;
  }
  const auto by_vertex = [](const Entry& a, const Entry& b) { return a.vertex < b.vertex; };
  // (The vertices are distinct: sorted, a column has one order.)
  if (!std::is_sorted(column.begin(), column.end(), by_vertex)) {
    std::sort(column.begin(), column.end(), by_vertex);
  }
  context.searching.report(context.points_done.fetch_add(1) + 1, context.points.size());
  return true;
}

/// phi by control point (the columns of W before eq. 3), each sorted by vertex, searched in
/// parallel. Throws std::length_error when they hold more than context.max_nonzeros entries.
std::vector<std::vector<Entry>> phi_columns(ColumnSearch& context) {
  const std::size_t point_count = context.points.size();
  std::vector<std::vector<Entry>> columns(point_count);
  tbb::parallel_for(tbb::blocked_range<std::size_t>(0, point_count, 1),
                    [&](const tbb::blocked_range<std::size_t>& range) {
                      for (std::size_t j = range.begin(); j != range.end(); ++j) {
                        if (context.over.load(std::memory_order_relaxed)) return;
                        if (!fill_column(context, j, columns[j])) return;
                      }
                    });
  if (context.over) {
    throw std::length_error("compute_weights: the control points' regions hold more than " +
                            std::to_string(context.max_nonzeros) +
                            " weights (lower radius-factor or the point counts)");
  }
  return columns;
}

/// Each vertex's sum of phi, added in column order (deterministic); `nnz` is set to the number
/// of entries. Throws std::invalid_argument for a vertex in no region (a sum that is not > 0).
std::vector<double> row_sums(const std::vector<std::vector<Entry>>& columns,
                             std::size_t vertex_count, std::size_t& nnz,
                             const detail::Progress& summing) {
  const std::size_t point_count = columns.size();
  std::vector<double> row_sum(vertex_count, 0.0);
  nnz = 0;
  for (std::size_t j = 0; j < point_count; ++j) {
    nnz += columns[j].size();
    for (const Entry& e : columns[j]) row_sum[e.vertex] += e.phi;
    summing.report(j + 1, point_count);
  }
  for (std::size_t i = 0; i < vertex_count; ++i) {
    if (!(row_sum[i] > 0)) {
      throw std::invalid_argument("compute_weights: a vertex lies in no control point's region");
    }
  }
  return row_sum;
}

/// W with its sizes and CSC arrays filled: hat-phi = phi / row sum (eq. 3), column by column;
/// each column of `columns` is released once copied. `nnz`: the entries in `columns`.
Weights normalised_columns(std::vector<std::vector<Entry>>& columns,
                           const std::vector<double>& row_sum, std::size_t nnz,
                           const detail::Progress& normalising) {
  const std::size_t point_count = columns.size();
  Weights w;
  w.vertex_count = static_cast<std::uint32_t>(row_sum.size());
  w.point_count = static_cast<std::uint32_t>(point_count);
  w.column_offsets.resize(point_count + 1);
  w.column_vertices.resize(nnz);
  w.column_weights.resize(nnz);
  std::size_t k = 0;
  for (std::size_t j = 0; j < point_count; ++j) {
    w.column_offsets[j] = static_cast<std::uint32_t>(k);
    for (const Entry& e : columns[j]) {
      w.column_vertices[k] = e.vertex;
      w.column_weights[k] = static_cast<float>(e.phi / row_sum[e.vertex]);
      ++k;
    }
    columns[j] = {};
    normalising.report(j + 1, point_count);
  }
  w.column_offsets[point_count] = static_cast<std::uint32_t>(k);
  return w;
}

/// Fills the CSR arrays of `w` (vertex_count rows) by transposing its CSC arrays: columns in
/// ascending order leave every row ascending.
void fill_rows_from_columns(Weights& w, std::size_t vertex_count,
                            const detail::Progress& transposing) {
  const std::size_t point_count = w.point_count;
  const std::size_t nnz = w.column_vertices.size();
  w.row_offsets = count_rows(vertex_count, [&](auto&& add) {
    for (const std::uint32_t v : w.column_vertices) add(v);
  });
  w.row_points.resize(nnz);
  w.row_weights.resize(nnz);
  fill_rows(w.row_offsets, [&](auto&& slot_of) {
    for (std::size_t j = 0; j < point_count; ++j) {
      for (std::uint32_t c = w.column_offsets[j]; c < w.column_offsets[j + 1]; ++c) {
        const std::size_t slot = slot_of(w.column_vertices[c]);
        w.row_points[slot] = static_cast<std::uint32_t>(j);
        w.row_weights[slot] = w.column_weights[c];
      }
      transposing.report(j + 1, point_count);
    }
  });
}

}  // namespace

std::size_t Weights::bytes() const {
  return (row_offsets.size() + row_points.size() + column_offsets.size() + column_vertices.size()) *
             sizeof(std::uint32_t) +
         (row_weights.size() + column_weights.size()) * sizeof(float);
}

void fill_columns_from_rows(Weights& weights) {
  weights.column_offsets = count_rows(weights.point_count, [&](auto&& add) {
    for (std::uint32_t j : weights.row_points) add(j);
  });
  weights.column_vertices.resize(weights.nnz());
  weights.column_weights.resize(weights.nnz());
  fill_rows(weights.column_offsets, [&](auto&& slot_of) {
    for (std::uint32_t i = 0; i < weights.vertex_count; ++i) {
      for (std::uint32_t k = weights.row_offsets[i]; k < weights.row_offsets[i + 1]; ++k) {
        const std::size_t slot = slot_of(weights.row_points[k]);
        weights.column_vertices[slot] = i;
        weights.column_weights[slot] = weights.row_weights[k];
      }
    }
  });
}

Weights compute_weights(const float* positions, std::size_t vertex_count,
                        const ControlPoints& points, const WeightOptions& options,
                        const detail::Progress& progress) {
  if (!(options.sigma_factor > 0)) {
    throw std::invalid_argument("compute_weights: sigma_factor must be > 0");
  }
  if (!(options.master_phi > 0)) {
    throw std::invalid_argument("compute_weights: master_phi must be > 0");
  }
  const VertexSearch search(positions, vertex_count, progress.part(0, search_share));
  const detail::Progress searching = progress.part(search_share, columns_share);
  ColumnSearch context{.search = search,
                       .points = points,
                       .vertex_count = vertex_count,
                       .options = options,
                       .max_nonzeros = nonzero_bound(options),
                       .searching = searching};
  std::vector<std::vector<Entry>> columns = phi_columns(context);

  // Row sums in column order (deterministic), then hat-phi (eq. 3).
  // The rest goes by control points: the columns are about equal but for the master's.
  std::size_t nnz = 0;
  const std::vector<double> row_sum =
      row_sums(columns, vertex_count, nnz, progress.part(columns_share, 0.85));
  Weights w = normalised_columns(columns, row_sum, nnz, progress.part(0.85, 0.93));

  // CSR by transposing CSC: columns in ascending order leave every row ascending.
  fill_rows_from_columns(w, vertex_count, progress.part(0.93, 1));
  return w;
}

}  // namespace deformd
