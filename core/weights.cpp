#include "weights.hpp"

#include <tbb/blocked_range.h>
#include <tbb/parallel_for.h>

#include <algorithm>
#include <atomic>
#include <cstdint>
#include <limits>
#include <string>
#include <cmath>
#include <flann/flann.hpp>
#include <numeric>
#include <stdexcept>

namespace deformd {
namespace {

/// Radius queries over the vertices: a FLANN k-d tree finds the candidates, and the distance
/// test itself is exact in double, so that which vertices a region holds does not depend on
/// FLANN's float arithmetic.
class VertexSearch {
 public:
  VertexSearch(const float* positions, std::size_t vertex_count)
      : positions_(positions),
        vertex_count_(vertex_count),
        box_(bounding_box(positions, vertex_count)),
        data_(const_cast<float*>(positions), vertex_count, 3),
        index_(data_, flann::KDTreeSingleIndexParams(leaf_size)) {
    if (vertex_count > 0) index_.buildIndex();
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
    index_.radiusSearch(query, found, distances, search_radius, params);
    for (const std::size_t vertex : found[0]) test(vertex);
  }

 private:
  // Large leaves: a region holds thousands of vertices, so fewer nodes to walk pays.
  static constexpr int leaf_size = 48;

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
  flann::Matrix<float> data_;
  flann::KDTreeSingleIndex<flann::L2_Simple<float>> index_;
};

struct Entry {
  std::uint32_t vertex;
  double phi;
};

}  // namespace

std::size_t Weights::bytes() const {
  return (row_offsets.size() + row_points.size() + column_offsets.size() + column_vertices.size()) *
             sizeof(std::uint32_t) +
         (row_weights.size() + column_weights.size()) * sizeof(float);
}

void fill_columns_from_rows(Weights& weights) {
  weights.column_offsets.assign(weights.point_count + 1, 0);
  for (std::uint32_t j : weights.row_points) ++weights.column_offsets[j + 1];
  for (std::uint32_t j = 0; j < weights.point_count; ++j) {
    weights.column_offsets[j + 1] += weights.column_offsets[j];
  }
  weights.column_vertices.resize(weights.nnz());
  weights.column_weights.resize(weights.nnz());
  std::vector<std::uint32_t> next(weights.column_offsets.begin(), weights.column_offsets.end() - 1);
  for (std::uint32_t i = 0; i < weights.vertex_count; ++i) {
    for (std::uint32_t k = weights.row_offsets[i]; k < weights.row_offsets[i + 1]; ++k) {
      const std::uint32_t slot = next[weights.row_points[k]]++;
      weights.column_vertices[slot] = i;
      weights.column_weights[slot] = weights.row_weights[k];
    }
  }
}

Weights compute_weights(const float* positions, std::size_t vertex_count,
                        const ControlPoints& points, const WeightOptions& options) {
  if (!(options.sigma_factor > 0)) {
    throw std::invalid_argument("compute_weights: sigma_factor must be > 0");
  }
  if (!(options.master_phi > 0)) {
    throw std::invalid_argument("compute_weights: master_phi must be > 0");
  }
  const std::size_t point_count = points.size();

  const VertexSearch search(positions, vertex_count);

  const std::size_t max_nonzeros =
      std::min<std::size_t>(options.max_nonzeros == 0 ? SIZE_MAX : options.max_nonzeros,
                            std::numeric_limits<std::uint32_t>::max());
  std::atomic<std::size_t> found{0};
  std::atomic<bool> over{false};
  std::vector<std::vector<Entry>> columns(point_count);
  tbb::parallel_for(tbb::blocked_range<std::size_t>(0, point_count, 1),
                    [&](const tbb::blocked_range<std::size_t>& range) {
                      for (std::size_t j = range.begin(); j != range.end(); ++j) {
                        if (over.load(std::memory_order_relaxed)) return;
                        const float* centre = points.positions.data() + 3 * j;
                        const double radius = points.radii[j];
                        std::vector<Entry>& column = columns[j];
                        if (points.kinds[j] == ControlPointKind::master) {
                          search.for_each_within(centre, radius, [&](std::uint32_t v, double) {
                            column.push_back({v, options.master_phi});
                          });
                        } else {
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
                        if (found.fetch_add(column.size()) + column.size() > max_nonzeros) {
                          over = true;
                          std::vector<Entry>().swap(column);
                          return;
                        }
                        std::sort(column.begin(), column.end(), [](const Entry& a, const Entry& b) {
                          return a.vertex < b.vertex;
                        });
                      }
                    });
  if (over) {
    throw std::length_error("compute_weights: the control points' regions hold more than " +
                            std::to_string(max_nonzeros) +
                            " weights (lower radius-factor or the point counts)");
  }

  // Row sums in column order (deterministic), then hat-phi (eq. 3).
  std::vector<double> row_sum(vertex_count, 0.0);
  std::size_t nnz = 0;
  for (const std::vector<Entry>& column : columns) {
    nnz += column.size();
    for (const Entry& e : column) row_sum[e.vertex] += e.phi;
  }
  for (std::size_t i = 0; i < vertex_count; ++i) {
    if (!(row_sum[i] > 0)) {
      throw std::invalid_argument("compute_weights: a vertex lies in no control point's region");
    }
  }

  Weights w;
  w.vertex_count = static_cast<std::uint32_t>(vertex_count);
  w.point_count = static_cast<std::uint32_t>(point_count);
  w.column_offsets.resize(point_count + 1);
  w.column_vertices.resize(nnz);
  w.column_weights.resize(nnz);
  w.row_offsets.assign(vertex_count + 1, 0);
  std::size_t k = 0;
  for (std::size_t j = 0; j < point_count; ++j) {
    w.column_offsets[j] = static_cast<std::uint32_t>(k);
    for (const Entry& e : columns[j]) {
      w.column_vertices[k] = e.vertex;
      w.column_weights[k] = static_cast<float>(e.phi / row_sum[e.vertex]);
      ++w.row_offsets[e.vertex + 1];
      ++k;
    }
    columns[j] = {};
  }
  w.column_offsets[point_count] = static_cast<std::uint32_t>(k);

  // CSR by transposing CSC: columns in ascending order leave every row ascending.
  std::partial_sum(w.row_offsets.begin(), w.row_offsets.end(), w.row_offsets.begin());
  w.row_points.resize(nnz);
  w.row_weights.resize(nnz);
  std::vector<std::uint32_t> fill(w.row_offsets.begin(), w.row_offsets.end() - 1);
  for (std::size_t j = 0; j < point_count; ++j) {
    for (std::uint32_t c = w.column_offsets[j]; c < w.column_offsets[j + 1]; ++c) {
      const std::uint32_t slot = fill[w.column_vertices[c]]++;
      w.row_points[slot] = static_cast<std::uint32_t>(j);
      w.row_weights[slot] = w.column_weights[c];
    }
  }
  return w;
}

}  // namespace deformd
