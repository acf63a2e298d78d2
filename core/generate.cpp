#include "generate.hpp"

#include <cmath>
#include <map>
#include <numbers>
#include <stdexcept>
#include <unordered_map>

namespace deformd {
namespace {

void push_vertex(Mesh& mesh, double x, double y, double z) {
  mesh.positions.push_back(static_cast<float>(x));
  mesh.positions.push_back(static_cast<float>(y));
  mesh.positions.push_back(static_cast<float>(z));
}

void push_triangle(Mesh& mesh, std::uint32_t a, std::uint32_t b, std::uint32_t c) {
  mesh.triangles.push_back(a);
  mesh.triangles.push_back(b);
  mesh.triangles.push_back(c);
}

void require(bool ok, const char* what) {
  if (!ok) throw std::invalid_argument(what);
}

}  // namespace

Mesh make_square_pillar(const PillarOptions& o) {
  require(o.across >= 1 && o.along >= 1 && o.width > 0 && o.height > 0,
          "make_square_pillar: sizes must be positive");
  Mesh mesh;
  // Grid points are shared between sides through their integer lattice coordinates.
  std::map<std::array<int, 3>, std::uint32_t> index;
  const int n = o.across, m = o.along;
  auto vid = [&](int ix, int iy, int iz) {
    const auto [it, inserted] = index.try_emplace({ix, iy, iz}, 0);
    if (inserted) {
      it->second = static_cast<std::uint32_t>(mesh.vertex_count());
      push_vertex(mesh, o.width * (static_cast<double>(ix) / n - 0.5),
                  o.width * (static_cast<double>(iy) / n - 0.5), o.height * iz / m);
    }
    return it->second;
  };
  // Each side is a grid from `origin` along du (nu cells) and dv (nv cells) in lattice steps;
  // du x dv points outwards.
  auto grid = [&](std::array<int, 3> origin, std::array<int, 3> du, std::array<int, 3> dv, int nu,
                  int nv) {
    for (int a = 0; a < nu; ++a) {
      for (int b = 0; b < nv; ++b) {
        std::uint32_t q[4];
        const int st[4][2] = {{0, 0}, {1, 0}, {1, 1}, {0, 1}};
        for (int c = 0; c < 4; ++c) {
          const int s = a + st[c][0], t = b + st[c][1];
          q[c] = vid(origin[0] + du[0] * s + dv[0] * t, origin[1] + du[1] * s + dv[1] * t,
                     origin[2] + du[2] * s + dv[2] * t);
        }
        push_triangle(mesh, q[0], q[1], q[2]);
        push_triangle(mesh, q[0], q[2], q[3]);
      }
    }
  };
  grid({0, 0, 0}, {1, 0, 0}, {0, 0, 1}, n, m);   // y = -w/2
  grid({n, 0, 0}, {0, 1, 0}, {0, 0, 1}, n, m);   // x = +w/2
  grid({n, n, 0}, {-1, 0, 0}, {0, 0, 1}, n, m);  // y = +w/2
  grid({0, n, 0}, {0, -1, 0}, {0, 0, 1}, n, m);  // x = -w/2
  grid({0, n, 0}, {1, 0, 0}, {0, -1, 0}, n, n);  // bottom, z = 0
  grid({0, 0, m}, {1, 0, 0}, {0, 1, 0}, n, n);   // top, z = h
  compute_vertex_normals(mesh);
  return mesh;
}

Mesh make_sphere(const SphereOptions& o) {
  require(o.radius > 0 && o.subdivisions >= 0 && o.subdivisions <= 10,
          "make_sphere: radius must be positive and subdivisions in 0..10");
  Mesh mesh;
  const double t = (1.0 + std::sqrt(5.0)) / 2.0;
  const double ico[12][3] = {{-1, t, 0}, {1, t, 0}, {-1, -t, 0}, {1, -t, 0},
                             {0, -1, t}, {0, 1, t}, {0, -1, -t}, {0, 1, -t},
                             {t, 0, -1}, {t, 0, 1}, {-t, 0, -1}, {-t, 0, 1}};
  for (const auto& p : ico) push_vertex(mesh, p[0], p[1], p[2]);
  const std::uint32_t faces[20][3] = {{0, 11, 5}, {0, 5, 1},  {0, 1, 7},   {0, 7, 10}, {0, 10, 11},
                                      {1, 5, 9},  {5, 11, 4}, {11, 10, 2}, {10, 7, 6}, {7, 1, 8},
                                      {3, 9, 4},  {3, 4, 2},  {3, 2, 6},   {3, 6, 8},  {3, 8, 9},
                                      {4, 9, 5},  {2, 4, 11}, {6, 2, 10},  {8, 6, 7},  {9, 8, 1}};
  for (const auto& f : faces) push_triangle(mesh, f[0], f[1], f[2]);
  mesh = subdivide_midpoint(mesh, o.subdivisions);
  for (std::size_t i = 0; i < mesh.vertex_count(); ++i) {
    float* p = &mesh.positions[3 * i];
    const double len = std::sqrt(double(p[0]) * p[0] + double(p[1]) * p[1] + double(p[2]) * p[2]);
    for (int k = 0; k < 3; ++k) p[k] = static_cast<float>(p[k] / len * o.radius);
  }
  compute_vertex_normals(mesh);
  return mesh;
}

Mesh make_cylinder(const CylinderOptions& o) {
  require(o.radius > 0 && o.height > 0 && o.segments >= 3 && o.rings >= 1,
          "make_cylinder: sizes must be positive, segments >= 3");
  Mesh mesh;
  const int s = o.segments, r = o.rings;
  for (int ring = 0; ring <= r; ++ring) {
    for (int k = 0; k < s; ++k) {
      const double a = 2 * std::numbers::pi * k / s;
      push_vertex(mesh, o.radius * std::cos(a), o.radius * std::sin(a), o.height * ring / r);
    }
  }
  auto at = [s](int ring, int k) { return static_cast<std::uint32_t>(ring * s + (k % s)); };
  for (int ring = 0; ring < r; ++ring) {
    for (int k = 0; k < s; ++k) {
      push_triangle(mesh, at(ring, k), at(ring, k + 1), at(ring + 1, k + 1));
      push_triangle(mesh, at(ring, k), at(ring + 1, k + 1), at(ring + 1, k));
    }
  }
  const auto bottom = static_cast<std::uint32_t>(mesh.vertex_count());
  push_vertex(mesh, 0, 0, 0);
  const auto top = bottom + 1;
  push_vertex(mesh, 0, 0, o.height);
  for (int k = 0; k < s; ++k) {
    push_triangle(mesh, bottom, at(0, k + 1), at(0, k));
    push_triangle(mesh, top, at(r, k), at(r, k + 1));
  }
  compute_vertex_normals(mesh);
  return mesh;
}

Mesh make_torus(const TorusOptions& o) {
  require(o.major_radius > o.minor_radius && o.minor_radius > 0 && o.major_segments >= 3 &&
              o.minor_segments >= 3,
          "make_torus: need major_radius > minor_radius > 0 and >= 3 segments");
  Mesh mesh;
  const int n = o.major_segments, m = o.minor_segments;
  for (int i = 0; i < n; ++i) {
    const double u = 2 * std::numbers::pi * i / n;
    for (int j = 0; j < m; ++j) {
      const double v = 2 * std::numbers::pi * j / m;
      const double rr = o.major_radius + o.minor_radius * std::cos(v);
      push_vertex(mesh, rr * std::cos(u), rr * std::sin(u), o.minor_radius * std::sin(v));
    }
  }
  auto at = [n, m](int i, int j) { return static_cast<std::uint32_t>((i % n) * m + (j % m)); };
  for (int i = 0; i < n; ++i) {
    for (int j = 0; j < m; ++j) {
      push_triangle(mesh, at(i, j), at(i + 1, j), at(i + 1, j + 1));
      push_triangle(mesh, at(i, j), at(i + 1, j + 1), at(i, j + 1));
    }
  }
  compute_vertex_normals(mesh);
  return mesh;
}

Mesh subdivide_midpoint(const Mesh& input, int levels) {
  require(levels >= 0, "subdivide_midpoint: levels must be >= 0");
  Mesh mesh = input;
  for (int level = 0; level < levels; ++level) {
    Mesh next;
    next.positions = mesh.positions;
    next.triangles.reserve(mesh.triangles.size() * 4);
    std::unordered_map<std::uint64_t, std::uint32_t> midpoint;
    midpoint.reserve(mesh.triangles.size());
    auto mid = [&](std::uint32_t a, std::uint32_t b) {
      const std::uint64_t key = (std::uint64_t{std::min(a, b)} << 32) | std::max(a, b);
      const auto [it, inserted] = midpoint.try_emplace(key, 0);
      if (inserted) {
        it->second = static_cast<std::uint32_t>(next.vertex_count());
        const float* pa = &mesh.positions[3 * a];
        const float* pb = &mesh.positions[3 * b];
        push_vertex(next, (double(pa[0]) + pb[0]) / 2, (double(pa[1]) + pb[1]) / 2,
                    (double(pa[2]) + pb[2]) / 2);
      }
      return it->second;
    };
    for (std::size_t f = 0; f < mesh.face_count(); ++f) {
      const std::uint32_t a = mesh.triangles[3 * f], b = mesh.triangles[3 * f + 1],
                          c = mesh.triangles[3 * f + 2];
      const std::uint32_t ab = mid(a, b), bc = mid(b, c), ca = mid(c, a);
      push_triangle(next, a, ab, ca);
      push_triangle(next, ab, b, bc);
      push_triangle(next, ca, bc, c);
      push_triangle(next, ab, bc, ca);
    }
    mesh = std::move(next);
  }
  compute_vertex_normals(mesh);
  return mesh;
}

Mesh subdivide_to(const Mesh& input, std::size_t min_vertices) {
  Mesh mesh = input;
  while (mesh.vertex_count() < min_vertices && mesh.face_count() > 0) {
    mesh = subdivide_midpoint(mesh, 1);
  }
  return mesh;
}

}  // namespace deformd
