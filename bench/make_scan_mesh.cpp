// make_scan_mesh IN OUT MIN_VERTICES [NOISE]: a scan-like mesh for benchmarks. IN is subdivided
// (midpoint) until it has MIN_VERTICES vertices, then every vertex is moved along its normal by
// a uniform random amount in [-NOISE, NOISE] x the mean edge length (default 0.3; fixed seed),
// as a scanner's noise would. OUT: obj, off or ply by its extension.

#include <cmath>
#include <cstdio>
#include <cstdlib>
#include <random>
#include <string>

#include "core/generate.hpp"
#include "core/mesh.hpp"
#include "core/mesh_io.hpp"

int main(int argc, char** argv) {
  if (argc < 4) {
    std::fprintf(stderr, "usage: make_scan_mesh IN OUT MIN_VERTICES [NOISE]\n");
    return 2;
  }
  using namespace deformd;
  const std::size_t min_vertices = std::strtoull(argv[3], nullptr, 10);
  const double noise = argc > 4 ? std::atof(argv[4]) : 0.3;
  Mesh mesh = subdivide_to(read_mesh(std::string(argv[1])), min_vertices);
  double edges = 0;
  const std::size_t faces = mesh.face_count();
  for (std::size_t f = 0; f < faces; ++f) {
    const auto* t = &mesh.triangles[3 * f];
    const float* a = &mesh.positions[3 * std::size_t{t[0]}];
    const float* b = &mesh.positions[3 * std::size_t{t[1]}];
    edges += std::sqrt((a[0] - b[0]) * (a[0] - b[0]) + (a[1] - b[1]) * (a[1] - b[1]) +
                       (a[2] - b[2]) * (a[2] - b[2]));
  }
  const double step = noise * edges / static_cast<double>(faces);
  compute_vertex_normals(mesh);
  std::mt19937 rng(12345);
  std::uniform_real_distribution<double> u(-1, 1);
  for (std::size_t v = 0; v < mesh.vertex_count(); ++v) {
    const double d = step * u(rng);
    for (int k = 0; k < 3; ++k) {
      mesh.positions[3 * v + k] += static_cast<float>(d * mesh.normals[3 * v + k]);
    }
  }
  mesh.normals.clear();
  write_mesh(mesh, std::string(argv[2]));
  std::printf("%s: %zu vertices, %zu faces (noise %.3g x mean edge)\n", argv[2],
              mesh.vertex_count(), mesh.face_count(), noise);
  return 0;
}
