#include "twist.hpp"
#include "csr.hpp"

#include <tbb/blocked_range.h>
#include <tbb/parallel_for.h>

#include <algorithm>
#include <array>
#include <atomic>
#include <bit>
#include <cmath>
#include <cstdio>
#include <limits>
#include <numbers>
#include <optional>
#include <stdexcept>
#include <string>
#include <utility>

#include "vec3.hpp"

namespace deformd {
namespace {

constexpr std::uint32_t no_index = std::numeric_limits<std::uint32_t>::max();

double smoothstep(double x) {
  return x * x * (3 - 2 * x);
}

void require(bool ok, const char* what) {
  if (!ok) throw std::invalid_argument(std::string("twist: ") + what);
}

/// The axis as a unit direction and its length; throws for a degenerate axis.
struct AxisLine {
  Vec3d from;
  Vec3d u;
  double length;
};

AxisLine axis_line(const TwistAxis& axis) {
  require(finite(axis.from) && finite(axis.to), "axis end points must be finite");
  const Vec3d d = sub(axis.to, axis.from);
  const double length = norm(d);
  const double scale =
      1 + std::max({std::abs(axis.from[0]), std::abs(axis.from[1]), std::abs(axis.from[2]),
                    std::abs(axis.to[0]), std::abs(axis.to[1]), std::abs(axis.to[2])});
  require(length > 1e-12 * scale, "zero-length axis (from == to)");
  return {axis.from, scaled(d, 1 / length), length};
}

void validate_options(const TwistRegionOptions& o, std::size_t vertex_count) {
  require(o.mode == TwistRegionMode::automatic || o.mode == TwistRegionMode::paper,
          "unknown region mode");
  require(std::isfinite(o.lower_limit) && std::isfinite(o.upper_limit), "limits must be finite");
  require(o.lower_limit < o.upper_limit, "lower_limit must be below upper_limit");
  require(std::isfinite(o.falloff), "falloff must be finite");
  if (o.mode == TwistRegionMode::paper) {
    require(std::isfinite(o.paper_distance) && o.paper_distance > 0,
            "paper mode needs a finite distance > 0");
  }
  for (const std::uint32_t v : o.mask_vertices) {
    require(v < vertex_count, "mask vertex id out of range");
  }
  if (o.mask_sphere) {
    require(finite(o.mask_sphere->centre), "mask sphere centre must be finite");
    require(std::isfinite(o.mask_sphere->radius) && o.mask_sphere->radius >= 0,
            "mask sphere radius must be finite and >= 0");
  }
}

/// Which vertices the masks let through; empty when there is no mask (everything passes).
std::vector<char> mask_flags(const float* positions, std::size_t vertex_count,
                             const TwistRegionOptions& o) {
  if (o.mask_vertices.empty() && !o.mask_sphere) return {};
  std::vector<char> pass(vertex_count, o.mask_vertices.empty() ? 1 : 0);
  for (const std::uint32_t v : o.mask_vertices) pass[v] = 1;
  if (o.mask_sphere) {
    const double r2 = o.mask_sphere->radius * o.mask_sphere->radius;
    for (std::size_t v = 0; v < vertex_count; ++v) {
      const Vec3d d =
          sub(vertex_at(positions, static_cast<std::uint32_t>(v)), o.mask_sphere->centre);
      if (dot(d, d) > r2) pass[v] = 0;
    }
  }
  return pass;
}

/// Vertex -> incident triangles (global triangle ids) for a subset of the triangles.
struct Incidence {
  std::vector<std::uint32_t> offsets;  ///< vertex_count + 1
  std::vector<std::uint32_t> faces;
};

Incidence incidence(const std::vector<std::uint32_t>& triangles,
                    const std::vector<std::uint32_t>& faces, std::size_t vertex_count) {
  Incidence inc;
  build_rows(
      vertex_count,
      [&](auto&& emit) {
        for (const std::uint32_t f : faces) {
          for (int k = 0; k < 3; ++k) emit(triangles[3 * std::size_t{f} + k], f);
        }
      },
      inc.offsets, inc.faces);
  return inc;
}

/// Triangle f prepared for segment tests against it (segment_crosses): its corners' ids, its
/// first corner and its edges, read once for many segments.
struct PreparedTriangle {
  const std::uint32_t* corner;
  Vec3d a, e1, e2;
  double e1e1, e2e2;

  PreparedTriangle(const float* positions, const std::vector<std::uint32_t>& triangles,
                   std::uint32_t f)
      : corner(triangles.data() + 3 * std::size_t{f}) {
    a = vertex_at(positions, corner[0]);
    e1 = sub(vertex_at(positions, corner[1]), a);
    e2 = sub(vertex_at(positions, corner[2]), a);
    e1e1 = dot(e1, e1);
    e2e2 = dot(e2, e2);
  }

