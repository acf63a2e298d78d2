#include "twist.hpp"

#include <tbb/blocked_range.h>
#include <tbb/parallel_for.h>

#include <algorithm>
#include <cmath>
#include <limits>
#include <numbers>
#include <queue>
#include <stdexcept>
#include <string>
#include <utility>

namespace deformd {
namespace {

constexpr std::uint32_t no_index = std::numeric_limits<std::uint32_t>::max();

Vec3d sub(const Vec3d& a, const Vec3d& b) {
  return {a[0] - b[0], a[1] - b[1], a[2] - b[2]};
}
double dot(const Vec3d& a, const Vec3d& b) {
  return a[0] * b[0] + a[1] * b[1] + a[2] * b[2];
}
Vec3d cross(const Vec3d& a, const Vec3d& b) {
  return {a[1] * b[2] - a[2] * b[1], a[2] * b[0] - a[0] * b[2], a[0] * b[1] - a[1] * b[0]};
}
double norm(const Vec3d& a) {
  return std::sqrt(dot(a, a));
}
Vec3d scaled(const Vec3d& a, double s) {
  return {a[0] * s, a[1] * s, a[2] * s};
}
bool finite(const Vec3d& a) {
  return std::isfinite(a[0]) && std::isfinite(a[1]) && std::isfinite(a[2]);
}
Vec3d point(const float* positions, std::uint32_t v) {
  const float* p = positions + 3 * std::size_t{v};
  return {p[0], p[1], p[2]};
}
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

void validate_options(const TwistOptions& o, std::size_t vertex_count) {
  require(o.mode == TwistRegionMode::automatic || o.mode == TwistRegionMode::paper,
          "unknown region mode");
  require(std::isfinite(o.start_angle) && std::isfinite(o.end_angle), "angles must be finite");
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
                             const TwistOptions& o) {
  if (o.mask_vertices.empty() && !o.mask_sphere) return {};
  std::vector<char> pass(vertex_count, o.mask_vertices.empty() ? 1 : 0);
  for (const std::uint32_t v : o.mask_vertices) pass[v] = 1;
  if (o.mask_sphere) {
    const double r2 = o.mask_sphere->radius * o.mask_sphere->radius;
    for (std::size_t v = 0; v < vertex_count; ++v) {
      const Vec3d d = sub(point(positions, static_cast<std::uint32_t>(v)), o.mask_sphere->centre);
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
  inc.offsets.assign(vertex_count + 1, 0);
  for (const std::uint32_t f : faces) {
    for (int k = 0; k < 3; ++k) ++inc.offsets[triangles[3 * std::size_t{f} + k] + 1];
  }
  for (std::size_t v = 0; v < vertex_count; ++v) inc.offsets[v + 1] += inc.offsets[v];
  inc.faces.resize(inc.offsets.back());
  std::vector<std::uint32_t> fill(inc.offsets.begin(), inc.offsets.end() - 1);
  for (const std::uint32_t f : faces) {
    for (int k = 0; k < 3; ++k) inc.faces[fill[triangles[3 * std::size_t{f} + k]]++] = f;
  }
  return inc;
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
    offsets_.assign(n_cells + 1, 0);
    for (int pass = 0; pass < 2; ++pass) {
      for (const std::uint32_t f : faces) {
        const auto [a, b, c] = corners(f);
        int c0[3], c1[3];
        for (int k = 0; k < 3; ++k) {
          c0[k] = cell_of(std::min({a[k], b[k], c[k]}), k);
          c1[k] = cell_of(std::max({a[k], b[k], c[k]}), k);
        }
        for (int x = c0[0]; x <= c1[0]; ++x) {
          for (int y = c0[1]; y <= c1[1]; ++y) {
            for (int z = c0[2]; z <= c1[2]; ++z) {
              const std::size_t cell = index(x, y, z);
              if (pass == 0) {
                ++offsets_[cell + 1];
              } else {
                cell_faces_[fill_[cell]++] = f;
              }
            }
          }
        }
      }
      if (pass == 0) {
        for (std::size_t i = 0; i < n_cells; ++i) offsets_[i + 1] += offsets_[i];
        cell_faces_.resize(offsets_.back());
        fill_.assign(offsets_.begin(), offsets_.end() - 1);
      }
    }
    fill_ = {};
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
    // Amanatides-Woo walk through the cells from s0 to s1.
    int cell[3], step[3];
    double next[3], delta[3];
    for (int k = 0; k < 3; ++k) {
      const double x = p[k] + d[k] * s0;
      cell[k] = cell_of(x, k);
      if (d[k] > 0) {
        step[k] = 1;
        next[k] = (lo_[k] + (cell[k] + 1) * cell_ - p[k]) / d[k];
        delta[k] = cell_ / d[k];
      } else if (d[k] < 0) {
        step[k] = -1;
        next[k] = (lo_[k] + cell[k] * cell_ - p[k]) / d[k];
        delta[k] = -cell_ / d[k];
      } else {
        step[k] = 0;
        next[k] = std::numeric_limits<double>::infinity();
        delta[k] = std::numeric_limits<double>::infinity();
      }
    }
    for (;;) {
      const std::size_t c = index(cell[0], cell[1], cell[2]);
      for (std::uint32_t i = offsets_[c]; i < offsets_[c + 1]; ++i) {
        if (crosses(p, d, cell_faces_[i], endpoint)) return true;
      }
      const int k = next[0] < next[1] ? (next[0] < next[2] ? 0 : 2) : (next[1] < next[2] ? 1 : 2);
      if (next[k] > s1) return false;
      cell[k] += step[k];
      if (cell[k] < 0 || cell[k] >= count_[k]) return false;
      next[k] += delta[k];
    }
  }

 private:
  std::array<Vec3d, 3> corners(std::uint32_t f) const {
    const std::uint32_t* t = triangles_.data() + 3 * std::size_t{f};
    return {point(positions_, t[0]), point(positions_, t[1]), point(positions_, t[2])};
  }
  int cell_of(double x, int k) const {
    return std::clamp(static_cast<int>(std::floor((x - lo_[k]) / cell_)), 0, count_[k] - 1);
  }
  std::size_t index(int x, int y, int z) const {
    return (std::size_t(z) * count_[1] + y) * count_[0] + x;
  }

  /// Moller-Trumbore, slightly inclusive at triangle edges so that a segment through a shared
  /// edge or vertex is caught by one of the triangles there.
  bool crosses(const Vec3d& p, const Vec3d& d, std::uint32_t f, std::uint32_t endpoint) const {
    const std::uint32_t* t = triangles_.data() + 3 * std::size_t{f};
    if (t[0] == endpoint || t[1] == endpoint || t[2] == endpoint) return false;
    const auto [a, b, c] = corners(f);
    const Vec3d e1 = sub(b, a), e2 = sub(c, a);
    const Vec3d pv = cross(d, e2);
    const double det = dot(e1, pv);
    if (std::abs(det) <= 1e-14 * norm(e1) * norm(e2) * norm(d)) return false;  // parallel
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

  const float* positions_;
  const std::vector<std::uint32_t>& triangles_;
  Vec3d lo_{}, hi_{};
  double cell_ = 1;
  int count_[3] = {1, 1, 1};
  std::vector<std::uint32_t> offsets_, cell_faces_, fill_;
};

TwistRegion paper_region(const float* positions, std::size_t vertex_count, const TwistAxis& axis,
                         const TwistOptions& o, const std::vector<char>& pass) {
  // The same arithmetic, in the same order, as a literal reading of section 3.1.
  const Vec3d la = sub(axis.to, axis.from);
  const double dl = norm(la);
  const Vec3d u = scaled(la, 1 / dl);
  const double d = o.paper_distance;
  const double me = std::max(std::ceil(dl / (d * 0.8)) - 1, 0.0);
  TwistRegion region;
  if (me == 0) return region;
  const double step = dl / (me + 1);
  for (std::size_t i = 0; i < vertex_count; ++i) {
    if (!pass.empty() && !pass[i]) continue;
    const auto v = static_cast<std::uint32_t>(i);
    const Vec3d p = point(positions, v);
    const Vec3d w = sub(p, axis.from);
    const double s = dot(w, u);
    // Influence points k = 1..M_e at s = k * step; only those with |s - k step| <= d can hold
    // the vertex (one extra on each side against rounding).
    const double k_lo = std::max(1.0, std::floor((s - d) / step) - 1);
    const double k_hi = std::min(me, std::ceil((s + d) / step) + 1);
    bool inside = false;
    for (double k = k_lo; k <= k_hi && !inside; ++k) {
      const Vec3d c{axis.from[0] + u[0] * step * k, axis.from[1] + u[1] * step * k,
                    axis.from[2] + u[2] * step * k};
      inside = norm(sub(p, c)) <= d;
    }
    if (!inside) continue;
    region.vertices.push_back(v);
    region.t.push_back(dot(w, la) / (dl * dl));
    region.weight.push_back(1.0);
  }
  return region;
}

TwistRegion automatic_region(const float* positions, std::size_t vertex_count,
                             const std::vector<std::uint32_t>& triangles, const TwistAxis& axis,
                             const TwistOptions& o, const std::vector<char>& pass) {
  const AxisLine line = axis_line(axis);
  auto passes = [&](std::uint32_t v) { return pass.empty() || pass[v] != 0; };
  std::vector<double> t(vertex_count);
  for (std::size_t v = 0; v < vertex_count; ++v) {
    t[v] =
        dot(sub(point(positions, static_cast<std::uint32_t>(v)), line.from), line.u) / line.length;
  }
  // Every segment foot -> candidate lies in t >= min(lower, 1); only triangles reaching into
  // that half-space can block one.
  const double t_cut = std::min(o.lower_limit, 1.0);
  auto faces_reaching = [&](double t_min) {
    std::vector<std::uint32_t> faces;
    for (std::size_t f = 0; 3 * f + 2 < triangles.size(); ++f) {
      const std::uint32_t* c = triangles.data() + 3 * f;
      if (std::max({t[c[0]], t[c[1]], t[c[2]]}) >= t_min) {
        faces.push_back(static_cast<std::uint32_t>(f));
      }
    }
    return faces;
  };
  const std::vector<std::uint32_t> candidate_faces = faces_reaching(t_cut);
  std::vector<std::uint32_t> candidates;
  std::vector<std::uint32_t> local(vertex_count, no_index);
  for (const std::uint32_t f : candidate_faces) {
    for (int k = 0; k < 3; ++k) {
      const std::uint32_t v = triangles[3 * std::size_t{f} + k];
      if (local[v] == no_index && t[v] >= o.lower_limit && passes(v)) {
        local[v] = static_cast<std::uint32_t>(candidates.size());
        candidates.push_back(v);
      }
    }
  }
  TwistRegion region;
  if (candidates.empty()) return region;
  // Area-weighted normals of the candidates (all their triangles are candidate faces).
  std::vector<Vec3d> normal(candidates.size(), Vec3d{0, 0, 0});
  for (const std::uint32_t f : candidate_faces) {
    const std::uint32_t* c = triangles.data() + 3 * std::size_t{f};
    const Vec3d a = point(positions, c[0]);
    const Vec3d n = cross(sub(point(positions, c[1]), a), sub(point(positions, c[2]), a));
    for (int k = 0; k < 3; ++k) {
      const std::uint32_t l = local[c[k]];
      if (l == no_index) continue;
      for (int j = 0; j < 3; ++j) normal[l][j] += n[j];
    }
  }
  const TriangleGrid grid(positions, triangles, candidate_faces);
  // Feet stay a little inside the axis ends, which users often put on the surface (an end cap
  // would otherwise be seen edge-on from a foot in its own plane).
  constexpr double foot_margin = 1e-3;
  std::vector<char> seen(candidates.size(), 0);
  tbb::parallel_for(
      tbb::blocked_range<std::size_t>(0, candidates.size(), 256),
      [&](const tbb::blocked_range<std::size_t>& r) {
        for (std::size_t i = r.begin(); i < r.end(); ++i) {
          const std::uint32_t v = candidates[i];
          const Vec3d q = point(positions, v);
          const double foot_t = std::clamp(t[v], foot_margin, 1 - foot_margin) * line.length;
          const Vec3d foot{line.from[0] + line.u[0] * foot_t, line.from[1] + line.u[1] * foot_t,
                           line.from[2] + line.u[2] * foot_t};
          const Vec3d d = sub(q, foot);
          if (norm(d) <= 1e-9 * line.length) {
            seen[i] = 1;  // on the axis itself
          } else {
            seen[i] = dot(d, normal[i]) > 0 && !grid.blocked(foot, q, v);
          }
        }
      });
  // Falloff width: given, or the mean distance to the axis of the seen vertices between the
  // axis ends (of all seen vertices if none is between them).
  double falloff = o.falloff;
  if (falloff < 0) {
    double sum = 0, sum_all = 0;
    std::size_t count = 0, count_all = 0;
    for (std::size_t i = 0; i < candidates.size(); ++i) {
      if (!seen[i]) continue;
      const std::uint32_t v = candidates[i];
      const Vec3d w = sub(point(positions, v), line.from);
      const double s = dot(w, line.u);
      const double r = std::sqrt(std::max(0.0, dot(w, w) - s * s));
      sum_all += r;
      ++count_all;
      if (t[v] >= 0 && t[v] <= 1) {
        sum += r;
        ++count;
      }
    }
    falloff = count > 0 ? sum / count : count_all > 0 ? sum_all / count_all : 0;
  }
  // Weight 1: seen, plus the part past `to` joined to them through candidates with t > 1.
  std::vector<double> weight(vertex_count, 0.0);
  std::vector<std::uint32_t> queue;
  for (std::size_t i = 0; i < candidates.size(); ++i) {
    if (seen[i]) {
      weight[candidates[i]] = 1;
      queue.push_back(candidates[i]);
    }
  }
  if (queue.empty()) return region;
  // A geodesic distance >= the distance along the axis: the band lies in t >= t_cut - margin.
  const Incidence inc =
      incidence(triangles, faces_reaching(t_cut - falloff / line.length), vertex_count);
  for (std::size_t head = 0; head < queue.size(); ++head) {
    const std::uint32_t v = queue[head];
    for (std::uint32_t j = inc.offsets[v]; j < inc.offsets[v + 1]; ++j) {
      const std::uint32_t* c = triangles.data() + 3 * std::size_t{inc.faces[j]};
      for (int k = 0; k < 3; ++k) {
        const std::uint32_t n = c[k];
        if (weight[n] == 0 && t[n] > 1 && local[n] != no_index) {
          weight[n] = 1;
          queue.push_back(n);
        }
      }
    }
  }
  // The band: Dijkstra along edges from the weight-1 vertices, up to `falloff`.
  std::vector<std::uint32_t> band;
  if (falloff > 0) {
    std::vector<double> dist(vertex_count, std::numeric_limits<double>::infinity());
    using Entry = std::pair<double, std::uint32_t>;
    std::priority_queue<Entry, std::vector<Entry>, std::greater<>> heap;
    auto relax = [&](std::uint32_t from, double base) {
      const Vec3d p = point(positions, from);
      for (std::uint32_t j = inc.offsets[from]; j < inc.offsets[from + 1]; ++j) {
        const std::uint32_t* c = triangles.data() + 3 * std::size_t{inc.faces[j]};
        for (int k = 0; k < 3; ++k) {
          const std::uint32_t n = c[k];
          if (weight[n] == 1 || !passes(n)) continue;
          const double g = base + norm(sub(point(positions, n), p));
          if (g < dist[n] && g < falloff) {
            if (dist[n] == std::numeric_limits<double>::infinity()) band.push_back(n);
            dist[n] = g;
            heap.emplace(g, n);
          }
        }
      }
    };
    for (const std::uint32_t v : queue) relax(v, 0);
    while (!heap.empty()) {
      const auto [g, v] = heap.top();
      heap.pop();
      if (g > dist[v]) continue;
      relax(v, g);
    }
    for (const std::uint32_t v : band) weight[v] = 1 - smoothstep(dist[v] / falloff);
  }
  std::vector<std::uint32_t> members = std::move(queue);
  for (const std::uint32_t v : band) {
    if (weight[v] > 0) members.push_back(v);
  }
  std::sort(members.begin(), members.end());
  region.vertices = std::move(members);
  region.t.reserve(region.vertices.size());
  region.weight.reserve(region.vertices.size());
  for (const std::uint32_t v : region.vertices) {
    region.t.push_back(t[v]);
    region.weight.push_back(weight[v]);
  }
  return region;
}

/// Orthonormal frame of the axis (section 3.1 step 2): A_alpha along the axis, A_beta =
/// A_alpha x h with a helper h never parallel to it (the coordinate axis least aligned with
/// it), A_gamma = A_alpha x A_beta; A_beta x A_gamma = A_alpha, so turning beta towards gamma
/// is the right-hand rule about the axis.
struct AxisFrame {
  Vec3d origin, alpha, beta, gamma;
};

AxisFrame axis_frame(const AxisLine& line, const Vec3d& origin) {
  const Vec3d& u = line.u;
  int least = 0;
  for (int k = 1; k < 3; ++k) {
    if (std::abs(u[k]) < std::abs(u[least])) least = k;
  }
  Vec3d helper{0, 0, 0};
  helper[least] = 1;
  Vec3d beta = cross(u, helper);
  beta = scaled(beta, 1 / norm(beta));
  Vec3d gamma = cross(u, beta);
  gamma = scaled(gamma, 1 / norm(gamma));
  return {origin, u, beta, gamma};
}

/// sin and cos to about 1e-16 without a libm call: theta = k * step + r with a 1024-entry
/// table of sin/cos(k * step) and |r| <= step / 2 ~ 3.1e-3, where Taylor terms to r^7 (sin) and
/// r^6 (cos) leave an error below 1e-21. Angles beyond +-1e4 rad go to std::sin/std::cos.
class SinCosTable {
 public:
  static constexpr int size = 1024;
  SinCosTable() {
    for (int k = 0; k < size; ++k) {
      sin_[k] = std::sin(k * step);
      cos_[k] = std::cos(k * step);
    }
  }
  void operator()(double theta, double& s, double& c) const {
    if (!(std::abs(theta) < 1e4)) {
      s = std::sin(theta);
      c = std::cos(theta);
      return;
    }
    // Round to nearest by the 1.5 * 2^52 trick (std::nearbyint is a libm call on baseline
    // x86-64); exact for |theta / step| < 2^51.
    constexpr double round_magic = 6755399441055744.0;
    const double k = (theta * (1 / step) + round_magic) - round_magic;
    const double r = theta - k * step, r2 = r * r;
    const double sr = r * (1 - r2 / 6 * (1 - r2 / 20 * (1 - r2 / 42)));
    const double cr = 1 - r2 / 2 * (1 - r2 / 12 * (1 - r2 / 30));
    const int i = static_cast<int>(static_cast<long>(k) & (size - 1));
    s = sin_[i] * cr + cos_[i] * sr;
    c = cos_[i] * cr - sin_[i] * sr;
  }

 private:
  static constexpr double step = 2 * std::numbers::pi / size;
  double sin_[size], cos_[size];
};

/// The per-frame loop. `angle(t)` is the profile; everything else is plain arithmetic over the
/// region's arrays (no allocation; big regions split over threads).
template <class Angle>
void turn_vertices(const TwistRegion& region, const AxisFrame& f, Angle angle, const float* source,
                   float* out) {
  static const SinCosTable sincos;
  const std::uint32_t* ids = region.vertices.data();
  const double* ts = region.t.data();
  const double* ws = region.weight.data();
  auto turn = [&](std::size_t begin, std::size_t end) {
    for (std::size_t i = begin; i < end; ++i) {
      const std::size_t v = ids[i];
      const double theta = ws[i] * angle(ts[i]);
      const float* p = source + 3 * v;
      float* q = out + 3 * v;
      if (theta == 0) {  // exactly unmoved (e.g. the falloff band before `from`)
        q[0] = p[0];
        q[1] = p[1];
        q[2] = p[2];
        continue;
      }
      double s, c;
      sincos(theta, s, c);
      const double w0 = p[0] - f.origin[0], w1 = p[1] - f.origin[1], w2 = p[2] - f.origin[2];
      const double a = w0 * f.alpha[0] + w1 * f.alpha[1] + w2 * f.alpha[2];
      const double b = w0 * f.beta[0] + w1 * f.beta[1] + w2 * f.beta[2];
      const double g = w0 * f.gamma[0] + w1 * f.gamma[1] + w2 * f.gamma[2];
      const double b2 = b * c - g * s, g2 = b * s + g * c;
      for (int k = 0; k < 3; ++k) {
        q[k] = static_cast<float>(f.origin[k] + a * f.alpha[k] + b2 * f.beta[k] + g2 * f.gamma[k]);
      }
    }
  };
  constexpr std::size_t parallel_from = 32768;
  if (region.vertices.size() < parallel_from) {
    turn(0, region.vertices.size());
  } else {
    tbb::parallel_for(tbb::blocked_range<std::size_t>(0, region.vertices.size(), 16384),
                      [&](const tbb::blocked_range<std::size_t>& r) { turn(r.begin(), r.end()); });
  }
}

}  // namespace

double twist_profile(const TwistOptions& o, double t) {
  if (o.mode == TwistRegionMode::paper) return o.start_angle + (o.end_angle - o.start_angle) * t;
  double x = std::clamp((t - o.lower_limit) / (o.upper_limit - o.lower_limit), 0.0, 1.0);
  if (o.smooth_ramp) x = smoothstep(x);
  return o.start_angle + (o.end_angle - o.start_angle) * x;
}

TwistRegion twist_region(const float* positions, std::size_t vertex_count,
                         const std::vector<std::uint32_t>& triangles, const TwistAxis& axis,
                         const TwistOptions& options) {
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
  require(std::isfinite(options.start_angle) && std::isfinite(options.end_angle),
          "angles must be finite");
  require(std::isfinite(options.lower_limit) && std::isfinite(options.upper_limit) &&
              options.lower_limit < options.upper_limit,
          "limits must be finite with lower_limit below upper_limit");
  require(
      region.t.size() == region.vertices.size() && region.weight.size() == region.vertices.size(),
      "region arrays differ in length");
  if (options.mode == TwistRegionMode::paper) {
    // Section 3.1: the local frame's origin is the axis midpoint.
    const Vec3d mid{(axis.from[0] + axis.to[0]) / 2, (axis.from[1] + axis.to[1]) / 2,
                    (axis.from[2] + axis.to[2]) / 2};
    const double start = options.start_angle, span = options.end_angle - options.start_angle;
    turn_vertices(
        region, axis_frame(line, mid), [=](double t) { return start + span * t; }, source, out);
    return;
  }
  const double start = options.start_angle, span = options.end_angle - options.start_angle;
  const double lower = options.lower_limit, scale = 1 / (options.upper_limit - options.lower_limit);
  const AxisFrame frame = axis_frame(line, line.from);
  if (options.smooth_ramp) {
    turn_vertices(
        region, frame,
        [=](double t) {
          return start + span * smoothstep(std::clamp((t - lower) * scale, 0.0, 1.0));
        },
        source, out);
  } else {
    turn_vertices(
        region, frame,
        [=](double t) { return start + span * std::clamp((t - lower) * scale, 0.0, 1.0); }, source,
        out);
  }
}

}  // namespace deformd
