#include "deform.hpp"

#include <tbb/blocked_range.h>
#include <tbb/parallel_for.h>
#include <tbb/partitioner.h>

#include <algorithm>
#include <cstdlib>
#include <cstring>
#include <limits>
#include <memory>
#include <stdexcept>
#include <string>
#include <string_view>
#include <type_traits>

namespace deformd {
namespace {

// Below this many rows per thread, handing rows to another thread costs more than it saves.
constexpr std::size_t min_rows_per_thread = 16384;
// Vertices per slice of the evaluation layout (RowSlices): the four lanes of one weight load.
constexpr std::size_t slice_rows = 4;

// Four floats in one SSE register (GCC/Clang vector extension): one load per control point.
using Float4 = float __attribute__((vector_size(16)));

// Lane is 16-byte aligned: the load can fold into the multiplication that uses it.
// (std::assume_aligned: clang 14 crashes on __builtin_assume_aligned as memcpy's argument when
// UBSan checks alignment.)
template <typename Lane>
[[gnu::always_inline]] inline Float4 load4(const Lane& lane) {
  Float4 value;
  std::memcpy(&value, std::assume_aligned<16>(lane.v), sizeof value);
  return value;
}

// The evaluation layout of RowSlices as plain arrays.
template <typename PointId>
struct SliceRows {
  const std::uint32_t* offsets;
  const float* weights;
  const PointId* points;
  const float* rest;
  std::size_t vertex_count;
};

// v + sum_j w_ij d_j for the vertices of slices [begin, end). Lane: four floats, the
// translation d_j and a zero. Always inlined, so that each caller's target compiles it.
template <typename PointId, typename Lane>
[[gnu::always_inline]] inline void translate_slices(const SliceRows<PointId>& rows,
                                                    const Lane* displacements, float* out,
                                                    std::size_t begin, std::size_t end) {
  const PointId* points = rows.points;
  for (std::size_t s = begin; s < end; ++s) {
    // Named sums, not an array indexed in the loop: they must stay in registers.
    Float4 sum0 = {0, 0, 0, 0}, sum1 = sum0, sum2 = sum0, sum3 = sum0;
    for (std::size_t k = rows.offsets[s], slice_end = rows.offsets[s + 1]; k < slice_end;
         k += slice_rows) {
      const float* w = rows.weights + k;
      sum0 += w[0] * load4(displacements[points[k]]);
      sum1 += w[1] * load4(displacements[points[k + 1]]);
      sum2 += w[2] * load4(displacements[points[k + 2]]);
      sum3 += w[3] * load4(displacements[points[k + 3]]);
    }
    const Float4 sums[slice_rows] = {sum0, sum1, sum2, sum3};
    const std::size_t first = slice_rows * s;
    const std::size_t count = std::min(slice_rows, rows.vertex_count - first);
    for (std::size_t c = 0; c < count; ++c) {
      const std::size_t i = 3 * (first + c);
      out[i] = rows.rest[i] + sums[c][0];
      out[i + 1] = rows.rest[i + 1] + sums[c][1];
      out[i + 2] = rows.rest[i + 2] + sums[c][2];
    }
  }
}

// v + (sum_j w_ij A_j) v + sum_j w_ij b_j for the vertices of slices [begin, end). Affine:
// A_j's three columns and b_j, four floats each.
template <typename PointId, typename Affine>
[[gnu::always_inline]] inline void transform_slices(const SliceRows<PointId>& rows,
                                                    const Affine* affines, float* out,
                                                    std::size_t begin, std::size_t end) {
  for (std::size_t s = begin; s < end; ++s) {
    // Two rows of the slice at a time: four sums a row would not fit in the registers.
    for (std::size_t pair = 0; pair < slice_rows; pair += 2) {
      Float4 ax[2] = {}, ay[2] = {}, az[2] = {}, offset[2] = {};
      for (std::size_t k = rows.offsets[s] + pair, slice_end = rows.offsets[s + 1]; k < slice_end;
           k += slice_rows) {
        for (std::size_t c = 0; c < 2; ++c) {
          const Affine& affine = affines[rows.points[k + c]];
          const float w = rows.weights[k + c];
          ax[c] += w * load4(affine.a_columns[0]);
          ay[c] += w * load4(affine.a_columns[1]);
          az[c] += w * load4(affine.a_columns[2]);
          offset[c] += w * load4(affine.offset);
        }
      }
      for (std::size_t c = 0; c < 2; ++c) {
        const std::size_t vertex = slice_rows * s + pair + c;
        if (vertex >= rows.vertex_count) break;
        const float* v = rows.rest + 3 * vertex;
        const Float4 change = ax[c] * v[0] + ay[c] * v[1] + az[c] * v[2] + offset[c];
        out[3 * vertex] = v[0] + change[0];
        out[3 * vertex + 1] = v[1] + change[1];
        out[3 * vertex + 2] = v[2] + change[2];
      }
    }
  }
}

template <typename PointId, typename Lane, typename Affine>
[[gnu::always_inline]] inline void evaluate_rows(const SliceRows<PointId>& rows,
                                                 const Lane* displacements, const Affine* affines,
                                                 bool framed, float* out, std::size_t begin,
                                                 std::size_t end) {
  if (framed) {
    transform_slices(rows, affines, out, begin, end);
  } else {
    translate_slices(rows, displacements, out, begin, end);
  }
}

#if defined(__x86_64__) && defined(__GNUC__)
#define DEFORMD_AVX2_FMA_BUILD 1
// The same loops compiled for AVX2 with FMA: VEX broadcasts and fused multiply-adds take a
// third fewer instructions per weight. Fused rounding differs from the portable build's in the
// last bit: results are the same bit for bit on one machine, not across machines.
template <typename PointId, typename Lane, typename Affine>
__attribute__((target("avx2,fma"))) void evaluate_avx2_fma(const SliceRows<PointId>& rows,
                                                           const Lane* displacements,
                                                           const Affine* affines, bool framed,
                                                           float* out, std::size_t begin,
                                                           std::size_t end) {
  evaluate_rows(rows, displacements, affines, framed, out, begin, end);
}
#endif

bool use_avx2_fma() {
#ifdef DEFORMD_AVX2_FMA_BUILD
  static const bool chosen = [] {
    const char* choice = std::getenv("DEFORMD_SIMD");
    if (choice != nullptr && std::string_view(choice) == "portable") return false;
    return __builtin_cpu_supports("avx2") && __builtin_cpu_supports("fma");
  }();
  return chosen;
#else
  return false;
#endif
}

bool is_identity(const Mat3f& frame) {
  return frame == identity3f;
}

void check_offsets(const std::vector<std::uint32_t>& offsets, std::size_t count, std::size_t nnz,
                   const char* name) {
  if (offsets.size() != count + 1 || offsets.front() != 0 || offsets.back() != nnz ||
      !std::is_sorted(offsets.begin(), offsets.end())) {
    throw std::invalid_argument(std::string("ControlPointDeformer: bad ") + name);
  }
}

void check_weights(const Weights& weights) {
  const std::size_t nnz = weights.row_weights.size();
  if (weights.row_points.size() != nnz || weights.column_vertices.size() != nnz ||
      weights.column_weights.size() != nnz) {
    throw std::invalid_argument("ControlPointDeformer: CSR and CSC sizes disagree");
  }
  check_offsets(weights.row_offsets, weights.vertex_count, nnz, "row_offsets");
  check_offsets(weights.column_offsets, weights.point_count, nnz, "column_offsets");
  const auto point_out_of_range = [&](std::uint32_t j) { return j >= weights.point_count; };
  const auto vertex_out_of_range = [&](std::uint32_t i) { return i >= weights.vertex_count; };
  if (std::any_of(weights.row_points.begin(), weights.row_points.end(), point_out_of_range) ||
      std::any_of(weights.column_vertices.begin(), weights.column_vertices.end(),
                  vertex_out_of_range)) {
    throw std::invalid_argument("ControlPointDeformer: weight index out of range");
  }
}

}  // namespace

const char* evaluation_kernel() {
  return use_avx2_fma() ? "avx2+fma" : "portable";
}

ControlPointDeformer::ControlPointDeformer(std::vector<float> rest_positions, ControlPoints points,
                                           Weights weights)
    : rest_(std::move(rest_positions)), points_(std::move(points)), weights_(std::move(weights)) {
  if (rest_.size() != std::size_t{3} * weights_.vertex_count ||
      points_.size() != weights_.point_count || points_.positions.size() != 3 * points_.size()) {
    throw std::invalid_argument(
        "ControlPointDeformer: positions, control points and weights disagree in size");
  }
  check_weights(weights_);
  poses_.resize(points_.size());
  displacements_.resize(points_.size());
  affines_.resize(points_.size());
  reset_poses();
  mark_.assign(weights_.vertex_count, 0);
  build_slices();
  weights_.row_offsets = {};
  weights_.row_points = {};
  weights_.row_weights = {};
}

ControlPointDeformer::Columns ControlPointDeformer::columns() const {
  return {weights_.column_offsets, weights_.column_vertices, weights_.column_weights};
}

std::size_t ControlPointDeformer::weight_bytes() const {
  return weights_.bytes() + slices_.bytes();
}

std::size_t ControlPointDeformer::memory_bytes() const {
  return weight_bytes() + rest_.capacity() * sizeof(float) +
         points_.positions.capacity() * sizeof(float) + points_.radii.capacity() * sizeof(float) +
         points_.kinds.capacity() * sizeof(ControlPointKind) +
         poses_.capacity() * sizeof(PointPose) + displacements_.capacity() * sizeof(Lane4) +
         affines_.capacity() * sizeof(PointAffine) + mark_.capacity() * sizeof(std::uint32_t);
}

bool ControlPointDeformer::moved() const {
  for (std::size_t j = 0; j < poses_.size(); ++j) {
    const float* rest = &points_.positions[3 * j];
    const PointPose& pose = poses_[j];
    if (!is_identity(pose.frame) || pose.position[0] != rest[0] || pose.position[1] != rest[1] ||
        pose.position[2] != rest[2]) {
      return true;
    }
  }
  return false;
}

void ControlPointDeformer::reset_poses() {
  for (std::size_t j = 0; j < poses_.size(); ++j) {
    const float* rest = &points_.positions[3 * j];
    poses_[j] = PointPose{{rest[0], rest[1], rest[2]}, identity3f};
    displacements_[j] = Lane4{};
    affines_[j] = PointAffine{};
  }
  framed_points_ = 0;
}

void ControlPointDeformer::set_poses(std::vector<PointPose> poses) {
  if (poses.size() != point_count()) {
    throw std::invalid_argument("ControlPointDeformer::set_poses: one pose per control point");
  }
  poses_ = std::move(poses);
  framed_points_ = 0;
  for (std::uint32_t j = 0; j < poses_.size(); ++j) refresh_point(j);
}

// Recomputes the evaluation data of `point` from poses_[point] and counts it if framed.
// Pre-condition for keeping framed_points_ right: the point was not counted before, or the
// caller uncounted it.
void ControlPointDeformer::refresh_point(std::uint32_t point) {
  const PointPose& pose = poses_[point];
  const float* rest = &points_.positions[3 * point];
  const double d[3] = {double(pose.position[0]) - rest[0], double(pose.position[1]) - rest[1],
                       double(pose.position[2]) - rest[2]};
  displacements_[point] = Lane4{{float(d[0]), float(d[1]), float(d[2]), 0.0f}};
  PointAffine& affine = affines_[point];
  for (int row = 0; row < 3; ++row) {
    double a_times_p = 0;
    for (int column = 0; column < 3; ++column) {
      const double a = double(pose.frame[3 * row + column]) - (row == column ? 1.0 : 0.0);
      affine.a_columns[column].v[row] = float(a);
      a_times_p += a * rest[column];
    }
    affine.offset.v[row] = float(d[row] - a_times_p);
  }
  if (!is_identity(pose.frame)) ++framed_points_;
}

std::size_t ControlPointDeformer::RowSlices::bytes() const {
  return offsets.size() * sizeof(std::uint32_t) + weights.size() * sizeof(float) +
         points16.size() * sizeof(std::uint16_t) + points32.size() * sizeof(std::uint32_t);
}

void ControlPointDeformer::build_slices() {
  const std::size_t rows = weights_.vertex_count;
  const std::size_t slice_count = (rows + slice_rows - 1) / slice_rows;
  const std::uint32_t* row_offsets = weights_.row_offsets.data();
  const auto row_length = [&](std::size_t i) {
    return i < rows ? std::size_t{row_offsets[i + 1] - row_offsets[i]} : std::size_t{0};
  };
  std::vector<std::uint32_t>& offsets = slices_.offsets;
  offsets.resize(slice_count + 1);
  offsets[0] = 0;
  for (std::size_t s = 0; s < slice_count; ++s) {
    std::size_t longest = 0;
    for (std::size_t c = 0; c < slice_rows; ++c) {
      longest = std::max(longest, row_length(slice_rows * s + c));
    }
    if (offsets[s] + slice_rows * longest > std::numeric_limits<std::uint32_t>::max()) {
      throw std::length_error("ControlPointDeformer: too many weights");
    }
    offsets[s + 1] = std::uint32_t(offsets[s] + slice_rows * longest);
  }
  const bool narrow = weights_.point_count <= std::size_t{1} << 16;
  slices_.weights.assign(offsets.back(), 0.0f);
  if (narrow) {
    slices_.points16.assign(offsets.back(), 0);
  } else {
    slices_.points32.assign(offsets.back(), 0);
  }
  for (std::size_t s = 0; s < slice_count; ++s) {
    for (std::size_t c = 0; c < slice_rows; ++c) {
      const std::size_t i = slice_rows * s + c;
      for (std::size_t t = 0; t < row_length(i); ++t) {
        const std::size_t from = row_offsets[i] + t, to = offsets[s] + slice_rows * t + c;
        slices_.weights[to] = weights_.row_weights[from];
        if (narrow) {
          slices_.points16[to] = std::uint16_t(weights_.row_points[from]);
        } else {
          slices_.points32[to] = weights_.row_points[from];
        }
      }
    }
  }
}

void ControlPointDeformer::evaluate_slices(float* out, std::size_t begin, std::size_t end) const {
  const auto run = [&](const auto* points) {
    // Template argument spelt out: clang before 17 deduces none for an aggregate.
    using PointId = std::remove_cvref_t<decltype(*points)>;
    const SliceRows<PointId> rows{slices_.offsets.data(), slices_.weights.data(), points,
                                  rest_.data(), vertex_count()};
#ifdef DEFORMD_AVX2_FMA_BUILD
    if (use_avx2_fma()) {
      evaluate_avx2_fma(rows, displacements_.data(), affines_.data(), framed_points_ != 0, out,
                        begin, end);
      return;
    }
#endif
    evaluate_rows(rows, displacements_.data(), affines_.data(), framed_points_ != 0, out, begin,
                  end);
  };
  if (slices_.points32.empty()) {
    run(slices_.points16.data());
  } else {
    run(slices_.points32.data());
  }
}

void ControlPointDeformer::evaluate(float* out, unsigned threads) const {
  const std::size_t slice_count = slices_.offsets.size() - 1;
  const std::size_t parts = std::clamp<std::size_t>(
      threads, 1, std::max<std::size_t>(1, vertex_count() / min_rows_per_thread));
  if (parts == 1) {
    evaluate_slices(out, 0, slice_count);
    return;
  }
  // Split by weights rather than rows: rows near many control points cost more. TBB's threads
  // are already running: starting a thread per call would cost about 70 us.
  const auto& offsets = slices_.offsets;
  const auto bound = [&](std::size_t part) -> std::size_t {
    if (part == parts) return slice_count;
    const std::size_t target = std::size_t{offsets.back()} * part / parts;
    return std::lower_bound(offsets.begin(), offsets.end(), target) - offsets.begin();
  };
  tbb::parallel_for(
      tbb::blocked_range<std::size_t>(0, parts, 1),
      [&](const tbb::blocked_range<std::size_t>& range) {
        for (std::size_t part = range.begin(); part != range.end(); ++part) {
          evaluate_slices(out, bound(part), bound(part + 1));
        }
      },
      tbb::static_partitioner());
}

void ControlPointDeformer::add_point_change(std::uint32_t point, const PointPose& from,
                                            const PointPose& to, float* positions,
                                            std::uint32_t* touched_out, bool use_marks,
                                            std::size_t& touched_count) {
  const std::uint32_t* vertices = weights_.column_vertices.data();
  const float* weights = weights_.column_weights.data();
  const std::uint32_t begin = weights_.column_offsets[point];
  const std::uint32_t end = weights_.column_offsets[point + 1];
  const float t[3] = {to.position[0] - from.position[0], to.position[1] - from.position[1],
                      to.position[2] - from.position[2]};
  if (to.frame == from.frame) {
    for (std::uint32_t k = begin; k < end; ++k) {
      float* p = positions + 3 * std::size_t{vertices[k]};
      const float w = weights[k];
      p[0] += w * t[0];
      p[1] += w * t[1];
      p[2] += w * t[2];
    }
  } else {
    float m[9];
    for (int e = 0; e < 9; ++e) m[e] = to.frame[e] - from.frame[e];
    const float* centre = &points_.positions[3 * point];
    for (std::uint32_t k = begin; k < end; ++k) {
      const std::size_t i = vertices[k];
      const float* v = &rest_[3 * i];
      const float x = v[0] - centre[0], y = v[1] - centre[1], z = v[2] - centre[2];
      float* p = positions + 3 * i;
      const float w = weights[k];
      p[0] += w * (m[0] * x + m[1] * y + m[2] * z + t[0]);
      p[1] += w * (m[3] * x + m[4] * y + m[5] * z + t[1]);
      p[2] += w * (m[6] * x + m[7] * y + m[8] * z + t[2]);
    }
  }
  if (!use_marks) {
    // A single column lists each vertex once: no marks needed.
    std::copy(vertices + begin, vertices + end, touched_out + touched_count);
    touched_count += end - begin;
    return;
  }
  for (std::uint32_t k = begin; k < end; ++k) {
    const std::uint32_t i = vertices[k];
    if (mark_[i] != epoch_) {
      mark_[i] = epoch_;
      touched_out[touched_count++] = i;
    }
  }
}

void ControlPointDeformer::update(std::span<const PoseChange> changes, float* positions,
                                  std::vector<std::uint32_t>& touched) {
  std::size_t most_touched = 0;
  for (const PoseChange& change : changes) {
    if (change.point >= point_count()) {
      throw std::out_of_range("ControlPointDeformer::update: control point " +
                              std::to_string(change.point) + " of " +
                              std::to_string(point_count()));
    }
    most_touched +=
        weights_.column_offsets[change.point + 1] - weights_.column_offsets[change.point];
  }
  const bool use_marks = changes.size() > 1;
  if (use_marks && ++epoch_ == 0) {
    std::fill(mark_.begin(), mark_.end(), 0);
    epoch_ = 1;
  }
  std::size_t touched_count = touched.size();
  touched.resize(touched_count + most_touched);
  for (const PoseChange& change : changes) {
    const PointPose from = poses_[change.point];
    if (from == change.pose) continue;
    if (!is_identity(from.frame)) --framed_points_;
    poses_[change.point] = change.pose;
    refresh_point(change.point);
    add_point_change(change.point, from, change.pose, positions, touched.data(), use_marks,
                     touched_count);
  }
  touched.resize(touched_count);
}

}  // namespace deformd
