#pragma once
// Normalised control-point weights hat-phi_ij (paper eq. 2 and 3), stored sparse.

#include <cstddef>
#include <cstdint>
#include <vector>

#include "control_points.hpp"
#include "progress.hpp"

namespace deformd {

enum class Falloff {
  /// eq. (2) as printed, cut off at the influence radius (a step at the region's edge).
  paper,
  /// eq. (2) times (1 - (d/r)^2)^2: the same Gaussian inside, fading to zero at the radius, so a
  /// moved control point leaves no crease where its region ends.
  smooth,
};

struct WeightOptions {
  /// sigma_j = sigma_factor x radius_j in eq. (2). With tau*sigma*sqrt(2 pi) = 1, phi peaks at 1.
  double sigma_factor = 0.5;
  Falloff falloff = Falloff::smooth;
  /// phi of the master point, constant over the mesh: small, so that it holds every vertex
  /// (2.2.2) yet takes almost nothing from local points where they cover: within half a local
  /// radius phi >= exp(-0.5) * 0.5625 = 0.34 (smooth), so the master's share is below 3e-4.
  double master_phi = 1e-4;
  /// The most nonzeros W may have; 0: only the format's bound (2^32 - 1). compute_weights stops
  /// and throws std::length_error as soon as the regions found hold more, so a bound chosen
  /// from a memory budget is kept to while the weights are computed.
  std::size_t max_nonzeros = 0;
};

/// Sparse W, rows = vertices, columns = control points; every row sums to 1.
/// CSR: the weights of vertex i are row_weights[row_offsets[i] .. row_offsets[i+1]) for the
///      control points row_points[...] (ascending).
/// CSC: the vertices of control point j are column_vertices[column_offsets[j] ..
///      column_offsets[j+1]) (ascending) with weights column_weights[...].
struct Weights {
  std::uint32_t vertex_count = 0;
  std::uint32_t point_count = 0;
  std::vector<std::uint32_t> row_offsets;
  std::vector<std::uint32_t> row_points;
  std::vector<float> row_weights;
  std::vector<std::uint32_t> column_offsets;
  std::vector<std::uint32_t> column_vertices;
  std::vector<float> column_weights;

  std::size_t nnz() const { return row_weights.size(); }
  /// Bytes held by the arrays.
  std::size_t bytes() const;
};

/// Fills the CSC arrays of `weights` from its CSR arrays (row_offsets, row_points,
/// row_weights, vertex_count, point_count), e.g. for weights built by hand. Pre-condition: the
/// CSR arrays are consistent and every point id < point_count.
void fill_columns_from_rows(Weights& weights);

/// For each vertex, the control points whose region holds it (|v - p|^2 <= radius^2 in double
/// from the float coordinates; the candidates of each local control point come from radius
/// searches in FLANN k-d trees of the vertices, the master's are all vertices, and the test
/// itself is exact, so the trees change nothing), phi by eq. (2) with `options`,
/// normalised over those points (hat-phi, eq. 3). Entries whose phi is 0 (Falloff::smooth
/// exactly at the radius) are left out. Deterministic, multithreaded (TBB) over control points.
/// positions: 3*vertex_count floats.
/// Pre-condition: points contains a master point holding every vertex. Throws
/// std::invalid_argument for sigma_factor <= 0, master_phi <= 0, or a vertex in no region;
/// std::length_error when the regions hold more than options.max_nonzeros (or 2^32 - 1) entries.
/// `progress` (internal, for precompute_model) receives the fraction done, every few ms of work
/// (every tree while the k-d trees are built, one per 65536 vertices), and may throw
/// PrecomputeCancelled; it changes nothing computed.
Weights compute_weights(const float* positions, std::size_t vertex_count,
                        const ControlPoints& points, const WeightOptions& options = {},
                        const detail::Progress& progress = {});

}  // namespace deformd
