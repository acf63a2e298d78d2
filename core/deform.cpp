#include "deform.hpp"

#include <algorithm>
#include <stdexcept>
#include <string>

namespace deformd {
namespace {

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
  reset_poses();
  mark_.assign(weights_.vertex_count, 0);
  // update() reads W by column only.
  weights_.row_offsets = {};
  weights_.row_points = {};
  weights_.row_weights = {};
}

ControlPointDeformer::Columns ControlPointDeformer::columns() const {
  return {weights_.column_offsets, weights_.column_vertices, weights_.column_weights};
}

std::size_t ControlPointDeformer::weight_bytes() const {
  return weights_.bytes();
}

std::size_t ControlPointDeformer::memory_bytes() const {
  return weight_bytes() + rest_.capacity() * sizeof(float) +
         points_.positions.capacity() * sizeof(float) + points_.radii.capacity() * sizeof(float) +
         points_.kinds.capacity() * sizeof(ControlPointKind) +
         poses_.capacity() * sizeof(PointPose) + mark_.capacity() * sizeof(std::uint32_t);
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
  }
}

void ControlPointDeformer::set_poses(std::vector<PointPose> poses) {
  if (poses.size() != point_count()) {
    throw std::invalid_argument("ControlPointDeformer::set_poses: one pose per control point");
  }
  poses_ = std::move(poses);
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
    poses_[change.point] = change.pose;
    add_point_change(change.point, from, change.pose, positions, touched.data(), use_marks,
                     touched_count);
  }
  touched.resize(touched_count);
}

}  // namespace deformd