  /// Moller-Trumbore, slightly inclusive at triangle edges so that a segment through a shared
  /// edge or vertex is caught by one of the triangles there: whether the segment p -> p + d
  /// crosses the triangle before its end, leaving out the triangles of `endpoint` (the vertex at
  /// the end) and hits within a 1e-7 share of the length of the end (a different vertex at the
  /// same place).
  bool crosses(const Vec3d& p, const Vec3d& d, std::uint32_t endpoint) const {
    if (corner[0] == endpoint || corner[1] == endpoint || corner[2] == endpoint) return false;
    const Vec3d pv = cross(d, e2);
    const double det = dot(e1, pv);
    // Parallel: |det| <= 1e-14 |e1| |e2| |d|, squared (no square roots per test).
    if (det * det <= 1e-28 * e1e1 * e2e2 * dot(d, d)) return false;
    const double inv = 1 / det;
    const Vec3d tv = sub(p, a);
    const double bu = dot(tv, pv) * inv;
    constexpr double edge_slack = 1e-9;
    if (bu < -edge_slack || bu > 1 + edge_slack) return false;
    const Vec3d qv = cross(tv, e1);
    const double bv = dot(d, qv) * inv;
    if (bv < -edge_slack || bu + bv > 1 + edge_slack) return false;
    const double s = dot(e2, qv) * inv;
    return s >= 0 && s <= 1 - 1e-7;
  }
};

/// Whether the segment p -> p + d crosses triangle f (PreparedTriangle::crosses).
bool segment_crosses(const float* positions, const std::vector<std::uint32_t>& triangles,
                     const Vec3d& p, const Vec3d& d, std::uint32_t f, std::uint32_t endpoint) {
  return PreparedTriangle(positions, triangles, f).crosses(p, d, endpoint);
}

/// Uniform grid over a set of triangles, answering "does this segment cross one of them".
class TriangleGrid {
 public:
  TriangleGrid(const float* positions, const std::vector<std::uint32_t>& triangles,
               const std::vector<std::uint32_t>& faces)
      : positions_(positions), triangles_(triangles) {
    Vec3d lo{std::numeric_limits<double>::max(), std::numeric_limits<double>::max(),
             std::numeric_limits<double>::max()};
    Vec3d hi = scaled(lo, -1);
    double area = 0;
    for (const std::uint32_t f : faces) {
      const auto [a, b, c] = corners(f);
      area += 0.5 * norm(cross(sub(b, a), sub(c, a)));
      for (int k = 0; k < 3; ++k) {
        lo[k] = std::min({lo[k], a[k], b[k], c[k]});
        hi[k] = std::max({hi[k], a[k], b[k], c[k]});
      }
    }
    const double n_faces = std::max<double>(1, static_cast<double>(faces.size()));
    const double diagonal = norm(sub(hi, lo));
    // Cells about 1.4 edges wide, so a cell holds a handful of triangles; at most 16 cells a
    // triangle so that thin, long parts do not blow the cell count up.
    cell_ = std::max({2 * std::sqrt(area / n_faces), 1e-9 * diagonal, 1e-30});
    for (;;) {
      double cells = 1;
      for (int k = 0; k < 3; ++k) {
        count_[k] = std::max(1, static_cast<int>(std::ceil((hi[k] - lo[k]) / cell_)));
        cells *= count_[k];
      }
      if (cells <= 16 * n_faces + 64) break;
      cell_ *= 1.25;
    }
    // Pad the box by half a cell so points on its faces fall inside.
    for (int k = 0; k < 3; ++k) {
      const double pad = 0.5 * (count_[k] * cell_ - (hi[k] - lo[k])) + 0.5 * cell_;
      lo_[k] = lo[k] - pad;
      ++count_[k];
      hi_[k] = lo_[k] + count_[k] * cell_;
    }
    const std::size_t n_cells = std::size_t(count_[0]) * count_[1] * count_[2];
    // The coarse level: blocks of block_size^3 cells, marked when any cell in them holds a
    // triangle, so that a walk crosses empty space a block at a time.
    for (int k = 0; k < 3; ++k) block_count_[k] = (count_[k] + block_size - 1) / block_size;
    occupied_.assign(std::size_t(block_count_[0]) * block_count_[1] * block_count_[2], 0);
    // Each face's cell range (its bounding box), counted per cell, then filled in.
    std::vector<std::array<int, 6>> ranges(faces.size());
    tbb::parallel_for(tbb::blocked_range<std::size_t>(0, faces.size(), 4096),
                      [&](const tbb::blocked_range<std::size_t>& part) {
                        for (std::size_t i = part.begin(); i < part.end(); ++i) {
                          const auto [a, b, c] = corners(faces[i]);
                          for (int k = 0; k < 3; ++k) {
                            ranges[i][k] = cell_of(std::min({a[k], b[k], c[k]}), k);
                            ranges[i][3 + k] = cell_of(std::max({a[k], b[k], c[k]}), k);
                          }
                        }
                      });
    for (const std::array<int, 6>& r : ranges) {
      for (int z = r[2] / block_size; z <= r[5] / block_size; ++z) {
        for (int y = r[1] / block_size; y <= r[4] / block_size; ++y) {
          for (int x = r[0] / block_size; x <= r[3] / block_size; ++x) {
            occupied_[(std::size_t(z) * block_count_[1] + y) * block_count_[0] + x] = 1;
          }
        }
      }
    }
    build_rows(
        n_cells,
        [&](auto&& emit) {
          for (std::size_t i = 0; i < faces.size(); ++i) {
            const std::array<int, 6>& r = ranges[i];
            for (int z = r[2]; z <= r[5]; ++z) {
              for (int y = r[1]; y <= r[4]; ++y) {
                for (int x = r[0]; x <= r[3]; ++x) emit(index(x, y, z), faces[i]);
              }
            }
          }
        },
        offsets_, cell_faces_);
  }

  /// True when the segment p -> q crosses a triangle of the grid before q, leaving out the
  /// triangles of `endpoint` (the vertex at q) and hits within a 1e-7 share of the length of q
  /// (a different vertex at the same place).
  bool blocked(const Vec3d& p, const Vec3d& q, std::uint32_t endpoint) const {
    const Vec3d d = sub(q, p);
    // Clip [0, 1] to the grid box.
    double s0 = 0, s1 = 1;
    for (int k = 0; k < 3; ++k) {
      if (d[k] == 0) {
        if (p[k] < lo_[k] || p[k] > hi_[k]) return false;
        continue;
      }
      double a = (lo_[k] - p[k]) / d[k], b = (hi_[k] - p[k]) / d[k];
      if (a > b) std::swap(a, b);
      s0 = std::max(s0, a);
      s1 = std::min(s1, b);
    }
    if (s0 > s1) return false;
    // Amanatides-Woo walk through the blocks from s0 to s1, and through the cells of each
    // occupied block over the stretch of the segment inside it.
    Walk coarse = start_walk(p, d, s0, block_size * cell_, block_count_);
    double s_in = s0;
    for (;;) {
      const int k = coarse.axis();
      const double s_out = std::min(coarse.next[k], s1);
      if (occupied_[(std::size_t(coarse.cell[2]) * block_count_[1] + coarse.cell[1]) *
                        block_count_[0] +
                    coarse.cell[0]] &&
          cells_blocked(p, d, s_in, s_out, endpoint)) {
        return true;
      }
      if (coarse.next[k] > s1) return false;
      s_in = coarse.next[k];
      if (!coarse.advance(k, block_count_)) return false;
    }
  }

 private:
  static constexpr int block_size = 8;

  /// The state of a walk through a grid of cubes of side `size` from lo_.
  struct Walk {
    int cell[3], step[3];
    double next[3], delta[3];  ///< segment parameters of the next face crossing, and per cell
    int axis() const {
      return next[0] < next[1] ? (next[0] < next[2] ? 0 : 2) : (next[1] < next[2] ? 1 : 2);
    }
    /// Steps across the face crossed next (along `axis`); false when that leaves the grid.
    bool advance(int k, const int counts[3]) {
      cell[k] += step[k];
      next[k] += delta[k];
      return cell[k] >= 0 && cell[k] < counts[k];
    }
  };

  Walk start_walk(const Vec3d& p, const Vec3d& d, double s, double size,
                  const int counts[3]) const {
    Walk w;
    for (int k = 0; k < 3; ++k) {
      const double x = p[k] + d[k] * s;
      w.cell[k] = std::clamp(static_cast<int>(std::floor((x - lo_[k]) / size)), 0, counts[k] - 1);
      if (d[k] > 0) {
        w.step[k] = 1;
        w.next[k] = (lo_[k] + (w.cell[k] + 1) * size - p[k]) / d[k];
        w.delta[k] = size / d[k];
      } else if (d[k] < 0) {
        w.step[k] = -1;
        w.next[k] = (lo_[k] + w.cell[k] * size - p[k]) / d[k];
        w.delta[k] = -size / d[k];
      } else {
        w.step[k] = 0;
        w.next[k] = std::numeric_limits<double>::infinity();
        w.delta[k] = std::numeric_limits<double>::infinity();
      }
    }
    return w;
  }

  /// The cell walk over [s_in, s_out]. It ends by parameter, not at the block's faces, so
  /// rounding where block and cell faces meet can only add a cell, never skip one.
  bool cells_blocked(const Vec3d& p, const Vec3d& d, double s_in, double s_out,
                     std::uint32_t endpoint) const {
    Walk w = start_walk(p, d, s_in, cell_, count_);
    for (;;) {
      const std::size_t c = index(w.cell[0], w.cell[1], w.cell[2]);
      for (std::uint32_t i = offsets_[c]; i < offsets_[c + 1]; ++i) {
        if (crosses(p, d, cell_faces_[i], endpoint)) return true;
      }
      const int k = w.axis();
      if (w.next[k] > s_out) return false;
      if (!w.advance(k, count_)) return false;
    }
  }

  std::array<Vec3d, 3> corners(std::uint32_t f) const {
    const std::uint32_t* t = triangles_.data() + 3 * std::size_t{f};
    return {vertex_at(positions_, t[0]), vertex_at(positions_, t[1]), vertex_at(positions_, t[2])};
  }
  int cell_of(double x, int k) const {
    return std::clamp(static_cast<int>(std::floor((x - lo_[k]) / cell_)), 0, count_[k] - 1);
  }
  std::size_t index(int x, int y, int z) const {
    return (std::size_t(z) * count_[1] + y) * count_[0] + x;
  }

