#include "weights.hpp"

#include <tbb/blocked_range.h>
#include <tbb/parallel_for.h>

#include <algorithm>
#include <cmath>
#include <numeric>
#include <stdexcept>

namespace deformd {
namespace {

/// The vertices bucketed in a uniform grid (cell lists ascending by vertex id).
class VertexGrid {
 public:
  VertexGrid(const float* positions, std::size_t vertex_count, double cell)
      : positions_(positions) {
    const Box3 box = bounding_box(positions, vertex_count);
    origin_ = box.min;
    inv_cell_ = 1.0 / cell;
    for (int k = 0; k < 3; ++k) {
      size_[k] = static_cast<long>((box.max[k] - box.min[k]) * inv_cell_) + 1;
    }
    offsets_.assign(static_cast<std::size_t>(size_[0] * size_[1] * size_[2]) + 1, 0);
    std::vector<std::uint32_t> cell_of(vertex_count);
    for (std::size_t i = 0; i < vertex_count; ++i) {
      const float* v = positions + 3 * i;
      cell_of[i] = static_cast<std::uint32_t>(
          (index(v[0], 0) * size_[1] + index(v[1], 1)) * size_[2] + index(v[2], 2));
      ++offsets_[cell_of[i] + 1];
    }
    std::partial_sum(offsets_.begin(), offsets_.end(), offsets_.begin());
    vertices_.resize(vertex_count);
    std::vector<std::uint32_t> fill(offsets_.begin(), offsets_.end() - 1);
    for (std::size_t i = 0; i < vertex_count; ++i) {
      vertices_[fill[cell_of[i]]++] = static_cast<std::uint32_t>(i);
    }
  }

  /// Calls visit(vertex, squared distance) for every vertex with |v - centre|^2 <= radius^2
  /// (doubles from the float coordinates).
  template <typename Visit>
  void for_each_within(const float* centre, double radius, Visit&& visit) const {
    long lo[3], hi[3];
    for (int k = 0; k < 3; ++k) {
      lo[k] = index(centre[k] - radius, k);
      hi[k] = index(centre[k] + radius, k);
    }
    const double radius_squared = radius * radius;
    for (long x = lo[0]; x <= hi[0]; ++x) {
      for (long y = lo[1]; y <= hi[1]; ++y) {
        const std::size_t row = static_cast<std::size_t>((x * size_[1] + y) * size_[2]);
        for (std::uint32_t k = offsets_[row + lo[2]]; k < offsets_[row + hi[2] + 1]; ++k) {
          const std::uint32_t vertex = vertices_[k];
          const float* v = positions_ + 3 * std::size_t{vertex};
          const double dx = double{v[0]} - centre[0], dy = double{v[1]} - centre[1],
                       dz = double{v[2]} - centre[2];
          const double d = dx * dx + dy * dy + dz * dz;
          if (d <= radius_squared) visit(vertex, d);
        }
      }
    }
  }

 private:
  long index(double coordinate, int axis) const {
    const double cell = std::floor((coordinate - origin_[axis]) * inv_cell_);
    return static_cast<long>(std::clamp(cell, 0.0, static_cast<double>(size_[axis] - 1)));
  }

  const float* positions_;
  Vec3d origin_{};
  double inv_cell_ = 1;
  long size_[3] = {1, 1, 1};
  std::vector<std::uint32_t> offsets_;
  std::vector<std::uint32_t> vertices_;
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

  // Cells of about half the median local radius: a query visits a few hundred cells at most,
  // and the grid stays below ~4M cells.
  std::vector<float> local_radii;
  for (std::size_t j = 0; j < point_count; ++j) {
    if (points.kinds[j] != ControlPointKind::master) local_radii.push_back(points.radii[j]);
  }
  const Box3 box = bounding_box(positions, vertex_count);
  const double extent =
      std::max({box.max[0] - box.min[0], box.max[1] - box.min[1], box.max[2] - box.min[2], 1e-30});
  double cell = extent / 32;
  if (!local_radii.empty()) {
    std::nth_element(local_radii.begin(), local_radii.begin() + local_radii.size() / 2,
                     local_radii.end());
    cell = local_radii[local_radii.size() / 2] / 2.0;
  }
  const VertexGrid grid(positions, vertex_count, std::max(cell, extent / 160));

  std::vector<std::vector<Entry>> columns(point_count);
  tbb::parallel_for(tbb::blocked_range<std::size_t>(0, point_count, 1),
                    [&](const tbb::blocked_range<std::size_t>& range) {
                      for (std::size_t j = range.begin(); j != range.end(); ++j) {
                        const float* centre = points.positions.data() + 3 * j;
                        const double radius = points.radii[j];
                        std::vector<Entry>& column = columns[j];
                        if (points.kinds[j] == ControlPointKind::master) {
                          grid.for_each_within(centre, radius, [&](std::uint32_t v, double) {
                            column.push_back({v, options.master_phi});
                          });
                        } else {
                          const double sigma = options.sigma_factor * radius;
                          const double gauss = -0.5 / (sigma * sigma);
                          const double inv_r2 = 1.0 / (radius * radius);
                          grid.for_each_within(centre, radius, [&](std::uint32_t v, double d2) {
                            double phi = std::exp(gauss * d2);  // eq. (2), tau sigma sqrt(2pi) = 1
                            if (options.falloff == Falloff::smooth) {
                              const double fade = 1.0 - d2 * inv_r2;
                              phi *= fade * fade;
                            }
                            if (phi > 0) column.push_back({v, phi});
                          });
                        }
                        std::sort(column.begin(), column.end(), [](const Entry& a, const Entry& b) {
                          return a.vertex < b.vertex;
                        });
                      }
                    });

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
