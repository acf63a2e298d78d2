#pragma once
// Generated closed, outward-oriented triangle meshes for tests, demos and benchmarks.
// Every generator returns a watertight manifold with vertex normals filled in.

#include <cstddef>

#include "mesh.hpp"

namespace deformd {

/// The paper's square pillar (Fig. 5): [-width/2, width/2]^2 x [0, height], each side a grid of
/// quads split into two triangles; `across` cells along x and y, `along` cells along z.
struct PillarOptions {
  double width = 1.0;
  double height = 4.0;
  int across = 8;  ///< >= 1
  int along = 32;  ///< >= 1
};
Mesh make_square_pillar(const PillarOptions& options = {});

/// Icosphere: an icosahedron split `subdivisions` times, projected onto the sphere.
/// Vertex count 10 * 4^subdivisions + 2.
struct SphereOptions {
  double radius = 1.0;
  int subdivisions = 3;  ///< 0..10
};
Mesh make_sphere(const SphereOptions& options = {});

/// Closed cylinder along z from 0 to height, with flat caps (a centre vertex each).
struct CylinderOptions {
  double radius = 0.5;
  double height = 2.0;
  int segments = 32;  ///< around, >= 3
  int rings = 16;     ///< along, >= 1
};
Mesh make_cylinder(const CylinderOptions& options = {});

/// Torus about the z axis.
struct TorusOptions {
  double major_radius = 1.0;
  double minor_radius = 0.3;
  int major_segments = 48;  ///< >= 3
  int minor_segments = 24;  ///< >= 3
};
Mesh make_torus(const TorusOptions& options = {});

/// Splits every triangle into four at its edge midpoints, `levels` times (vertex count grows
/// about 4x a level; shared edges share their midpoint, so a watertight input stays watertight).
/// Normals are recomputed.
Mesh subdivide_midpoint(const Mesh& mesh, int levels);

/// Subdivides `mesh` until it has at least `min_vertices` vertices.
Mesh subdivide_to(const Mesh& mesh, std::size_t min_vertices);

}  // namespace deformd