  bool crosses(const Vec3d& p, const Vec3d& d, std::uint32_t f, std::uint32_t endpoint) const {
    return segment_crosses(positions_, triangles_, p, d, f, endpoint);
  }

  const float* positions_;
  const std::vector<std::uint32_t>& triangles_;
  Vec3d lo_{}, hi_{};
  double cell_ = 1;
  int count_[3] = {1, 1, 1};
  int block_count_[3] = {1, 1, 1};
  std::vector<std::uint32_t> offsets_, cell_faces_;
  std::vector<char> occupied_;
};

TwistRegion paper_region(const float* positions, std::size_t vertex_count, const TwistAxis& axis,
                         const TwistRegionOptions& o, const std::vector<char>& pass) {
  // The same arithmetic, in the same order, as a literal reading of section 3.1.
  const Vec3d la = sub(axis.to, axis.from);
  const double dl = norm(la);
  const Vec3d u = scaled(la, 1 / dl);
  const double d = o.paper_distance;
  const double me_real = std::max(std::ceil(dl / (d * 0.8)) - 1, 0.0);
  // Bounded before any loop runs: past 2^53 a double counter stops counting.
  if (!(me_real <= static_cast<double>(max_paper_influence_points))) {
    char needed[32];
    std::snprintf(needed, sizeof needed, "%.3g", me_real);
    throw std::length_error("paper region: the axis needs " + std::string(needed) +
                            " influence points (ceil(d_l / 0.8 d) - 1), more than " +
                            std::to_string(max_paper_influence_points) +
                            "; give a larger distance");
  }
  const auto me = static_cast<std::int64_t>(me_real);
  TwistRegion region;
  if (me == 0) return region;
  const double step = dl / static_cast<double>(me + 1);
  for (std::size_t i = 0; i < vertex_count; ++i) {
    if (!pass.empty() && !pass[i]) continue;
    const auto v = static_cast<std::uint32_t>(i);
    const Vec3d p = vertex_at(positions, v);
    const Vec3d w = sub(p, axis.from);
    const double s = dot(w, u);
    // Influence points k = 1..M_e at s = k * step; only those with |s - k step| <= d can hold
    // the vertex (one extra on each side against rounding).
    const double k_lo_real = std::floor((s - d) / step) - 1;
    const double k_hi_real = std::ceil((s + d) / step) + 1;
    if (!(k_hi_real >= 1) || !(k_lo_real <= static_cast<double>(me))) continue;
    const std::int64_t k_lo = std::max<std::int64_t>(1, static_cast<std::int64_t>(k_lo_real));
    const std::int64_t k_hi = std::min(me, static_cast<std::int64_t>(k_hi_real));
    bool inside = false;
    for (std::int64_t k = k_lo; k <= k_hi && !inside; ++k) {
      const double kd = static_cast<double>(k);
      const Vec3d c{axis.from[0] + u[0] * step * kd, axis.from[1] + u[1] * step * kd,
                    axis.from[2] + u[2] * step * kd};
      inside = norm(sub(p, c)) <= d;
    }
    if (!inside) continue;
    region.vertices.push_back(v);
    region.t.push_back(dot(w, la) / (dl * dl));
    region.weight.push_back(1.0);
  }
  return region;
}

/// True when vertex v passes the masks (`pass` empty: no mask, every vertex passes).
bool passes_masks(const std::vector<char>& pass, std::uint32_t v) {
  return pass.empty() || pass[v] != 0;
}

/// The axis parameter t of every vertex.
std::vector<double> axis_parameters(const float* positions, std::size_t vertex_count,
                                    const AxisLine& line) {
  std::vector<double> t(vertex_count);
  for (std::size_t v = 0; v < vertex_count; ++v) {
    t[v] = dot(sub(vertex_at(positions, static_cast<std::uint32_t>(v)), line.from), line.u) /
           line.length;
  }
  return t;
}

/// The triangles with a corner at t >= t_min (ascending ids).
std::vector<std::uint32_t> faces_reaching(const std::vector<std::uint32_t>& triangles,
                                          const std::vector<double>& t, double t_min) {
  std::vector<std::uint32_t> faces;
  for (std::size_t f = 0; 3 * f + 2 < triangles.size(); ++f) {
    const std::uint32_t* c = triangles.data() + 3 * f;
    if (std::max({t[c[0]], t[c[1]], t[c[2]]}) >= t_min) {
      faces.push_back(static_cast<std::uint32_t>(f));
    }
  }
  return faces;
}

/// Step 1's candidates: the corners of `faces` with t >= lower that pass the masks, in the
/// order met; local[v] is v's index among them (no_index for the others).
struct Candidates {
  std::vector<std::uint32_t> vertices;
  std::vector<std::uint32_t> local;
};

Candidates find_candidates(const std::vector<std::uint32_t>& triangles,
                           const std::vector<std::uint32_t>& faces, const std::vector<double>& t,
                           double lower, const std::vector<char>& pass) {
  Candidates c;
  c.local.assign(t.size(), no_index);
  for (const std::uint32_t f : faces) {
    for (int k = 0; k < 3; ++k) {
      const std::uint32_t v = triangles[3 * std::size_t{f} + k];
      if (c.local[v] == no_index && t[v] >= lower && passes_masks(pass, v)) {
        c.local[v] = static_cast<std::uint32_t>(c.vertices.size());
        c.vertices.push_back(v);
      }
    }
  }
  return c;
}

/// Area-weighted normals of the candidates (all their triangles are among `faces`).
std::vector<Vec3d> candidate_normals(const float* positions,
                                     const std::vector<std::uint32_t>& triangles,
                                     const std::vector<std::uint32_t>& faces,
                                     const Candidates& candidates) {
  std::vector<Vec3d> normal(candidates.vertices.size(), Vec3d{0, 0, 0});
  for (const std::uint32_t f : faces) {
    const std::uint32_t* c = triangles.data() + 3 * std::size_t{f};
    const Vec3d a = vertex_at(positions, c[0]);
    const Vec3d n = cross(sub(vertex_at(positions, c[1]), a), sub(vertex_at(positions, c[2]), a));
    for (int k = 0; k < 3; ++k) {
      const std::uint32_t l = candidates.local[c[k]];
      if (l == no_index) continue;
      for (int j = 0; j < 3; ++j) normal[l][j] += n[j];
    }
  }
  return normal;
}

/// Feet stay a little inside the axis ends, which users often put on the surface (an end cap
/// would otherwise be seen edge-on from a foot in its own plane).
constexpr double foot_margin = 1e-3;

/// Step 2's segment of a candidate: from its foot on the axis (t clamped to [foot_margin,
/// 1 - foot_margin]) to the vertex q, as d = q - foot.
struct Segment {
  Vec3d foot, d;
};

Segment candidate_segment(const float* positions, const AxisLine& line, double t_v,
                          std::uint32_t v) {
  const Vec3d q = vertex_at(positions, v);
  const double foot_t = std::clamp(t_v, foot_margin, 1 - foot_margin) * line.length;
  const Vec3d foot{line.from[0] + line.u[0] * foot_t, line.from[1] + line.u[1] * foot_t,
                   line.from[2] + line.u[2] * foot_t};
  return {foot, sub(q, foot)};
}

/// The range of t over a triangle (its corners' least and greatest), widened by 1e-7 x (1 + the
/// corners' |t|): enough for the rounding of t and for the segment test's slack at triangle
/// edges (1e-9 of an edge, which in t is at most 1e-9 x the corners' spread of t).
std::pair<double, double> padded_t_range(const std::uint32_t* corner,
                                         const std::vector<double>& t) {
  const double t0 = t[corner[0]], t1 = t[corner[1]], t2 = t[corner[2]];
  const double pad = 1e-7 * (1 + std::abs(t0) + std::abs(t1) + std::abs(t2));
  return {std::min({t0, t1, t2}) - pad, std::max({t0, t1, t2}) + pad};
}

/// The distance of (x, y) from the origin. A square root of the sum of squares, not std::hypot
/// (a library call several times slower): the coordinates come from floats, whose squares stay
/// far inside double's range.
inline double radius(double x, double y) {
  return std::sqrt(x * x + y * y);
}

/// The visibility test of the candidates whose foot is their own projection on the axis (t in
/// [foot_margin, 1 - foot_margin]): each segment runs at right angles to the axis, at the
/// vertex's axis parameter t and angle phi about the axis, so only a triangle whose t range and
/// angular range (as seen from the axis) hold the vertex's can cross it. The vertices are
/// bucketed by (t, phi) and every triangle is tested against the vertices of the cells its
/// ranges cover (padded for rounding; a triangle around the axis covers every angle), with the
/// same segment/triangle test as the grid walk: the same answers, in one pass over the
/// triangles instead of a walk per vertex.
class RadialVisibility {
 public:
  /// `tested`: the candidates' vertices to test (each with t in the radial range).
  RadialVisibility(const float* positions, const std::vector<std::uint32_t>& triangles,
                   const AxisLine& line, const std::vector<double>& t,
                   const std::vector<std::uint32_t>& tested)
      : positions_(positions), triangles_(triangles), line_(line), t_(t) {
    // An orthonormal frame (e1, e2) at right angles to the axis.
    const Vec3d helper = std::abs(line.u[0]) < 0.9 ? Vec3d{1, 0, 0} : Vec3d{0, 1, 0};
    const Vec3d c = cross(line.u, helper);
    e1_ = scaled(c, 1 / norm(c));
    e2_ = cross(line.u, e1_);
    // Every vertex's coordinates in that frame and its angle, once (triangles read their
    // corners'); atan2 is most of the cost otherwise.
    const std::size_t vertex_count = t.size();
    planar_.resize(vertex_count);
    tbb::parallel_for(tbb::blocked_range<std::size_t>(0, vertex_count, 16384),
                      [&](const tbb::blocked_range<std::size_t>& range) {
                        for (std::size_t v = range.begin(); v != range.end(); ++v) {
                          const Vec3d w = sub(vertex_at(positions_, v), line_.from);
                          const double x = dot(w, e1_), y = dot(w, e2_);
                          planar_[v] = {x, y, std::atan2(y, x), norm(w)};
                        }
                      });
    t_lo_ = std::numeric_limits<double>::max();
    t_hi_ = std::numeric_limits<double>::lowest();
    double radius_sum = 0;
    for (const std::uint32_t v : tested) {
      t_lo_ = std::min(t_lo_, t[v]);
      t_hi_ = std::max(t_hi_, t[v]);
      radius_sum += radius(planar_[v].x, planar_[v].y);
    }
    // Cells about as long along the axis as around it, about one vertex a cell.
    const double n = std::max<double>(1, static_cast<double>(tested.size()));
    const double along = std::max((t_hi_ - t_lo_) * line.length, 1e-30);
    const double around = std::max(2 * std::numbers::pi * radius_sum / n, 1e-30);
    const double cell = std::sqrt(along * around / n);
    // Clamped as doubles: along / cell can be far beyond a long (a thin part near the axis).
    rows_ = static_cast<long>(std::clamp(std::floor(along / cell) + 1, 1.0, 65536.0));
    columns_ = static_cast<long>(std::clamp(std::floor(around / cell) + 1, 1.0, 65536.0));
    offsets_ = count_rows(static_cast<std::size_t>(rows_ * columns_), [&](auto&& add) {
      for (const std::uint32_t v : tested) add(cell_of(v));
    });
    slots_.resize(tested.size());
    fill_rows(offsets_, [&](auto&& slot) {
      for (const std::uint32_t v : tested) {
        slots_[slot(cell_of(v))] = {t[v], planar_[v].phi, radius(planar_[v].x, planar_[v].y),
                                    v};
      }
    });
  }

