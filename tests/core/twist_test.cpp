#include "core/twist.hpp"

#include <gtest/gtest.h>

#include <algorithm>
#include <cmath>
#include <functional>
#include <limits>
#include <numbers>
#include <queue>
#include <stdexcept>
#include <string>
#include <tuple>
#include <utility>
#include <vector>

#include "core/generate.hpp"
#include "core/mesh_metrics.hpp"
#include "core/vec3.hpp"
#include "test_meshes.hpp"

namespace deformd {
namespace {

constexpr double quarter_turn = std::numbers::pi / 2;

Vec3d vertex(const std::vector<float>& p, std::size_t v) {
  return {p[3 * v], p[3 * v + 1], p[3 * v + 2]};
}

TwistOptions angle_options(double angle) {
  TwistOptions o;
  o.end_angle = angle;
  return o;
}

std::vector<float> twisted(const Mesh& mesh, const TwistAxis& axis, const TwistOptions& o) {
  std::vector<float> out = mesh.positions;
  const TwistRegion region =
      twist_region(mesh.positions.data(), mesh.vertex_count(), mesh.triangles, axis, o.region);
  apply_twist(region, axis, o, mesh.positions.data(), out.data());
  return out;
}

/// Where a vertex sits relative to the axis: t (0 at from, 1 at to), its distance to the axis
/// line, and its offset from the line (for angles).
struct AxisCoords {
  double t;
  double radius;
  Vec3d offset;
};

AxisCoords axis_coords(const TwistAxis& axis, const Vec3d& p) {
  const Vec3d la = sub(axis.to, axis.from);
  const double length = norm(la);
  const Vec3d u{la[0] / length, la[1] / length, la[2] / length};
  const Vec3d w = sub(p, axis.from);
  const double s = dot(w, u);
  const Vec3d off{w[0] - s * u[0], w[1] - s * u[1], w[2] - s * u[2]};
  return {s / length, norm(off), off};
}

/// Signed angle (right-hand rule about from -> to) that takes `before` to `after`.
double turned_angle(const TwistAxis& axis, const Vec3d& before, const Vec3d& after) {
  const Vec3d la = sub(axis.to, axis.from);
  const AxisCoords a = axis_coords(axis, before), b = axis_coords(axis, after);
  return std::atan2(dot(cross(a.offset, b.offset), la) / norm(la), dot(a.offset, b.offset));
}

double angle_difference(double a, double b) {
  return std::abs(std::remainder(a - b, 2 * std::numbers::pi));
}

/// Section 3.1 written out independently of twist.cpp (Rodrigues about the midpoint; the
/// influence points and the inclusive distance test spelled out directly).
std::vector<float> paper_reference(const std::vector<float>& positions, const TwistAxis& axis,
                                   double theta, double d) {
  const Vec3d ps = axis.from, pt = axis.to;
  const Vec3d la = sub(pt, ps);
  const double dl = norm(la);
  const Vec3d u{la[0] / dl, la[1] / dl, la[2] / dl};
  const Vec3d mid{(ps[0] + pt[0]) / 2, (ps[1] + pt[1]) / 2, (ps[2] + pt[2]) / 2};
  const int me = std::max(static_cast<int>(std::ceil(dl / (d * 0.8))) - 1, 0);
  const double step = dl / (me + 1);
  std::vector<Vec3d> influence;
  for (int i = 0; i < me; ++i) {
    influence.push_back({ps[0] + u[0] * step * (i + 1), ps[1] + u[1] * step * (i + 1),
                         ps[2] + u[2] * step * (i + 1)});
  }
  std::vector<float> out = positions;
  for (std::size_t v = 0; v < positions.size() / 3; ++v) {
    const Vec3d p = vertex(positions, v);
    if (std::none_of(influence.begin(), influence.end(),
                     [&](const Vec3d& c) { return norm(sub(p, c)) <= d; })) {
      continue;
    }
    const Vec3d w = sub(p, mid);
    const double alpha = dot(w, la) / (dl * dl);
    const double a = theta * (alpha + 0.5);
    const double s = dot(w, u);
    const Vec3d par{u[0] * s, u[1] * s, u[2] * s};
    const Vec3d perp = sub(w, par);
    const Vec3d cr = cross(u, perp);
    for (int k = 0; k < 3; ++k) {
      out[3 * v + k] =
          static_cast<float>(mid[k] + par[k] + perp[k] * std::cos(a) + cr[k] * std::sin(a));
    }
  }
  return out;
}

double max_coordinate_difference(const std::vector<float>& a, const std::vector<float>& b) {
  double worst = 0;
  for (std::size_t i = 0; i < a.size(); ++i) worst = std::max(worst, double(std::abs(a[i] - b[i])));
  return worst;
}

/// Generalised winding number of a closed mesh about q (1 inside, 0 outside).
double winding_number(const Mesh& mesh, const Vec3d& q) {
  double sum = 0;
  for (std::size_t f = 0; f < mesh.face_count(); ++f) {
    const Vec3d a = sub(vertex(mesh.positions, mesh.triangles[3 * f]), q);
    const Vec3d b = sub(vertex(mesh.positions, mesh.triangles[3 * f + 1]), q);
    const Vec3d c = sub(vertex(mesh.positions, mesh.triangles[3 * f + 2]), q);
    const double la = norm(a), lb = norm(b), lc = norm(c);
    sum += 2 * std::atan2(dot(a, cross(b, c)),
                          la * lb * lc + dot(a, b) * lc + dot(b, c) * la + dot(c, a) * lb);
  }
  return sum / (4 * std::numbers::pi);
}

// ---- paper mode -------------------------------------------------------------------------

TEST(TwistPaper, MatchesSection31OnThePillar) {
  const Mesh pillar = make_square_pillar();
  const TwistAxis axis{{0, 0, 0.5}, {0, 0, 3.5}};
  TwistOptions o = angle_options(quarter_turn);
  o.region.mode = TwistRegionMode::paper;
  o.region.paper_distance = 0.8;
  const std::vector<float> ours = twisted(pillar, axis, o);
  const std::vector<float> reference = paper_reference(pillar.positions, axis, quarter_turn, 0.8);
  EXPECT_LT(max_coordinate_difference(ours, reference), 1e-5);
  EXPECT_NE(max_coordinate_difference(ours, pillar.positions), 0);
}

TEST(TwistPaper, TurnsRegionVerticesBeyondTheAxisEndsLiterally) {
  // d = 1.2 on an axis of length 2: the balls reach past both ends, so region vertices with
  // alpha < -0.5 (turned backwards) and alpha > 0.5 (turned past theta) exist.
  const Mesh pillar = make_square_pillar();
  const TwistAxis axis{{0, 0, 1}, {0, 0, 3}};
  TwistOptions o = angle_options(quarter_turn);
  o.region.mode = TwistRegionMode::paper;
  o.region.paper_distance = 1.2;
  const TwistRegion region = twist_region(pillar.positions.data(), pillar.vertex_count(),
                                          pillar.triangles, axis, o.region);
  EXPECT_TRUE(std::any_of(region.t.begin(), region.t.end(), [](double t) { return t < 0; }));
  EXPECT_TRUE(std::any_of(region.t.begin(), region.t.end(), [](double t) { return t > 1; }));
  const std::vector<float> ours = twisted(pillar, axis, o);
  EXPECT_LT(
      max_coordinate_difference(ours, paper_reference(pillar.positions, axis, quarter_turn, 1.2)),
      1e-5);
}

TEST(TwistPaper, ShortAxisHasNoInfluencePoint) {
  // M_e = ceil(0.5 / 0.64) - 1 = 0: no influence point, so nothing moves (as section 3.1 reads).
  const Mesh pillar = make_square_pillar();
  const TwistAxis axis{{0, 0, 1.75}, {0, 0, 2.25}};
  TwistOptions o = angle_options(quarter_turn);
  o.region.mode = TwistRegionMode::paper;
  o.region.paper_distance = 0.8;
  const TwistRegion region = twist_region(pillar.positions.data(), pillar.vertex_count(),
                                          pillar.triangles, axis, o.region);
  EXPECT_TRUE(region.vertices.empty());
  EXPECT_EQ(twisted(pillar, axis, o), paper_reference(pillar.positions, axis, quarter_turn, 0.8));
}

TEST(TwistPaper, DistanceIsInclusive) {
  // d = 1.25 on an axis of length 4: M_e = 3 influence points at z = 1, 2, 3 (exact in binary).
  Mesh mesh;
  mesh.positions = {1.25f,      0, 2,   // exactly d from (0,0,2)
                    0.75f,      1, 1,   // exactly d from (0,0,1): 0.75^2 + 1 = 1.25^2
                    1.2500001f, 0, 2,   // just outside
                    0,          0, 5};  // past the ends, far away
  mesh.triangles = {0, 1, 2, 0, 2, 3};
  const TwistAxis axis{{0, 0, 0}, {0, 0, 4}};
  TwistOptions o = angle_options(quarter_turn);
  o.region.mode = TwistRegionMode::paper;
  o.region.paper_distance = 1.25;
  const TwistRegion region =
      twist_region(mesh.positions.data(), mesh.vertex_count(), mesh.triangles, axis, o.region);
  EXPECT_EQ(region.vertices, (std::vector<std::uint32_t>{0, 1}));
  EXPECT_LT(max_coordinate_difference(twisted(mesh, axis, o),
                                      paper_reference(mesh.positions, axis, quarter_turn, 1.25)),
            1e-6);
}

TEST(TwistPaper, StartAndEndAngleMapOntoTheLinearProfile) {
  TwistOptions o;
  o.region.mode = TwistRegionMode::paper;
  o.start_angle = 0.25;
  o.end_angle = 1.25;
  EXPECT_DOUBLE_EQ(twist_profile(o, 0.5), 0.75);
  EXPECT_DOUBLE_EQ(twist_profile(o, -0.5), -0.25);  // unclamped beyond the axis ends
  EXPECT_DOUBLE_EQ(twist_profile(o, 2), 2.25);
}

// ---- automatic mode ---------------------------------------------------------------------

class TwistPillarWidth : public ::testing::TestWithParam<double> {};

TEST_P(TwistPillarWidth, EveryVertexTurnsByTheProfileAngle) {
  PillarOptions po;
  po.width = GetParam();
  const Mesh pillar = make_square_pillar(po);
  const TwistAxis axis{{0, 0, 0.5}, {0, 0, 3.5}};
  const std::vector<float> out = twisted(pillar, axis, angle_options(quarter_turn));
  int checked_between = 0, checked_past = 0;
  for (std::size_t v = 0; v < pillar.vertex_count(); ++v) {
    const Vec3d before = vertex(pillar.positions, v), after = vertex(out, v);
    const AxisCoords c = axis_coords(axis, before);
    const AxisCoords c_after = axis_coords(axis, after);
    EXPECT_NEAR(c_after.radius, c.radius, 1e-5) << v;
    EXPECT_NEAR(after[2], before[2], 1e-6) << v;
    if (c.t < 0) {
      EXPECT_EQ(after, before) << "vertex " << v << " before `from` moved";
      continue;
    }
    if (c.radius < 1e-3) continue;  // no angle to measure
    const double expected = quarter_turn * std::min(c.t, 1.0);
    EXPECT_LT(angle_difference(turned_angle(axis, before, after), expected), 1e-6)
        << "vertex " << v << " at t = " << c.t;
    (c.t <= 1 ? checked_between : checked_past)++;
  }
  EXPECT_GT(checked_between, 500);
  EXPECT_GT(checked_past, 50);
}

INSTANTIATE_TEST_SUITE_P(Widths, TwistPillarWidth, ::testing::Values(0.5, 1.0, 3.0));

TEST(TwistAutomatic, PillarRegionHasWeightOneEverywhereFromTheLowerLimitOn) {
  const Mesh pillar = make_square_pillar();
  const TwistAxis axis{{0, 0, 0.5}, {0, 0, 3.5}};
  const TwistRegion region = twist_region(pillar.positions.data(), pillar.vertex_count(),
                                          pillar.triangles, axis, angle_options(1).region);
  std::size_t at_or_past_from = 0;
  for (std::size_t v = 0; v < pillar.vertex_count(); ++v) {
    if (pillar.positions[3 * v + 2] >= 0.5f) ++at_or_past_from;
  }
  std::size_t weight_one = 0;
  for (std::size_t i = 0; i < region.vertices.size(); ++i) {
    EXPECT_GT(region.weight[i], 0);
    EXPECT_LE(region.weight[i], 1);
    if (region.t[i] >= 0) {
      EXPECT_EQ(region.weight[i], 1) << region.vertices[i];
      ++weight_one;
    }
  }
  EXPECT_EQ(weight_one, at_or_past_from);
  EXPECT_TRUE(std::is_sorted(region.vertices.begin(), region.vertices.end()));
}

TEST(TwistAutomatic, PositiveAngleFollowsTheRightHandRule) {
  const Mesh pillar = make_square_pillar();
  const TwistAxis up{{0, 0, 0.5}, {0, 0, 3.5}};
  const TwistAxis down{{0, 0, 3.5}, {0, 0, 0.5}};
  const std::vector<float> out_up = twisted(pillar, up, angle_options(0.3));
  const std::vector<float> out_down = twisted(pillar, down, angle_options(0.3));
  int checked = 0;
  for (std::size_t v = 0; v < pillar.vertex_count(); ++v) {
    const Vec3d p = vertex(pillar.positions, v);
    // On the x = +w/2 side, at the top of the axis: turning about +z moves it towards +y.
    if (p[0] != 0.5 || std::abs(p[1]) > 1e-6 || p[2] != 3.5) continue;
    EXPECT_GT(out_up[3 * v + 1], 0.1);
    ++checked;
  }
  for (std::size_t v = 0; v < pillar.vertex_count(); ++v) {
    const Vec3d p = vertex(pillar.positions, v);
    // Axis from 3.5 down to 0.5 (about -z): at its far end z = 0.5 it moves towards -y.
    if (p[0] != 0.5 || std::abs(p[1]) > 1e-6 || p[2] != 0.5) continue;
    EXPECT_LT(out_down[3 * v + 1], -0.1);
    ++checked;
  }
  EXPECT_EQ(checked, 2);
}

TEST(TwistAutomatic, ZeroAngleIsTheIdentity) {
  const Mesh bunny = test::bunny();
  const TwistAxis axis = test::bunny_ear_axis(bunny);
  EXPECT_EQ(twisted(bunny, axis, angle_options(0)), bunny.positions);
  const Mesh pillar = make_square_pillar();
  TwistOptions paper = angle_options(0);
  paper.region.mode = TwistRegionMode::paper;
  paper.region.paper_distance = 0.8;
  EXPECT_EQ(twisted(pillar, {{0, 0, 0.5}, {0, 0, 3.5}}, paper), pillar.positions);
}

TEST(TwistAutomatic, LimitsRampBetweenAndHoldBeyond) {
  const Mesh pillar = make_square_pillar();
  const TwistAxis axis{{0, 0, 0}, {0, 0, 4}};
  TwistOptions o;
  o.start_angle = 0.2;
  o.end_angle = 1.2;
  o.region.lower_limit = 0.25;
  o.region.upper_limit = 0.75;
  const std::vector<float> out = twisted(pillar, axis, o);
  int checked = 0;
  for (std::size_t v = 0; v < pillar.vertex_count(); ++v) {
    const Vec3d before = vertex(pillar.positions, v), after = vertex(out, v);
    const AxisCoords c = axis_coords(axis, before);
    if (c.t < 0.25 || c.radius < 1e-3) continue;  // below the lower limit: the falloff band
    const double ramp = std::clamp((c.t - 0.25) / 0.5, 0.0, 1.0);
    EXPECT_LT(angle_difference(turned_angle(axis, before, after), 0.2 + ramp), 1e-6) << v;
    ++checked;
  }
  EXPECT_GT(checked, 500);
  // Below the lower limit the start angle fades out over the falloff band: nothing far below
  // moves, and nothing turns by more than the start angle.
  for (std::size_t v = 0; v < pillar.vertex_count(); ++v) {
    const Vec3d before = vertex(pillar.positions, v), after = vertex(out, v);
    const AxisCoords c = axis_coords(axis, before);
    if (c.t >= 0.25 || c.radius < 1e-3) continue;
    EXPECT_LE(std::abs(turned_angle(axis, before, after)), 0.2 + 1e-6);
    if (c.t < 0.25 - 0.75 / 4) {  // over a falloff below
      EXPECT_EQ(after, before) << v;
    }
  }
}

TEST(TwistAutomatic, SmoothRampIsASmoothstep) {
  TwistOptions o;
  o.end_angle = 2;
  o.region.smooth_ramp = true;
  EXPECT_DOUBLE_EQ(twist_profile(o, 0.5), 1);
  EXPECT_DOUBLE_EQ(twist_profile(o, 0.25), 2 * 0.15625);
  EXPECT_DOUBLE_EQ(twist_profile(o, -1), 0);
  EXPECT_DOUBLE_EQ(twist_profile(o, 3), 2);
  o.region.smooth_ramp = false;
  EXPECT_DOUBLE_EQ(twist_profile(o, 0.25), 0.5);
}

TEST(TwistAutomatic, VertexMaskLimitsWhatMoves) {
  const Mesh pillar = make_square_pillar();
  const TwistAxis axis{{0, 0, 0.5}, {0, 0, 3.5}};
  TwistOptions o = angle_options(1);
  for (std::uint32_t v = 0; v < pillar.vertex_count(); v += 3) o.region.mask_vertices.push_back(v);
  const std::vector<float> out = twisted(pillar, axis, o);
  const std::vector<float> full = twisted(pillar, axis, angle_options(1));
  for (std::size_t v = 0; v < pillar.vertex_count(); ++v) {
    if (v % 3 == 0) {
      // Masked-in vertices with t >= 0 are seen from the axis: the same as without a mask.
      if (pillar.positions[3 * v + 2] >= 0.5f) {
        EXPECT_EQ(vertex(out, v), vertex(full, v)) << v;
      }
    } else {
      EXPECT_EQ(vertex(out, v), vertex(pillar.positions, v)) << v;
    }
  }
}

TEST(TwistAutomatic, SphereMaskAndPaperModeIntersect) {
  const Mesh pillar = make_square_pillar();
  const TwistAxis axis{{0, 0, 0.5}, {0, 0, 3.5}};
  for (const TwistRegionMode mode : {TwistRegionMode::automatic, TwistRegionMode::paper}) {
    TwistOptions o = angle_options(1);
    o.region.mode = mode;
    o.region.paper_distance = 0.8;
    o.region.mask_sphere = TwistSphereMask{{0.5, 0, 2}, 0.6};
    const TwistRegion region = twist_region(pillar.positions.data(), pillar.vertex_count(),
                                            pillar.triangles, axis, o.region);
    EXPECT_FALSE(region.vertices.empty());
    const std::vector<float> out = twisted(pillar, axis, o);
    for (std::size_t v = 0; v < pillar.vertex_count(); ++v) {
      const Vec3d p = vertex(pillar.positions, v);
      if (norm(sub(p, {0.5, 0, 2})) > 0.6) {
        EXPECT_EQ(vertex(out, v), p) << v;
      }
    }
  }
}

TEST(TwistAutomatic, AxisOutsideTheMeshGivesAnEmptyRegion) {
  const Mesh pillar = make_square_pillar();
  const TwistAxis beside{{3, 0, 0.5}, {3, 0, 3.5}};
  const TwistRegion region = twist_region(pillar.positions.data(), pillar.vertex_count(),
                                          pillar.triangles, beside, angle_options(1).region);
  EXPECT_TRUE(region.vertices.empty());
  EXPECT_EQ(twisted(pillar, beside, angle_options(1)), pillar.positions);
}

TEST(TwistAutomatic, BunnyEarTwistsTheEarOnly) {
  const Mesh bunny = test::bunny();
  const TwistAxis axis = test::bunny_ear_axis(bunny);
  for (const double s : {0.0, 0.25, 0.5, 0.75, 1.0}) {
    const Vec3d q{axis.from[0] + (axis.to[0] - axis.from[0]) * s,
                  axis.from[1] + (axis.to[1] - axis.from[1]) * s,
                  axis.from[2] + (axis.to[2] - axis.from[2]) * s};
    ASSERT_NEAR(winding_number(bunny, q), 1, 1e-6) << "the ear axis leaves the ear at " << s;
  }
  const TwistRegion region =
      twist_region(bunny.positions.data(), bunny.vertex_count(), bunny.triangles, axis,
                   angle_options(quarter_turn).region);
  std::size_t full = 0;
  for (std::size_t i = 0; i < region.vertices.size(); ++i) full += region.weight[i] == 1;
  EXPECT_GT(full, 40u);
  // The ear is a small part of the bunny: the body below the ear (y < 6) never moves.
  const std::vector<float> out = twisted(bunny, axis, angle_options(quarter_turn));
  for (std::size_t v = 0; v < bunny.vertex_count(); ++v) {
    if (bunny.positions[3 * v + 1] < 6) {
      EXPECT_EQ(vertex(out, v), vertex(bunny.positions, v)) << v;
    }
  }
  // The tip (past `to`) turns by the whole angle (to float storage of coordinates near 10,
  // about 5e-7, over the tip's small distance to the axis).
  std::size_t tip = 0;
  for (std::size_t v = 1; v < bunny.vertex_count(); ++v) {
    if (bunny.positions[3 * v + 1] > bunny.positions[3 * tip + 1]) tip = v;
  }
  EXPECT_LT(angle_difference(turned_angle(axis, vertex(bunny.positions, tip), vertex(out, tip)),
                             quarter_turn),
            1e-4);
}

// ---- the seam: default vs paper ---------------------------------------------------------

struct SeamFigures {
  double stretch, dihedral;
};

SeamFigures seam(const Mesh& mesh, const TwistAxis& axis, const TwistOptions& o) {
  const std::vector<float> out = twisted(mesh, axis, o);
  return {max_edge_stretch(mesh.positions, out, mesh.triangles),
          max_dihedral_change(mesh.positions, out, mesh.triangles)};
}

/// Step 2 by brute force, for an axis whose ends lie beyond the mesh (every t in (0.001,
/// 0.999): every foot is the vertex's projection, every vertex a candidate): a vertex is seen
/// when it lies on the axis, or its area-weighted normal faces away from its foot and no
/// triangle but its own crosses the segment foot -> vertex (the rule's segment test, every
/// triangle tried). With falloff 0 the region is exactly the seen vertices.
std::vector<std::uint32_t> seen_by_brute_force(const Mesh& mesh, const TwistAxis& axis) {
  const Vec3d along = sub(axis.to, axis.from);
  const double length = norm(along);
  const Vec3d u = scaled(along, 1 / length);
  const std::size_t n = mesh.vertex_count(), faces = mesh.face_count();
  const float* positions = mesh.positions.data();
  std::vector<Vec3d> normal(n, Vec3d{0, 0, 0});
  for (std::size_t f = 0; f < faces; ++f) {
    const std::uint32_t* c = &mesh.triangles[3 * f];
    const Vec3d a = vertex_at(positions, c[0]);
    const Vec3d face =
        cross(sub(vertex_at(positions, c[1]), a), sub(vertex_at(positions, c[2]), a));
    for (int k = 0; k < 3; ++k) {
      for (int j = 0; j < 3; ++j) normal[c[k]][j] += face[j];
    }
  }
  auto crosses = [&](const Vec3d& p, const Vec3d& d, std::size_t f, std::uint32_t endpoint) {
    const std::uint32_t* t = &mesh.triangles[3 * f];
    if (t[0] == endpoint || t[1] == endpoint || t[2] == endpoint) return false;
    const Vec3d a = vertex_at(positions, t[0]), b = vertex_at(positions, t[1]),
                c = vertex_at(positions, t[2]);
    const Vec3d e1 = sub(b, a), e2 = sub(c, a);
    const Vec3d pv = cross(d, e2);
    const double det = dot(e1, pv);
    if (det * det <= 1e-28 * dot(e1, e1) * dot(e2, e2) * dot(d, d)) return false;
    const double inv = 1 / det;
    const Vec3d tv = sub(p, a);
    const double bu = dot(tv, pv) * inv;
    if (bu < -1e-9 || bu > 1 + 1e-9) return false;
    const Vec3d qv = cross(tv, e1);
    const double bv = dot(d, qv) * inv;
    if (bv < -1e-9 || bu + bv > 1 + 1e-9) return false;
    const double s = dot(e2, qv) * inv;
    return s >= 0 && s <= 1 - 1e-7;
  };
  std::vector<std::uint32_t> seen;
  for (std::uint32_t v = 0; v < n; ++v) {
    const Vec3d q = vertex_at(positions, v);
    const double t = dot(sub(q, axis.from), u) / length;
    EXPECT_TRUE(t > 0.001 && t < 0.999) << "the axis must run past the mesh";
    const double foot_t = t * length;
    const Vec3d foot{axis.from[0] + u[0] * foot_t, axis.from[1] + u[1] * foot_t,
                     axis.from[2] + u[2] * foot_t};
    const Vec3d d = sub(q, foot);
    bool visible = norm(d) <= 1e-9 * length;
    if (!visible && dot(d, normal[v]) > 0) {
      visible = true;
      for (std::size_t f = 0; f < faces && visible; ++f) visible = !crosses(foot, d, f, v);
    }
    if (visible) seen.push_back(v);
  }
  return seen;
}

TEST(TwistAutomatic, SeenVerticesMatchABruteForceSegmentTest) {
  // Axes through a sphere's poles (triangles around the axis: every angle), off-centre and
  // tilted through the bunny (angles wrapping past pi, several layers of surface).
  const Mesh sphere = make_sphere({.radius = 1.0, .subdivisions = 3});
  const Mesh bunny = test::bunny();
  const Box3 box = bounding_box(bunny);
  const Vec3d c = box.centre();
  const double h = box.max[1] - box.min[1];
  const std::vector<std::pair<const Mesh*, TwistAxis>> cases = {
      {&sphere, {{0, 0, -2}, {0, 0, 2}}},
      {&sphere, {{0.3, -0.2, -2}, {0.1, 0.4, 2}}},
      {&bunny, {{c[0], box.min[1] - h, c[2]}, {c[0], box.max[1] + h, c[2]}}},
      {&bunny,
       {{c[0] - 0.3 * h, box.min[1] - h, c[2] + 0.1 * h},
        {c[0] + 0.2 * h, box.max[1] + h, c[2] - 0.2 * h}}},
      {&bunny, {{box.min[0] - h, c[1], c[2]}, {box.max[0] + h, c[1] + 0.3 * h, c[2]}}},
  };
  TwistRegionOptions hard;
  hard.falloff = 0;
  for (std::size_t k = 0; k < cases.size(); ++k) {
    const auto& [mesh, axis] = cases[k];
    const TwistRegion region =
        twist_region(mesh->positions.data(), mesh->vertex_count(), mesh->triangles, axis, hard);
    const std::vector<std::uint32_t> expected = seen_by_brute_force(*mesh, axis);
    EXPECT_GT(expected.size(), mesh->vertex_count() / 10) << k;
    // The sphere is convex (every vertex seen); the bunny hides part of itself.
    if (mesh == &bunny) {
      EXPECT_LT(expected.size(), mesh->vertex_count() * 9 / 10) << k;
    }
    EXPECT_EQ(region.vertices, expected) << "case " << k;
  }
}

/// Step 4 by a textbook Dijkstra (a binary heap, every edge of the mesh): the region's
/// weight-1 vertices are the sources at distance 0, paths run over the vertices that pass
/// `pass` (all when empty) and end before `falloff`; the band vertex at geodesic distance g
/// gets weight 1 - smoothstep(g / falloff). Returns the whole region this gives: the weight-1
/// vertices and the band's vertices of weight > 0, ascending.
TwistRegion band_by_dijkstra(const Mesh& mesh, const TwistRegion& region, double falloff,
                             const std::vector<char>& pass) {
  const std::size_t n = mesh.vertex_count();
  std::vector<char> full(n, 0);
  for (std::size_t i = 0; i < region.vertices.size(); ++i) {
    if (region.weight[i] == 1) full[region.vertices[i]] = 1;
  }
  const VertexAdjacency adjacency = vertex_adjacency(mesh.triangles, n);
  std::vector<double> dist(n, std::numeric_limits<double>::infinity());
  using Entry = std::pair<double, std::uint32_t>;
  std::priority_queue<Entry, std::vector<Entry>, std::greater<>> heap;
  for (std::uint32_t v = 0; v < n; ++v) {
    if (full[v]) {
      dist[v] = 0;
      heap.emplace(0.0, v);
    }
  }
  while (!heap.empty()) {
    const auto [g, v] = heap.top();
    heap.pop();
    if (g > dist[v]) continue;
    for (std::uint32_t j = adjacency.offsets[v]; j < adjacency.offsets[v + 1]; ++j) {
      const std::uint32_t w = adjacency.neighbours[j];
      if (full[w] || (!pass.empty() && !pass[w])) continue;
      const double d = g + norm(sub(vertex(mesh.positions, w), vertex(mesh.positions, v)));
      if (d < dist[w] && d < falloff) {
        dist[w] = d;
        heap.emplace(d, w);
      }
    }
  }
  TwistRegion expected;
  for (std::uint32_t v = 0; v < n; ++v) {
    double weight = 0;
    if (full[v]) {
      weight = 1;
    } else if (dist[v] < falloff) {
      const double x = dist[v] / falloff;
      weight = 1 - x * x * (3 - 2 * x);
    }
    if (weight <= 0) continue;
    expected.vertices.push_back(v);
    expected.weight.push_back(weight);
  }
  return expected;
}

TEST(TwistAutomatic, FalloffBandIsATextbookDijkstraBitForBit) {
  // The band is found by a bucketed label-correcting pass over the part of the mesh the band
  // can reach; a heap over every edge must give the same distances exactly. A subdivided,
  // jittered bunny (scan-like: neighbours far apart in id order), short and long falloffs (at
  // 20 h a bucket is wider than the edges, so vertices are taken again as their distances
  // drop), limits, an off-centre tilted axis and a sphere mask.
  Mesh scan = subdivide_to(test::bunny(), 7000);
  for (std::size_t i = 0; i < scan.positions.size(); ++i) {
    scan.positions[i] += 1e-3f * static_cast<float>(std::sin(12.9898 * static_cast<double>(i)));
  }
  const Box3 box = bounding_box(scan);
  const Vec3d c = box.centre();
  const double h = box.max[1] - box.min[1];
  const TwistAxis upright{{c[0], box.min[1] - 0.1 * h, c[2]}, {c[0], box.max[1], c[2]}};
  const TwistAxis tilted{{c[0] - 0.2 * h, box.min[1], c[2] + 0.1 * h},
                         {c[0] + 0.1 * h, box.max[1], c[2] - 0.1 * h}};
  struct Case {
    TwistAxis axis;
    TwistRegionOptions options;
  };
  std::vector<Case> cases;
  for (const TwistAxis& axis : {upright, tilted, test::bunny_ear_axis(test::bunny())}) {
    for (const double falloff : {0.05 * h, 0.3 * h, 2.0 * h, 20.0 * h}) {
      Case k{axis, {}};
      k.options.falloff = falloff;
      cases.push_back(k);
    }
  }
  cases.push_back(cases[1]);
  cases.back().options.lower_limit = 0.4;
  cases.back().options.upper_limit = 0.6;
  cases.push_back(cases[5]);
  cases.back().options.mask_sphere = TwistSphereMask{c, 0.4 * h};
  std::size_t band_vertices = 0;
  for (std::size_t k = 0; k < cases.size(); ++k) {
    const TwistRegionOptions& o = cases[k].options;
    const TwistRegion region =
        twist_region(scan.positions.data(), scan.vertex_count(), scan.triangles, cases[k].axis, o);
    std::vector<char> pass;
    if (o.mask_sphere) {
      pass.assign(scan.vertex_count(), 0);
      for (std::size_t v = 0; v < scan.vertex_count(); ++v) {
        const Vec3d d = sub(vertex(scan.positions, v), o.mask_sphere->centre);
        pass[v] = dot(d, d) <= o.mask_sphere->radius * o.mask_sphere->radius;
      }
    }
    const TwistRegion expected = band_by_dijkstra(scan, region, o.falloff, pass);
    ASSERT_FALSE(region.vertices.empty()) << "case " << k;
    EXPECT_EQ(region.vertices, expected.vertices) << "case " << k;
    EXPECT_EQ(region.weight, expected.weight) << "case " << k;
    band_vertices += static_cast<std::size_t>(
        std::count_if(region.weight.begin(), region.weight.end(), [](double w) { return w < 1; }));
  }
  EXPECT_GT(band_vertices, scan.vertex_count());  // the bands are not empty
}

TEST(TwistSeam, DefaultKeepsStretchBelowOneAndAHalfWherePaperModeTears) {
  const Mesh pillar = make_square_pillar();
  const Mesh bunny = test::bunny();
  struct Case {
    const char* name;
    const Mesh& mesh;
    TwistAxis axis;
    double paper_distance;
  };
  // Paper distances: the contract's 0.8 on the pillar; on the ear, about the ear's width, so
  // that the balls hold the ear's cross-section but not its tip (the paper's Fig. 7 problem).
  const Case cases[] = {{"pillar", pillar, {{0, 0, 0.5}, {0, 0, 3.5}}, 0.8},
                        {"bunny ear", bunny, test::bunny_ear_axis(bunny), 0.8}};
  for (const Case& c : cases) {
    const TwistOptions automatic = angle_options(quarter_turn);
    TwistOptions paper = automatic;
    paper.region.mode = TwistRegionMode::paper;
    paper.region.paper_distance = c.paper_distance;
    const SeamFigures a = seam(c.mesh, c.axis, automatic);
    const SeamFigures p = seam(c.mesh, c.axis, paper);
    std::printf(
        "%-10s 90 deg twist: default stretch %.3f dihedral %.3f rad | paper (d=%.2f) "
        "stretch %.3f dihedral %.3f rad\n",
        c.name, a.stretch, a.dihedral, c.paper_distance, p.stretch, p.dihedral);
    EXPECT_LT(a.stretch, 1.5) << c.name;
    EXPECT_GT(p.stretch, 1.5) << c.name;
    EXPECT_LT(a.dihedral, p.dihedral) << c.name;
  }
}

// ---- robustness -------------------------------------------------------------------------

TEST(TwistRobustness, OtherShapesStayFinite) {
  const Mesh torus = make_torus();
  const Mesh sphere = make_sphere();
  const Mesh cylinder = make_cylinder();
  struct Case {
    const Mesh& mesh;
    TwistAxis axis;
  };
  const Case cases[] = {
      {torus, {{1, -0.2, 0}, {1, 0.2, 0}}},             // a chord inside the tube
      {torus, {{0, 0, -1}, {0, 0, 1}}},                 // through the hole: outside the mesh
      {sphere, {{0, 0, -0.5}, {0, 0, 0.5}}},            // through the centre
      {sphere, {{0, 0, -2}, {0, 0, 2}}},                // longer than the sphere, on a vertex line
      {cylinder, {{0, 0, 0}, {0, 0, 2}}},               // end points on the caps' centre vertices
      {cylinder, {{0.1, 0.2, 0.3}, {0.4, -0.1, 1.9}}},  // skew
  };
  for (const Case& c : cases) {
    for (const TwistRegionMode mode : {TwistRegionMode::automatic, TwistRegionMode::paper}) {
      TwistOptions o = angle_options(2.5);
      o.region.mode = mode;
      o.region.paper_distance = 0.3;
      const std::vector<float> out = twisted(c.mesh, c.axis, o);
      for (const float x : out) ASSERT_TRUE(std::isfinite(x));
      EXPECT_TRUE(std::isfinite(max_edge_stretch(c.mesh.positions, out, c.mesh.triangles)));
    }
  }
}

TEST(TwistRobustness, BadInputThrows) {
  const Mesh pillar = make_square_pillar();
  const TwistAxis axis{{0, 0, 0.5}, {0, 0, 3.5}};
  auto region_of = [&](const TwistAxis& a, const TwistOptions& o) {
    return twist_region(pillar.positions.data(), pillar.vertex_count(), pillar.triangles, a,
                        o.region);
  };
  const double nan = std::numeric_limits<double>::quiet_NaN();
  const double inf = std::numeric_limits<double>::infinity();
  EXPECT_THROW(region_of({{1, 2, 3}, {1, 2, 3}}, {}), std::invalid_argument);
  EXPECT_THROW(region_of({{0, nan, 0}, {0, 0, 1}}, {}), std::invalid_argument);
  EXPECT_THROW(region_of({{0, 0, 0}, {0, 0, inf}}, {}), std::invalid_argument);
  TwistOptions o;
  o.region.mode = TwistRegionMode::paper;
  EXPECT_THROW(region_of(axis, o), std::invalid_argument);  // distance 0
  o.region.paper_distance = -1;
  EXPECT_THROW(region_of(axis, o), std::invalid_argument);
  o.region.paper_distance = nan;
  EXPECT_THROW(region_of(axis, o), std::invalid_argument);
  o = {};
  o.region.mode = static_cast<TwistRegionMode>(7);
  EXPECT_THROW(region_of(axis, o), std::invalid_argument);
  o = {};
  o.region.lower_limit = 0.5;
  o.region.upper_limit = 0.5;
  EXPECT_THROW(region_of(axis, o), std::invalid_argument);
  o = {};
  o.region.falloff = nan;
  EXPECT_THROW(region_of(axis, o), std::invalid_argument);
  o = {};
  o.region.mask_vertices = {static_cast<std::uint32_t>(pillar.vertex_count())};
  EXPECT_THROW(region_of(axis, o), std::invalid_argument);
  o = {};
  o.region.mask_sphere = TwistSphereMask{{0, 0, 0}, -1};
  EXPECT_THROW(region_of(axis, o), std::invalid_argument);
  std::vector<float> bad = pillar.positions;
  bad[7] = static_cast<float>(nan);
  EXPECT_THROW(twist_region(bad.data(), pillar.vertex_count(), pillar.triangles, axis, {}),
               std::invalid_argument);
  std::vector<std::uint32_t> bad_triangles = pillar.triangles;
  bad_triangles[4] = static_cast<std::uint32_t>(pillar.vertex_count());
  EXPECT_THROW(
      twist_region(pillar.positions.data(), pillar.vertex_count(), bad_triangles, axis, {}),
      std::invalid_argument);

  const TwistRegion region = region_of(axis, {});
  std::vector<float> out = pillar.positions;
  // The angles are apply_twist's to check (the region does not depend on them).
  for (const double bad_angle : {nan, inf}) {
    o = {};
    o.end_angle = bad_angle;
    EXPECT_THROW(apply_twist(region, axis, o, pillar.positions.data(), out.data()),
                 std::invalid_argument);
    o = {};
    o.start_angle = bad_angle;
    EXPECT_THROW(apply_twist(region, axis, o, pillar.positions.data(), out.data()),
                 std::invalid_argument);
  }
  EXPECT_THROW(apply_twist(region, {{0, 0, 1}, {0, 0, 1}}, {}, pillar.positions.data(), out.data()),
               std::invalid_argument);
  TwistRegion broken = region;
  broken.t.pop_back();
  EXPECT_THROW(apply_twist(broken, axis, {}, pillar.positions.data(), out.data()),
               std::invalid_argument);
  EXPECT_EQ(out, pillar.positions);
}

TEST(TwistAutomatic, ScrubbingReusesTheRegion) {
  // One region, several angles, applied from the same source: each equals a fresh twist.
  const Mesh bunny = test::bunny();
  const TwistAxis axis = test::bunny_ear_axis(bunny);
  const TwistRegion region = twist_region(bunny.positions.data(), bunny.vertex_count(),
                                          bunny.triangles, axis, angle_options(0).region);
  std::vector<float> out = bunny.positions;
  for (const double angle : {0.1, -0.7, 1.3}) {
    apply_twist(region, axis, angle_options(angle), bunny.positions.data(), out.data());
    EXPECT_EQ(out, twisted(bunny, axis, angle_options(angle)));
  }
}

TEST(TwistApply, MatchesRodriguesFormulaAtAnyAngle) {
  // Every region vertex ends where the textbook rotation (libm sin/cos in double) by theta_i =
  // weight_i profile(t_i) puts it, for angles in every quadrant, past the fast sin/cos range
  // and huge; on a region of consecutive ids and on one with gaps (every other vertex masked
  // out), with a tilted axis and a smooth falloff (weights below 1).
  const Mesh pillar = make_square_pillar();
  const TwistAxis axis{{0.05, -0.1, 0.3}, {-0.1, 0.15, 3.6}};
  std::vector<std::uint32_t> every_other;
  for (std::uint32_t v = 0; v < pillar.vertex_count(); v += 2) every_other.push_back(v);
  for (const bool gaps : {false, true}) {
    TwistOptions o;
    o.region.smooth_ramp = gaps;
    o.region.falloff = 0.5;
    if (gaps) o.region.mask_vertices = every_other;
    const TwistRegion region = twist_region(pillar.positions.data(), pillar.vertex_count(),
                                            pillar.triangles, axis, o.region);
    ASSERT_FALSE(region.vertices.empty());
    const Vec3d la = sub(axis.to, axis.from);
    const double length = norm(la);
    const Vec3d u{la[0] / length, la[1] / length, la[2] / length};
    for (const double angle :
         {-7.3, -quarter_turn, 0.3, 2.5, 4.0, 2 * std::numbers::pi + 0.1, 1e4 + 0.5, 3e5, 1e12}) {
      o.end_angle = angle;
      o.start_angle = -0.25 * angle;
      std::vector<float> out = pillar.positions;
      apply_twist(region, axis, o, pillar.positions.data(), out.data());
      double worst = 0;
      for (std::size_t i = 0; i < region.vertices.size(); ++i) {
        const std::uint32_t v = region.vertices[i];
        const Vec3d p = vertex(pillar.positions, v);
        const double theta = region.weight[i] * twist_profile(o, region.t[i]);
        const Vec3d w = sub(p, axis.from);
        const double a = dot(w, u);
        const Vec3d c = cross(u, w);
        for (int k = 0; k < 3; ++k) {
          const double perp = w[k] - a * u[k];
          const double expected =
              axis.from[k] + a * u[k] + perp * std::cos(theta) + c[k] * std::sin(theta);
          worst = std::max(worst, std::abs(out[3 * v + k] - expected));
        }
      }
      // Float output of coordinates up to about 4: a few units in the last place. Huge angles
      // lose accuracy in any double reduction (1e12 has ulp 1.2e-4), so they get more room.
      EXPECT_LT(worst, std::abs(angle) < 1e6 ? 2e-6 : 1e-3) << angle << (gaps ? " gaps" : "");
    }
  }
}

TEST(TwistPaper, InfluencePointsAreBoundedBeforeAnyWork) {
  // A distance tiny against the axis: M_e would pass 2^53 (a double counter stops counting).
  // The refusal is the bound's: its message names the count needed and the limit.
  const Mesh pillar = make_square_pillar();
  for (const auto& [axis, distance, needed] :
       {std::tuple{TwistAxis{{0, 0, 0}, {0, 0, 3}}, 1e-17, "3.75e+17"},
        std::tuple{TwistAxis{{0, 0, 0}, {0, 0, 3}}, 5e-324, "inf"},
        std::tuple{TwistAxis{{0, 0, 0}, {0, 0, 1e15}}, 0.1, "1.25e+16"},
        std::tuple{TwistAxis{{0, 0, 0}, {0, 0, 3}}, 3.0 / (0.8 * 2e6), "2e+06"}}) {
    TwistOptions o = angle_options(quarter_turn);
    o.region.mode = TwistRegionMode::paper;
    o.region.paper_distance = distance;
    try {
      twist_region(pillar.positions.data(), pillar.vertex_count(), pillar.triangles, axis,
                   o.region);
      ADD_FAILURE() << "distance " << distance << " was not refused";
    } catch (const std::length_error& e) {
      const std::string what = e.what();
      EXPECT_NE(what.find(std::string("needs ") + needed + " influence points"), std::string::npos)
          << what;
      EXPECT_NE(what.find("more than " + std::to_string(max_paper_influence_points)),
                std::string::npos)
          << what;
    }
  }
  // Just under the bound is still computed.
  TwistOptions o = angle_options(quarter_turn);
  o.region.mode = TwistRegionMode::paper;
  o.region.paper_distance = 3.0 / (0.8 * 0.9e6);
  EXPECT_NO_THROW(twist_region(pillar.positions.data(), pillar.vertex_count(), pillar.triangles,
                               TwistAxis{{0, 0, 0}, {0, 0, 3}}, o.region));
}

}  // namespace
}  // namespace deformd
