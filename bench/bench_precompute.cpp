// Precompute figures (paper 2.2 and eq. 2/3): per stage (load, Delaunay/Voronoi, inside test,
// pruning, weights) for the bunny, mesh files and generated meshes, next to the time CGAL alone
// takes for a sequential Delaunay triangulation of the same vertices (the yardstick), in wall
// time and in CPU time (all threads of the process).
//
// Usage: bench_precompute [--sizes N,N,...] [--sequential] [MESH ...]
//   --sizes: generated mesh sizes in vertices (default 25000,100000,400000, none when mesh
//            files are given; --sizes 25000 for a quick run);
//   --sequential: precompute on one thread (ControlPointOptions::parallel);
//   MESH: obj, off, ply or stl files (e.g. from make_scan_mesh), read and timed as loaded.

#include <CGAL/Delaunay_triangulation_3.h>
#include <CGAL/Exact_predicates_inexact_constructions_kernel.h>

#include <chrono>
#include <cmath>
#include <cstdio>
#include <cstdlib>
#include <cstring>
#include <ctime>
#include <string>
#include <vector>

#include "bench_timing.hpp"
#include "core/generate.hpp"
#include "core/mesh_io.hpp"
#include "core/model.hpp"

namespace {

using namespace deformd;
using bench::Clock;
using bench::ms_since;

[[noreturn]] void usage() {
  std::fprintf(stderr, "usage: bench_precompute [--sizes N,N,...] [--sequential] [MESH ...]\n");
  std::exit(2);
}

/// CPU time of the whole process (every thread), ms.
double cpu_ms() {
  timespec t{};
  clock_gettime(CLOCK_PROCESS_CPUTIME_ID, &t);
  return 1e3 * static_cast<double>(t.tv_sec) + 1e-6 * static_cast<double>(t.tv_nsec);
}

double sequential_delaunay_ms(const Mesh& mesh) {
  using Kernel = CGAL::Exact_predicates_inexact_constructions_kernel;
  std::vector<Kernel::Point_3> points;
  points.reserve(mesh.vertex_count());
  for (std::size_t i = 0; i < mesh.vertex_count(); ++i) {
    points.emplace_back(mesh.positions[3 * i], mesh.positions[3 * i + 1],
                        mesh.positions[3 * i + 2]);
  }
  const auto start = Clock::now();
  CGAL::Delaunay_triangulation_3<Kernel> dt(points.begin(), points.end());
  const double ms = ms_since(start);
  if (dt.number_of_vertices() == 0) std::printf("(empty triangulation)\n");
  return ms;
}

void run(const char* name, const Mesh& mesh, double load_ms, const ModelOptions& options) {
  const double cgal_ms = sequential_delaunay_ms(mesh);
  const auto start = Clock::now();
  const double cpu_start = cpu_ms();
  const DeformationModel model = precompute_model(mesh, options);
  const double total_ms = ms_since(start);
  const double total_cpu_ms = cpu_ms() - cpu_start;
  const PrecomputeTimings& t = model.timings;
  const std::size_t vertices = mesh.vertex_count();
  const double per_vertex =
      static_cast<double>(model.weights.nnz()) / static_cast<double>(vertices);
  char load[32] = "-";
  if (load_ms >= 0) std::snprintf(load, sizeof load, "%.0f", load_ms);
  std::printf(
      "%-10s %8zu %6s %8.0f %7.0f %6.1f %7.0f %7.0f %7.0f %6.2f %6.1f %5zu %8zu %8.0f %5.2f "
      "%5.2f\n",
      name, vertices, load, t.voronoi_ms, t.inside_ms, t.prune_ms, t.weights_ms, total_ms,
      total_cpu_ms, per_vertex - 1.0,
      static_cast<double>(model.weights.bytes()) / static_cast<double>(vertices),
      model.points.size(), t.voronoi_vertices, cgal_ms, total_ms / cgal_ms, total_cpu_ms / cgal_ms);
  std::fflush(stdout);
}

}  // namespace

int main(int argc, char** argv) {
  std::vector<std::size_t> sizes = {25000, 100000, 400000};
  bool sizes_given = false;
  std::vector<std::string> files;
  ModelOptions options;
  for (int k = 1; k < argc; ++k) {
    if (std::strcmp(argv[k], "--sequential") == 0) {
      options.control_points.parallel = false;
      continue;
    }
    if (std::strcmp(argv[k], "--sizes") == 0 && k + 1 < argc) {
      sizes.clear();
      sizes_given = true;
      for (char* item = std::strtok(argv[++k], ","); item; item = std::strtok(nullptr, ",")) {
        sizes.push_back(std::strtoull(item, nullptr, 10));
      }
    } else if (argv[k][0] != '-') {
      files.emplace_back(argv[k]);
    } else {
      usage();
    }
  }
  if (!files.empty() && !sizes_given) sizes.clear();
  std::printf(
      "Times in ms. cpu: CPU time of the precompute (all threads); local/v: local\n"
      "(non-master) control points per vertex; B/v: weight bytes per vertex; pts: control\n"
      "points; voronoi#: Voronoi vertices; cgal: CGAL sequential Delaunay of the vertices\n"
      "alone; ratio: total / cgal (wall), cpu/cgal: cpu / cgal.\n");
  std::printf("%-10s %8s %6s %8s %7s %6s %7s %7s %7s %6s %6s %5s %8s %8s %5s %5s\n", "mesh",
              "vertices", "load", "voronoi", "inside", "prune", "weights", "total", "cpu",
              "local/v", "B/v", "pts", "voronoi#", "cgal", "ratio", "cpu/cg");

  const auto load_start = Clock::now();
  const Mesh bunny = read_mesh(std::string(DEFORMD_TESTDATA_DIR) + "/bunny.off");
  run("bunny", bunny, ms_since(load_start), options);
  for (const std::string& file : files) {
    const auto start = Clock::now();
    const Mesh mesh = read_mesh(file);
    const double load_ms = ms_since(start);
    const std::size_t slash = file.find_last_of('/');
    run(file.substr(slash == std::string::npos ? 0 : slash + 1).c_str(), mesh, load_ms, options);
  }
  for (std::size_t size : sizes) {
    const int across = std::max(1, static_cast<int>(std::lround(std::sqrt(size / 18.0))));
    run("pillar", make_square_pillar({.across = across, .along = 4 * across}), -1, options);
    const int minor = std::max(3, static_cast<int>(std::lround(std::sqrt(size / 4.0))));
    run("torus", make_torus({.major_segments = 4 * minor, .minor_segments = minor}), -1, options);
    int subdivisions = 0;
    while (subdivisions < 10 && 10.0 * std::pow(4.0, subdivisions + 0.5) + 2 < size) ++subdivisions;
    run("sphere", make_sphere({.subdivisions = subdivisions}), -1, options);
  }
  return 0;
}