  /// blocked[v] = 1 for each tested vertex whose segment one of `faces` crosses (blocked: one
  /// entry a vertex of the mesh, zeroed by the caller).
  void mark_blocked(const std::vector<std::uint32_t>& faces, std::vector<char>& blocked) const {
    std::vector<char> marks(slots_.size(), 0);  // by slot: a cell's vertices side by side
    tbb::parallel_for(tbb::blocked_range<std::size_t>(0, faces.size(), 4096),
                      [&](const tbb::blocked_range<std::size_t>& range) {
                        for (std::size_t i = range.begin(); i != range.end(); ++i) {
                          test_face(faces[i], marks);
                        }
                      });
    for (std::size_t k = 0; k < slots_.size(); ++k) blocked[slots_[k].vertex] = marks[k];
  }

 private:
  /// A vertex in the axis frame: x, y at right angles to the axis, the angle atan2(y, x) in
  /// [-pi, pi], and its distance to `from`.
  struct Planar {
    double x, y, phi, extent;
  };
  long row_of(double t) const {
    const double scaled =
        (t - t_lo_) / std::max(t_hi_ - t_lo_, 1e-300) * static_cast<double>(rows_);
    return static_cast<long>(std::clamp(std::floor(scaled), 0.0, static_cast<double>(rows_ - 1)));
  }
  long column_of(double phi) const {
    const double scaled =
        (phi + std::numbers::pi) / (2 * std::numbers::pi) * static_cast<double>(columns_);
    return static_cast<long>(
        std::clamp(std::floor(scaled), 0.0, static_cast<double>(columns_ - 1)));
  }
  std::size_t cell_of(std::uint32_t v) const {
    return static_cast<std::size_t>(row_of(t_[v]) * columns_ + column_of(planar_[v].phi));
  }

  /// Where a triangle lies about the axis: its angular range [lo, hi] (radians, lo in [-pi, pi],
  /// hi - lo < 2 pi), padded, or none when it may surround the axis (every angle); and `reach`,
  /// a distance from the axis that every point of it where a segment may cross lies beyond
  /// (its projection's distance to the axis less the padding; 0 when it may surround the axis).
  struct Around {
    std::optional<std::pair<double, double>> angles;
    double reach = 0;
  };

