#pragma once
// Twist deformation about a user-given axis (paper section 3), with the paper's influence
// region as a mode and a default region that follows the part of the mesh the axis runs through.
//
// Usage: compute the region once per axis and options (twist_region), then apply any angle to
// it (apply_twist); scrubbing the angle never needs a new region. docs/TWIST.md describes every
// option for users.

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
  /// smooth falloff where twisted and untwisted vertices meet. The rule (t_i as in
  /// TwistRegionOptions):
  ///  1. candidates: vertices with t_i >= lower_limit that pass the masks;
  ///  2. a candidate is seen when the segment from its foot on the axis, from +
  ///     clamp(t_i, 0.001, 0.999) (to - from) (a little inside the ends, which may lie on the
  ///     surface), to the vertex crosses no triangle (exact-enough segment/triangle tests over
  ///     the triangles of the candidate part only, found by the triangles' ranges of t and of
  ///     angle about the axis, or for a clamped foot in a uniform grid) and arrives at the vertex
  ///     from the inside (segment . vertex normal > 0), so a foot outside the mesh sees nothing;
  ///  3. the part past `to`: candidates with t_i > 1 joined by mesh edges to a seen vertex
  ///     through candidates with t_i > 1 (that part turns rigidly even where `to` cannot see it);
  ///  4. seen and joined vertices have weight exactly 1; the others that pass the masks get
  ///     1 - smoothstep(g / falloff), g their geodesic (Dijkstra along edges) distance to the
  ///     nearest weight-1 vertex, while g < falloff.
  /// An axis outside the mesh therefore gives an empty region.
  automatic,
  /// Section 3.1 literally: M_e = ceil(d_l / (0.8 d)) - 1 influence points (none if that is
  /// <= 0, so a short axis gives an empty region) spaced d_l / (M_e + 1) from p_s; the region is
  /// every vertex within d (inclusive) of one of them, weight 1; theta_i =
  /// start + (end - start) (alpha_i + 0.5) for every region vertex, alpha_i unclamped (eq. 1
  /// about the axis midpoint). Limits, smooth_ramp and falloff do not apply; masks intersect.
  paper,
};

/// The most influence points a paper-mode region may have (M_e of section 3.1): d_l / (0.8 d)
/// beyond this is refused (std::length_error) before any work, as a tiny distance against a
/// long axis would otherwise loop for ever.
inline constexpr std::int64_t max_paper_influence_points = 1'000'000;

struct TwistSphereMask {
  Vec3d centre{0, 0, 0};
  double radius = 0;  ///< >= 0; a vertex at distance <= radius passes

  bool operator==(const TwistSphereMask&) const = default;
};

/// What a twist can be told besides its axis and its angles: what decides the region and the
/// shape of the profile. t is the axis parameter, t_i = (v_i - from) . (to - from) /
/// |to - from|^2: 0 at `from` and 1 at `to` (the paper's alpha + 0.5).
/// Two twists about the same axis whose region options compare equal (==, every field exactly)
/// have the same region, so a twist scrub re-applies from where it started (MeshEditor::apply).
struct TwistRegionOptions {
  TwistRegionMode mode = TwistRegionMode::automatic;
  double paper_distance = 0;  ///< d of section 3.1 (paper mode; > 0)
  /// Automatic mode: the angle ramps from start to end over t in [lower, upper] and is held
  /// constant beyond (Blender/Maya limits); lower < upper always (any finite values).
  double lower_limit = 0;
  double upper_limit = 1;
  bool smooth_ramp = false;  ///< smoothstep instead of a linear ramp between the limits
  /// Automatic mode: width (mesh units, geodesic) of the band beyond the region's edge over
  /// which the twist fades to zero; negative = the mean distance of the region's vertices with
  /// t in [0, 1] to the axis; 0 = a hard edge.
  double falloff = -1;
  std::vector<std::uint32_t> mask_vertices;    ///< if not empty: only these vertices twist
  std::optional<TwistSphereMask> mask_sphere;  ///< if set: only vertices inside it twist

  bool operator==(const TwistRegionOptions&) const = default;
};

/// A twist's options: its region options and its angles (radians).
struct TwistOptions {
  TwistRegionOptions region;
  double start_angle = 0;  ///< angle at t = lower_limit (paper: 0, at t = 0)
  double end_angle = 0;    ///< angle at t = upper_limit (paper: theta, at t = 1)
};

/// A twist's region, computed once per axis and options: the vertices that move (ascending
/// ids), each with its axis parameter t_i and its weight in (0, 1] (the share of the profile
/// angle it turns by). The three arrays have the same length.
struct TwistRegion {
  std::vector<std::uint32_t> vertices;
  std::vector<double> t;
  std::vector<double> weight;
};

/// The angle a vertex at axis parameter t with weight 1 turns by (before the weight):
/// automatic mode start + (end - start) ramp(t), ramp = clamp((t - lower) / (upper - lower),
/// 0, 1), smoothstepped if smooth_ramp; paper mode start + (end - start) t for every t.
double twist_profile(const TwistOptions& options, double t);

/// Finds the region of a twist on the mesh with the given current positions (3 * vertex_count
/// floats; triangles 3 per face, indices < vertex_count).
/// Cost: one O(V + F) scan of t plus work in proportion to the candidate part (automatic mode).
/// Throws std::invalid_argument for a zero-length axis, a non-finite value (positions, axis,
/// options), an unknown mode, paper mode with distance <= 0, limits with lower >= upper, a mask
/// id out of range, a negative or non-finite mask radius or a triangle index out of range;
/// std::length_error for a paper region of more than max_paper_influence_points points.
/// An axis that runs outside the mesh gives an empty region (nothing moves), not an error.
TwistRegion twist_region(const float* positions, std::size_t vertex_count,
                         const std::vector<std::uint32_t>& triangles, const TwistAxis& axis,
                         const TwistRegionOptions& options);

/// Turns each region vertex about the axis line (through `from`, direction from -> to,
/// right-hand rule) by theta_i = weight_i * twist_profile(t_i), computed in double by
/// Rodrigues' formula (section 3.1 steps 4-6 in any orthonormal frame of the axis; sin/cos to
/// 1.4e-11 for |theta| < 1e5, libm beyond; theta_i == 0 leaves the vertex exactly): reads
/// source[3v..3v+3) and writes out[3v..3v+3) for region vertices only (source may equal out).
/// Allocates nothing; vectorised; splits regions of 64k vertices or more over threads. Throws
/// std::invalid_argument for a zero-length or non-finite axis, non-finite angles or limits, or
/// region arrays of different lengths.
void apply_twist(const TwistRegion& region, const TwistAxis& axis, const TwistOptions& options,
                 const float* source, float* out);

/// The same axis: equal end points (exactly).
bool same_twist_axis(const TwistAxis& a, const TwistAxis& b);

}  // namespace deformd
