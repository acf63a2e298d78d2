#pragma once
// Twist deformation about a user-given axis (paper section 3), with the paper's influence
// region as a mode and a default region that follows the part of the mesh the axis runs through.

#include <cstddef>
#include <cstdint>
#include <optional>
#include <vector>

#include "mesh.hpp"

namespace deformd {

/// The axis p_s -> p_t. A positive angle turns by the right-hand rule about from -> to.
struct TwistAxis {
  Vec3d from{0, 0, 0};
  Vec3d to{0, 0, 1};
};

enum class TwistRegionMode {
  /// The part of the mesh the axis runs through, found without a distance to tune, with a
  /// smooth falloff where twisted and untwisted vertices meet (see twist.cpp for the rule).
  automatic,
  /// Section 3.1 literally: vertices within `paper_distance` of the M_e influence points.
  paper,
};

struct TwistSphereMask {
  Vec3d centre{0, 0, 0};
  double radius = 0;
};

/// Everything a twist can be told besides its axis. Angles in radians; t is the axis
/// parameter, 0 at `from` and 1 at `to` (the paper's alpha + 0.5).
struct TwistOptions {
  TwistRegionMode mode = TwistRegionMode::automatic;
  double paper_distance = 0;  ///< d of section 3.1 (paper mode; > 0)
  double start_angle = 0;     ///< angle at t = lower_limit (paper: 0)
  double end_angle = 0;       ///< angle at t = upper_limit (paper: theta)
  double lower_limit = 0;     ///< automatic mode: the ramp runs over [lower, upper] and is
  double upper_limit = 1;     ///< held constant beyond (Blender/Maya limits)
  bool smooth_ramp = false;   ///< smoothstep instead of a linear ramp between the limits
  /// Automatic mode: width (mesh units) of the band beyond the region's edge over which the
  /// twist fades to zero; negative = chosen from the region's size.
  double falloff = -1;
  std::vector<std::uint32_t> mask_vertices;     ///< if not empty: only these vertices twist
  std::optional<TwistSphereMask> mask_sphere;   ///< if set: only vertices inside it twist
};

/// A twist's region, computed once per axis and options: the vertices that move, each with its
/// axis parameter t_i and its weight in [0, 1] (the share of the profile angle it turns by).
struct TwistRegion {
  std::vector<std::uint32_t> vertices;
  std::vector<double> t;
  std::vector<double> weight;
};

/// Finds the region of a twist on the mesh with the given current positions.
/// Throws std::invalid_argument for a zero-length axis, a non-finite value, paper mode with
/// distance <= 0, limits with lower >= upper, a mask id out of range or a negative radius.
/// An axis that runs outside the mesh gives an empty region (nothing moves), not an error.
TwistRegion twist_region(const float* positions, std::size_t vertex_count,
                         const std::vector<std::uint32_t>& triangles, const TwistAxis& axis,
                         const TwistOptions& options);

/// Turns each region vertex about the axis by theta_i = weight_i * profile(t_i): reads
/// source[3v..3v+3) and writes out[3v..3v+3) for region vertices only (source may equal out).
/// Paper mode: profile(t) = start + (end - start) * t, for every t (section 3.1, step 5).
void apply_twist(const TwistRegion& region, const TwistAxis& axis, const TwistOptions& options,
                 const float* source, float* out);

}  // namespace deformd