  Around around(const std::uint32_t* corner) const {
    double x[3], y[3], a[3], extent = 0;
    for (int k = 0; k < 3; ++k) {
      const Planar& p = planar_[corner[k]];
      x[k] = p.x;
      y[k] = p.y;
      a[k] = p.phi;
      extent = std::max(extent, p.extent);
    }
    // The axis inside the projected triangle (or on its edge): every angle.
    const double o0 = x[0] * y[1] - x[1] * y[0], o1 = x[1] * y[2] - x[2] * y[1],
                 o2 = x[2] * y[0] - x[0] * y[2];
    if ((o0 >= 0 && o1 >= 0 && o2 >= 0) || (o0 <= 0 && o1 <= 0 && o2 <= 0)) return {};
    // Rounding (of the float corners, the frame, the segment) and the segment test's slack at
    // triangle edges move a crossing by about 1e-7 x extent, so its angle by that over the
    // triangle's distance to the axis in projection (its nearest edge's), and its distance to
    // the axis by that.
    double near = std::numeric_limits<double>::max();
    for (int k = 0; k < 3; ++k) {
      const int j = (k + 1) % 3;
      const double ex = x[j] - x[k], ey = y[j] - y[k];
      const double length2 = ex * ex + ey * ey;
      const double s = length2 > 0 ? std::clamp(-(x[k] * ex + y[k] * ey) / length2, 0.0, 1.0) : 0.0;
      near = std::min(near, radius(x[k] + s * ex, y[k] + s * ey));
    }
    const double slack = 1e-6 * (extent + line_.length);
    Around out;
    out.reach = std::max(0.0, near - slack);
    const double pad = 1e-9 + slack / std::max(near, 1e-300);
    if (!(pad < 0.5)) return out;
    std::sort(a, a + 3);
    // The arc holding the three directions is the circle less its widest gap.
    const double gaps[3] = {a[1] - a[0], a[2] - a[1], a[0] + 2 * std::numbers::pi - a[2]};
    const int widest =
        gaps[0] >= gaps[1] ? (gaps[0] >= gaps[2] ? 0 : 2) : (gaps[1] >= gaps[2] ? 1 : 2);
    double lo = widest == 0 ? a[1] : widest == 1 ? a[2] : a[0];
    double hi = widest == 0   ? a[0] + 2 * std::numbers::pi
                : widest == 1 ? a[1] + 2 * std::numbers::pi
                              : a[2];
    if (hi - lo + 2 * pad >= 2 * std::numbers::pi) return out;
    out.angles = std::pair{lo - pad, hi + pad};
    return out;
  }

  /// Tests triangle f against the vertices of the cells its t and angular ranges cover, that
  /// lie farther from the axis than it (a segment from the axis to a nearer vertex stays
  /// nearer); marks[k] for slot k.
  void test_face(std::uint32_t f, std::vector<char>& marks) const {
    const std::uint32_t* corner = triangles_.data() + 3 * std::size_t{f};
    const auto [t_min, t_max] = padded_t_range(corner, t_);
    if (t_max < t_lo_ || t_min > t_hi_) return;
    const long row_lo = row_of(t_min), row_hi = row_of(t_max);
    const Around place = around(corner);
    const auto& range = place.angles;
    std::optional<PreparedTriangle> prepared;
    // Column spans [c0, c1] with their angles [lo, hi] (one, or two when the range wraps past
    // pi; every angle when the triangle may surround the axis).
    struct Span {
      long first = 0, last = -1;
      double lo = -std::numbers::pi, hi = std::numbers::pi;
    };
    Span spans[2];
    spans[0].last = columns_ - 1;
    if (range) {
      auto [lo, hi] = *range;
      if (lo < -std::numbers::pi) {
        lo += 2 * std::numbers::pi;
        hi += 2 * std::numbers::pi;
      }
      spans[0] = {column_of(lo), column_of(std::min(hi, std::numbers::pi)), lo, hi};
      if (hi > std::numbers::pi) {
        spans[1] = {0, column_of(hi - 2 * std::numbers::pi), -std::numbers::pi,
                    hi - 2 * std::numbers::pi};
      }
    }
    for (long row = row_lo; row <= row_hi; ++row) {
      for (const Span& span : spans) {
        if (span.first > span.last) continue;
        const std::size_t first = static_cast<std::size_t>(row * columns_ + span.first);
        const std::size_t last = static_cast<std::size_t>(row * columns_ + span.last);
        for (std::uint32_t k = offsets_[first]; k < offsets_[last + 1]; ++k) {
          const Slot& slot = slots_[k];
          if (slot.t < t_min || slot.t > t_max || slot.phi < span.lo || slot.phi > span.hi ||
              slot.r < place.reach) {
            continue;
          }
          const std::uint32_t v = slot.vertex;
          if (v == corner[0] || v == corner[1] || v == corner[2]) continue;  // its own triangle
          std::atomic_ref<char> mark(marks[k]);
          if (mark.load(std::memory_order_relaxed)) continue;
          const Segment segment = candidate_segment(positions_, line_, slot.t, v);
          if (!prepared) prepared.emplace(positions_, triangles_, f);
          if (prepared->crosses(segment.foot, segment.d, v)) {
            mark.store(1, std::memory_order_relaxed);
          }
        }
      }
    }
  }

  const float* positions_;
  const std::vector<std::uint32_t>& triangles_;
  const AxisLine& line_;
  const std::vector<double>& t_;
  Vec3d e1_{}, e2_{};
  std::vector<Planar> planar_;  ///< per vertex of the mesh
  double t_lo_ = 0, t_hi_ = 0;
  long rows_ = 1, columns_ = 1;
  /// A tested vertex in its cell, with what the triangles filter on: t, its angle and its
  /// distance about the axis.
  struct Slot {
    double t, phi, r;
    std::uint32_t vertex;
  };
  std::vector<std::uint32_t> offsets_;
  std::vector<Slot> slots_;
};

/// Which candidates need the visibility test (the others are decided by their normal or by
/// lying on the axis), split by the kind of their segment.
struct VisibilityWork {
  std::vector<char> seen;              ///< per candidate: 1 decided seen, 0 otherwise
  std::vector<std::uint32_t> radial;   ///< candidate indices, foot their projection
  std::vector<std::uint32_t> clamped;  ///< candidate indices, foot at an axis end
};

VisibilityWork visibility_work(const float* positions, const AxisLine& line,
                               const std::vector<double>& t, const Candidates& candidates,
                               const std::vector<Vec3d>& normal) {
  VisibilityWork work;
  work.seen.assign(candidates.vertices.size(), 0);
  for (std::size_t i = 0; i < candidates.vertices.size(); ++i) {
    const std::uint32_t v = candidates.vertices[i];
    const Segment segment = candidate_segment(positions, line, t[v], v);
    if (norm(segment.d) <= 1e-9 * line.length) {
      work.seen[i] = 1;  // on the axis itself
    } else if (dot(segment.d, normal[i]) > 0) {
      const bool radial = t[v] >= foot_margin && t[v] <= 1 - foot_margin;
      (radial ? work.radial : work.clamped).push_back(static_cast<std::uint32_t>(i));
    }
  }
  return work;
}

/// The faces whose t range (padded_t_range) meets [lo, hi].
std::vector<std::uint32_t> faces_in_slab(const std::vector<std::uint32_t>& triangles,
                                         const std::vector<std::uint32_t>& faces,
                                         const std::vector<double>& t, double lo, double hi) {
  std::vector<std::uint32_t> out;
  for (const std::uint32_t f : faces) {
    const auto [t_min, t_max] = padded_t_range(triangles.data() + 3 * std::size_t{f}, t);
    if (t_max >= lo && t_min <= hi) out.push_back(f);
  }
  return out;
}

/// Step 2: which candidates are seen from their foot on the axis (1) and which not (0): the
/// vertex's normal faces the foot and the segment foot -> vertex crosses none of `faces` (the
/// triangles reaching t >= min(lower, 1)). Segments at right angles to the axis go through
/// RadialVisibility; those from a clamped foot (t near or past an axis end) walk a grid of
/// the triangles that reach the slab of t they lie in.
std::vector<char> seen_candidates(const float* positions,
                                  const std::vector<std::uint32_t>& triangles,
                                  const std::vector<std::uint32_t>& faces, const AxisLine& line,
                                  const std::vector<double>& t, const Candidates& candidates,
                                  const std::vector<Vec3d>& normal) {
  VisibilityWork work = visibility_work(positions, line, t, candidates, normal);
  std::vector<char> blocked(t.size(), 0);
  if (!work.radial.empty()) {
    std::vector<std::uint32_t> tested;
    tested.reserve(work.radial.size());
    for (const std::uint32_t i : work.radial) tested.push_back(candidates.vertices[i]);
    const RadialVisibility radial(positions, triangles, line, t, tested);
    radial.mark_blocked(faces, blocked);
    for (const std::uint32_t i : work.radial) work.seen[i] = !blocked[candidates.vertices[i]];
  }
  // A clamped segment runs between its foot's t and its vertex's: only triangles reaching that
  // slab of t can cross it. The two axis ends, each with a grid of its own slab's triangles.
  for (const bool low_end : {true, false}) {
    std::vector<std::uint32_t> clamped;
    double lo = std::numeric_limits<double>::max(), hi = std::numeric_limits<double>::lowest();
    for (const std::uint32_t i : work.clamped) {
      const double tv = t[candidates.vertices[i]];
      if ((tv < foot_margin) != low_end) continue;
      clamped.push_back(i);
      const double foot = std::clamp(tv, foot_margin, 1 - foot_margin);
      lo = std::min({lo, tv, foot});
      hi = std::max({hi, tv, foot});
    }
    if (clamped.empty()) continue;
    const TriangleGrid grid(positions, triangles, faces_in_slab(triangles, faces, t, lo, hi));
    tbb::parallel_for(tbb::blocked_range<std::size_t>(0, clamped.size(), 256),
                      [&](const tbb::blocked_range<std::size_t>& r) {
                        for (std::size_t k = r.begin(); k < r.end(); ++k) {
                          const std::uint32_t i = clamped[k];
                          const std::uint32_t v = candidates.vertices[i];
                          const Segment segment = candidate_segment(positions, line, t[v], v);
                          work.seen[i] = !grid.blocked(segment.foot, vertex_at(positions, v), v);
                        }
                      });
  }
  return work.seen;
}

/// The automatic falloff width: the mean distance to the axis of the seen vertices between the
/// axis ends (of all seen vertices if none is between them; 0 if none is seen).
double automatic_falloff(const float* positions, const AxisLine& line, const std::vector<double>& t,
                         const Candidates& candidates, const std::vector<char>& seen) {
  double sum = 0, sum_all = 0;
  std::size_t count = 0, count_all = 0;
  for (std::size_t i = 0; i < candidates.vertices.size(); ++i) {
    if (!seen[i]) continue;
    const std::uint32_t v = candidates.vertices[i];
    const Vec3d w = sub(vertex_at(positions, v), line.from);
    const double s = dot(w, line.u);
    const double r = std::sqrt(std::max(0.0, dot(w, w) - s * s));
    sum_all += r;
    ++count_all;
    if (t[v] >= 0 && t[v] <= 1) {
      sum += r;
      ++count;
    }
  }
  return count > 0 ? sum / count : count_all > 0 ? sum_all / count_all : 0;
}

/// True when vertex n shares a triangle of `inc` with a vertex of weight 1.
bool touches_full(const std::vector<std::uint32_t>& triangles, const Incidence& inc,
                  const std::vector<double>& weight, std::uint32_t n) {
  for (std::uint32_t j = inc.offsets[n]; j < inc.offsets[n + 1]; ++j) {
    const std::uint32_t* c = triangles.data() + 3 * std::size_t{inc.faces[j]};
    if (weight[c[0]] == 1 || weight[c[1]] == 1 || weight[c[2]] == 1) return true;
  }
  return false;
}

/// Step 3: gives weight 1 the candidates with t > 1 joined by edges to a weight-1 vertex
/// through such candidates: those touching a weight-1 vertex, then breadth first
/// through the others (only candidates past `to` are looked at, not every weight-1 vertex).
void join_past_to(const std::vector<std::uint32_t>& triangles, const Incidence& inc,
                  const std::vector<double>& t, const Candidates& candidates,
                  std::vector<double>& weight) {
  auto joins = [&](std::uint32_t n) { return weight[n] == 0 && t[n] > 1; };
  std::vector<std::uint32_t> reached;
  for (const std::uint32_t n : candidates.vertices) {
    if (joins(n) && touches_full(triangles, inc, weight, n)) reached.push_back(n);
  }
  for (const std::uint32_t n : reached) weight[n] = 1;
  for (std::size_t head = 0; head < reached.size(); ++head) {
    const std::uint32_t v = reached[head];
    for (std::uint32_t j = inc.offsets[v]; j < inc.offsets[v + 1]; ++j) {
      const std::uint32_t* c = triangles.data() + 3 * std::size_t{inc.faces[j]};
      for (int k = 0; k < 3; ++k) {
        const std::uint32_t n = c[k];
        if (joins(n) && candidates.local[n] != no_index) {
          weight[n] = 1;
          reached.push_back(n);
        }
      }
    }
  }
}

/// Step 4, the band: the geodesic distance along edges from the weight-1 vertices, up to
/// `falloff` (> 0), over vertices that pass the masks; sets their weight to 1 -
/// smoothstep(g / falloff). The vertices next to a weight-1 vertex start at their shortest edge
/// to one (found in parallel, over the vertices that are not weight 1 only).
/// The distances are found by a bucketed label-correcting pass (buckets falloff / 256 wide,
/// taken in increasing order, a vertex taken again when its distance drops while its bucket is
/// open). Any relaxation order run to its end gives what Dijkstra gives, bit for bit: a label
/// is always some path's sum, added edge by edge from its seed, and since rounded addition of a
/// length >= 0 is monotone and never decreases, the least such sum over the paths is the one
/// fixed point both reach (a path over `falloff` is cut at the same prefix in both).
void falloff_band(const float* positions, const std::vector<std::uint32_t>& triangles,
                  const Incidence& inc, const std::vector<char>& pass, double falloff,
                  std::vector<double>& weight) {
  const std::size_t vertex_count = weight.size();
  constexpr double unreached = std::numeric_limits<double>::infinity();
  std::vector<double> dist(vertex_count, unreached);
  tbb::parallel_for(tbb::blocked_range<std::size_t>(0, vertex_count, 16384),
                    [&](const tbb::blocked_range<std::size_t>& range) {
                      for (std::size_t n = range.begin(); n != range.end(); ++n) {
                        if (weight[n] == 1 || inc.offsets[n] == inc.offsets[n + 1] ||
                            !passes_masks(pass, static_cast<std::uint32_t>(n))) {
                          continue;
                        }
                        const Vec3d q = vertex_at(positions, n);
                        double best = unreached;
                        for (std::uint32_t j = inc.offsets[n]; j < inc.offsets[n + 1]; ++j) {
                          const std::uint32_t* c = triangles.data() + 3 * std::size_t{inc.faces[j]};
                          for (int k = 0; k < 3; ++k) {
                            if (weight[c[k]] != 1) continue;
                            best = std::min(best, norm(sub(q, vertex_at(positions, c[k]))));
                          }
                        }
                        if (best < falloff) dist[n] = best;
                      }
                    });
  constexpr std::size_t bucket_count = 256;
  auto bucket_of = [&](double d) {  // d in [0, falloff): d / falloff in [0, 1]
    return std::min(static_cast<std::size_t>(d / falloff * bucket_count), bucket_count - 1);
  };
  std::vector<std::vector<std::uint32_t>> buckets(bucket_count);
  std::vector<std::uint32_t> band;
  for (std::size_t n = 0; n < vertex_count; ++n) {
    if (dist[n] == unreached) continue;
    buckets[bucket_of(dist[n])].push_back(static_cast<std::uint32_t>(n));
    band.push_back(static_cast<std::uint32_t>(n));
  }
  // done[v]: the distance v's neighbours were last relaxed from (unreached: never).
  std::vector<double> done(vertex_count, unreached);
  for (std::size_t b = 0; b < bucket_count; ++b) {
    std::vector<std::uint32_t>& open = buckets[b];
    for (std::size_t head = 0; head < open.size(); ++head) {
      const std::uint32_t v = open[head];
      const double g = dist[v];
      if (g == done[v]) continue;  // taken already at this distance
      done[v] = g;
      const Vec3d p = vertex_at(positions, v);
      for (std::uint32_t j = inc.offsets[v]; j < inc.offsets[v + 1]; ++j) {
        const std::uint32_t* c = triangles.data() + 3 * std::size_t{inc.faces[j]};
        for (int k = 0; k < 3; ++k) {
          const std::uint32_t n = c[k];
          if (weight[n] == 1 || !passes_masks(pass, n)) continue;
          const double d = g + norm(sub(vertex_at(positions, n), p));
          if (d < dist[n] && d < falloff) {
            if (dist[n] == unreached) band.push_back(n);
            dist[n] = d;
            buckets[bucket_of(d)].push_back(n);
          }
        }
      }
    }
    std::vector<std::uint32_t>().swap(open);
  }
  for (const std::uint32_t v : band) weight[v] = 1 - smoothstep(dist[v] / falloff);
}

/// The region: the vertices of weight > 0 (weight 1, and the band's), ascending.
TwistRegion collect_region(const std::vector<double>& t, const std::vector<double>& weight) {
  TwistRegion region;
  for (std::size_t v = 0; v < weight.size(); ++v) {
    if (weight[v] > 0) region.vertices.push_back(static_cast<std::uint32_t>(v));
  }
  region.t.reserve(region.vertices.size());
  region.weight.reserve(region.vertices.size());
  for (const std::uint32_t v : region.vertices) {
    region.t.push_back(t[v]);
    region.weight.push_back(weight[v]);
  }
  return region;
}

/// The automatic mode's rule (TwistRegionMode::automatic, steps 1-4), stage by stage.
TwistRegion automatic_region(const float* positions, std::size_t vertex_count,
                             const std::vector<std::uint32_t>& triangles, const TwistAxis& axis,
                             const TwistRegionOptions& o, const std::vector<char>& pass) {
  const AxisLine line = axis_line(axis);
  const std::vector<double> t = axis_parameters(positions, vertex_count, line);
  // Every segment foot -> candidate lies in t >= min(lower, 1); only triangles reaching into
  // that half-space can block one.
  const double t_cut = std::min(o.lower_limit, 1.0);
  const std::vector<std::uint32_t> candidate_faces = faces_reaching(triangles, t, t_cut);
  const Candidates candidates = find_candidates(triangles, candidate_faces, t, o.lower_limit, pass);
  if (candidates.vertices.empty()) return {};
  const std::vector<Vec3d> normal =
      candidate_normals(positions, triangles, candidate_faces, candidates);
  const std::vector<char> seen =
      seen_candidates(positions, triangles, candidate_faces, line, t, candidates, normal);
  const double falloff =
      o.falloff >= 0 ? o.falloff : automatic_falloff(positions, line, t, candidates, seen);
  // Weight 1: seen, plus the part past `to` joined to them through candidates with t > 1.
  std::vector<double> weight(vertex_count, 0.0);
  bool any_seen = false;
  for (std::size_t i = 0; i < candidates.vertices.size(); ++i) {
    if (seen[i]) {
      weight[candidates.vertices[i]] = 1;
      any_seen = true;
    }
  }
  if (!any_seen) return {};
  // A geodesic distance >= the distance along the axis: the band lies in t >= t_cut - margin.
  const Incidence inc = incidence(
      triangles, faces_reaching(triangles, t, t_cut - falloff / line.length), vertex_count);
  join_past_to(triangles, inc, t, candidates, weight);
  if (falloff > 0) falloff_band(positions, triangles, inc, pass, falloff, weight);
  return collect_region(t, weight);
}

/// The angle profile of apply_twist in a form the per-frame loop inlines: theta(t) = start +
/// span * x(t), x = t (paper mode) or clamp((t - lower) * scale, 0, 1), smoothstepped or not.
enum class Ramp { unclamped, linear, smooth };

/// mask ? a : b for a mask of all ones or all zeros, as bit operations the vectoriser keeps.
inline double select(std::uint64_t mask, double a, double b) {
  return std::bit_cast<double>((std::bit_cast<std::uint64_t>(a) & mask) |
                               (std::bit_cast<std::uint64_t>(b) & ~mask));
}

template <Ramp ramp>
double ramp_value(double t, double lower, double scale) {
  if constexpr (ramp == Ramp::unclamped) {
    return t;
  } else {
    // clamp(x, 0, 1) as integer operations on the bits (compare-and-select or min/max on
    // doubles would keep the loop from vectorising): a set sign bit gives 0, and for x >= 0
    // the bits order like the values, so bits(1) - bits(x) < 0 means x > 1.
    const std::uint64_t bits = std::bit_cast<std::uint64_t>((t - lower) * scale);
    const std::uint64_t positive = bits & ((bits >> 63) - 1);
    const std::uint64_t one = std::bit_cast<std::uint64_t>(1.0);
    const double x = select(0 - ((one - positive) >> 63), 1.0, std::bit_cast<double>(positive));
    if constexpr (ramp == Ramp::smooth) return smoothstep(x);
    return x;
  }
}

/// sin and cos in double without a libm call, branch-free so the loop vectorises: theta = k
/// pi/2 + r with |r| <= pi/4 (Cody-Waite reduction, k pio2_1 exact for |k| < 2^20), then
/// polynomials in r^2 interpolated at Chebyshev nodes on [-pi/4, pi/4] (largest error 1.4e-11
/// for sin, 9e-13 for cos: far below the 6e-8 relative rounding of the float output) and the
/// quadrant k mod 4 by bit selects. Valid for |theta| < big_angle (reduction error below
/// 1e-15 there); the caller sends larger angles to std::sin/std::cos.
constexpr double big_angle = 1e5;

inline void sincos_reduced(double theta, double& s, double& c) {
  constexpr double two_over_pi = 6.36619772367581382433e-01;
  constexpr double pio2_1 = 1.57079632673412561417e+00;   // the first 33 bits of pi/2
  constexpr double pio2_1t = 6.07710050650619224932e-11;  // pi/2 - pio2_1
  constexpr double round_magic = 6755399441055744.0;      // 1.5 * 2^52: rounds to an integer
  const double shifted = theta * two_over_pi + round_magic;
  const double k = shifted - round_magic;
  // The low bits of `shifted` hold k in two's complement, so bits & 3 = k mod 4.
  const std::uint64_t quadrant = std::bit_cast<std::uint64_t>(shifted) & 3;
  const double r = (theta - k * pio2_1) - k * pio2_1t;
  const double z = r * r;
  const double sr =
      r + r * z *
              (-0.1666666666385576 + z * (0.008333331874756465 + z * (-0.00019840086748061026 +
                                                                      z * 2.724992684987475e-06)));
  const double cr =
      1 - 0.5 * z +
      z * z *
          (0.041666666664441944 + z * (-0.0013888887683388767 +
                                       z * (2.4800603483121483e-05 + z * -2.730121747388183e-07)));
  // Quadrant q: sin = (sr, cr, -sr, -cr)[q], cos = (cr, -sr, -cr, sr)[q].
  const std::uint64_t swap = 0 - (quadrant & 1);
  s = std::bit_cast<double>(std::bit_cast<std::uint64_t>(select(swap, cr, sr)) ^
                            ((quadrant & 2) << 62));
  c = std::bit_cast<double>(std::bit_cast<std::uint64_t>(select(swap, sr, cr)) ^
                            (((quadrant + 1) & 2) << 62));
}

/// What the per-frame loop needs besides the region: the axis as a point on it and a unit
/// direction, and the profile's numbers.
struct TurnSetup {
  Vec3d origin, u;
  double start, span, lower, scale;
};

/// Turns region vertices [begin, end) in blocks: gather the block's positions, turn them in a
/// loop the compiler vectorises (theta, sin/cos and Rodrigues' formula q = p + (cos(theta) - 1)
/// (w - (w.u) u) + sin(theta) u x w, w = p - o, which is section 3.1 steps 4-6 in any
/// orthonormal frame of the axis; theta == 0 gives q = p exactly), then scatter, redoing angles
/// of big_angle or more with std::sin/std::cos.
template <Ramp ramp>
void turn_range(const TwistRegion& region, const TurnSetup& f, const float* source, float* out,
                std::size_t begin, std::size_t end) {
  constexpr std::size_t block = 256;
  const std::uint32_t* ids = region.vertices.data();
  const double* ts = region.t.data();
  const double* ws = region.weight.data();
  const double ox = f.origin[0], oy = f.origin[1], oz = f.origin[2];
  const double ux = f.u[0], uy = f.u[1], uz = f.u[2];
  float px[block], py[block], pz[block];
  float qx[block], qy[block], qz[block];
  double thetas[block], sines[block], cosines[block];
  auto turn = [&](std::size_t j, double s, double c) {
    const double x = px[j], y = py[j], z = pz[j];
    const double wx = x - ox, wy = y - oy, wz = z - oz;
    const double a = wx * ux + wy * uy + wz * uz;
    const double cm1 = c - 1;
    qx[j] = static_cast<float>(x + cm1 * (wx - a * ux) + s * (uy * wz - uz * wy));
    qy[j] = static_cast<float>(y + cm1 * (wy - a * uy) + s * (uz * wx - ux * wz));
    qz[j] = static_cast<float>(z + cm1 * (wz - a * uz) + s * (ux * wy - uy * wx));
  };
  for (std::size_t first = begin; first < end; first += block) {
    const std::size_t n = std::min(block, end - first);
    // Ascending distinct ids: a block is a run of consecutive vertices when its ends say so,
    // and then the gather and scatter below are plain strided copies that vectorise.
    const bool run = ids[first + n - 1] - ids[first] == n - 1;
    const float* run_source = source + 3 * std::size_t{ids[first]};
    float* run_out = out + 3 * std::size_t{ids[first]};
    if (run) {
      for (std::size_t j = 0; j < n; ++j) {
        px[j] = run_source[3 * j];
        py[j] = run_source[3 * j + 1];
        pz[j] = run_source[3 * j + 2];
      }
    } else {
      for (std::size_t j = 0; j < n; ++j) {
        const float* p = source + 3 * std::size_t{ids[first + j]};
        px[j] = p[0];
        py[j] = p[1];
        pz[j] = p[2];
      }
    }
    for (std::size_t j = 0; j < n; ++j) {
      const double theta =
          ws[first + j] * (f.start + f.span * ramp_value<ramp>(ts[first + j], f.lower, f.scale));
      thetas[j] = theta;
      sincos_reduced(theta, sines[j], cosines[j]);
    }
    for (std::size_t j = 0; j < n; ++j) turn(j, sines[j], cosines[j]);
    for (std::size_t j = 0; j < n; ++j) {
      if (!(std::abs(thetas[j]) < big_angle)) {
        turn(j, std::sin(thetas[j]), std::cos(thetas[j]));
      }
    }
    if (run) {
      for (std::size_t j = 0; j < n; ++j) {
        run_out[3 * j] = qx[j];
        run_out[3 * j + 1] = qy[j];
        run_out[3 * j + 2] = qz[j];
      }
    } else {
      for (std::size_t j = 0; j < n; ++j) {
        float* q = out + 3 * std::size_t{ids[first + j]};
        q[0] = qx[j];
        q[1] = qy[j];
        q[2] = qz[j];
      }
    }
  }
}

/// The per-frame loop over the whole region; regions of parallel_from vertices or more are
/// split over threads.
template <Ramp ramp>
void turn_vertices(const TwistRegion& region, const TurnSetup& f, const float* source, float* out) {
  const std::size_t n = region.vertices.size();
  constexpr std::size_t parallel_from = 65536;
  if (n < parallel_from) {
    turn_range<ramp>(region, f, source, out, 0, n);
    return;
  }
  tbb::parallel_for(tbb::blocked_range<std::size_t>(0, n, 32768),
                    [&](const tbb::blocked_range<std::size_t>& r) {
                      turn_range<ramp>(region, f, source, out, r.begin(), r.end());
                    });
}

}  // namespace

bool same_twist_axis(const TwistAxis& a, const TwistAxis& b) {
  return a.from == b.from && a.to == b.to;
}

double twist_profile(const TwistOptions& o, double t) {
  const TwistRegionOptions& r = o.region;
  if (r.mode == TwistRegionMode::paper) return o.start_angle + (o.end_angle - o.start_angle) * t;
  double x = std::clamp((t - r.lower_limit) / (r.upper_limit - r.lower_limit), 0.0, 1.0);
  if (r.smooth_ramp) x = smoothstep(x);
  return o.start_angle + (o.end_angle - o.start_angle) * x;
}

TwistRegion twist_region(const float* positions, std::size_t vertex_count,
                         const std::vector<std::uint32_t>& triangles, const TwistAxis& axis,
                         const TwistRegionOptions& options) {
  axis_line(axis);
  validate_options(options, vertex_count);
  require(vertex_count < no_index, "too many vertices");
  require(triangles.size() % 3 == 0, "triangle indices must come in threes");
  for (const std::uint32_t v : triangles) require(v < vertex_count, "triangle index out of range");
  for (std::size_t i = 0; i < 3 * vertex_count; ++i) {
    require(std::isfinite(positions[i]), "positions must be finite");
  }
  const std::vector<char> pass = mask_flags(positions, vertex_count, options);
  if (options.mode == TwistRegionMode::paper) {
    return paper_region(positions, vertex_count, axis, options, pass);
  }
  return automatic_region(positions, vertex_count, triangles, axis, options, pass);
}

void apply_twist(const TwistRegion& region, const TwistAxis& axis, const TwistOptions& options,
                 const float* source, float* out) {
  const AxisLine line = axis_line(axis);
  const TwistRegionOptions& r = options.region;
  require(std::isfinite(options.start_angle) && std::isfinite(options.end_angle),
          "angles must be finite");
  require(
      std::isfinite(r.lower_limit) && std::isfinite(r.upper_limit) && r.lower_limit < r.upper_limit,
      "limits must be finite with lower_limit below upper_limit");
  require(
      region.t.size() == region.vertices.size() && region.weight.size() == region.vertices.size(),
      "region arrays differ in length");
  TurnSetup setup{line.from,           line.u,
                  options.start_angle, options.end_angle - options.start_angle,
                  r.lower_limit,       1 / (r.upper_limit - r.lower_limit)};
  if (r.mode == TwistRegionMode::paper) {
    // Section 3.1: the local frame's origin is the axis midpoint.
    setup.origin = {(axis.from[0] + axis.to[0]) / 2, (axis.from[1] + axis.to[1]) / 2,
                    (axis.from[2] + axis.to[2]) / 2};
    turn_vertices<Ramp::unclamped>(region, setup, source, out);
  } else if (r.smooth_ramp) {
    turn_vertices<Ramp::smooth>(region, setup, source, out);
  } else {
    turn_vertices<Ramp::linear>(region, setup, source, out);
  }
}

}  // namespace deformd
