// Twist timings: twist_region (once per axis and options) and apply_twist (once per frame of a
// scrub) on a ~437k-vertex square pillar and on a bunny ear, in both region modes, and on mesh
// files; with `--blender` also Blender's SimpleDeform twist re-evaluation of the same pillar,
// side by side (needs `blender` on PATH; runs bench/blender_twist.py).
//   bench_twist [--blender] [MESH ...]
// A mesh file is twisted about the line through its bounding box's centre along the box's
// longest side, from one face of the box to the other (most of the mesh moves), and about the
// test bunny's ear axis when it is the bunny or a subdivided, noisy copy (make_scan_mesh).

#include <tbb/global_control.h>

#include <algorithm>
#include <chrono>
#include <cmath>
#include <cstdio>
#include <cstdlib>
#include <cstring>
#include <functional>
#include <numbers>
#include <string>
#include <vector>

#include "core/generate.hpp"
#include "core/mesh_io.hpp"
#include "core/mesh_metrics.hpp"
#include "core/twist.hpp"
#include "test_meshes.hpp"

#include "bench_axes.hpp"
#include "bench_timing.hpp"

namespace {

using namespace deformd;

using bench::long_axis;
using bench::median_ms;

void measure(const char* name, const Mesh& mesh, const TwistAxis& axis, TwistOptions options,
             int apply_runs) {
  TwistRegion region;
  const double region_ms = median_ms(5, [&] {
    region = twist_region(mesh.positions.data(), mesh.vertex_count(), mesh.triangles, axis,
                          options.region);
  });
  std::vector<float> out = mesh.positions;
  double angle = 0;
  auto frame = [&] {
    angle += 0.01;
    options.end_angle = angle;
    apply_twist(region, axis, options, mesh.positions.data(), out.data());
  };
  const double apply_ms = median_ms(apply_runs, frame);
  double apply_1t_ms = 0;
  {
    const tbb::global_control one_thread(tbb::global_control::max_allowed_parallelism, 1);
    apply_1t_ms = median_ms(apply_runs, frame);
  }
  options.end_angle = std::numbers::pi / 2;
  apply_twist(region, axis, options, mesh.positions.data(), out.data());
  const double stretch = max_edge_stretch(mesh.positions, out, mesh.triangles);
  const double dihedral = max_dihedral_change(mesh.positions, out, mesh.triangles);
  const double per_vertex = region.vertices.empty() ? 0 : 1e6 / region.vertices.size();
  std::printf(
      "%-30s V=%7zu region=%7zu | twist_region %8.2f ms (%6.1f ns/v of mesh) | apply_twist "
      "%7.3f ms (%5.2f ns/v), 1 thread %7.3f ms (%5.2f ns/v) | 90 deg: stretch %.3f, "
      "dihedral %.3f rad\n",
      name, mesh.vertex_count(), region.vertices.size(), region_ms,
      region_ms * 1e6 / mesh.vertex_count(), apply_ms, apply_ms * per_vertex, apply_1t_ms,
      apply_1t_ms * per_vertex, stretch, dihedral);
}

}  // namespace

void measure_file(const std::string& path, const Mesh& bunny) {
  const Mesh mesh = read_mesh(path);
  const std::size_t slash = path.find_last_of('/');
  const std::string name = path.substr(slash == std::string::npos ? 0 : slash + 1);
  TwistOptions automatic;
  measure((name + ", long axis").c_str(), mesh, long_axis(mesh), automatic, 21);
  const Box3 a = bounding_box(mesh), b = bounding_box(bunny);
  bool bunny_like = true;
  for (int k = 0; k < 3; ++k) {
    const double size = b.max[k] - b.min[k];
    bunny_like = bunny_like && std::abs(a.min[k] - b.min[k]) < 0.05 * size &&
                 std::abs(a.max[k] - b.max[k]) < 0.05 * size;
  }
  if (bunny_like)
    measure((name + ", ear").c_str(), mesh, test::bunny_ear_axis(bunny), automatic, 21);
}

int main(int argc, char** argv) {
  bool with_blender = false;
  std::vector<std::string> files;
  for (int k = 1; k < argc; ++k) {
    if (std::strcmp(argv[k], "--blender") == 0) {
      with_blender = true;
    } else if (argv[k][0] != '-') {
      files.emplace_back(argv[k]);
    } else {
      std::fprintf(stderr, "usage: bench_twist [--blender] [MESH ...]\n");
      return 2;
    }
  }
  // 128 x 820 cells a side: 452k vertices, about Blender's 437k-vertex figure.
  PillarOptions big;
  big.across = 128;
  big.along = 820;
  const Mesh pillar = make_square_pillar(big);
  const TwistAxis pillar_axis{{0, 0, 0}, {0, 0, big.height}};
  TwistOptions automatic;
  TwistOptions paper;
  paper.region.mode = TwistRegionMode::paper;
  paper.region.paper_distance = 0.8;
  measure("pillar, default", pillar, pillar_axis, automatic, 41);
  measure("pillar, paper d=0.8", pillar, pillar_axis, paper, 41);
  const Mesh bunny = test::bunny();
  const TwistAxis ear = test::bunny_ear_axis(bunny);
  measure("bunny ear, default", bunny, ear, automatic, 201);
  measure("bunny ear, paper d=0.8", bunny, ear, paper, 201);
  for (const std::string& path : files) measure_file(path, bunny);
  if (with_blender) {
    const std::string path = "/tmp/deformd_bench_twist_pillar.off";
    write_mesh(pillar, path);
    const std::string command = "blender -b --factory-startup --python " +
                                std::string(DEFORMD_SOURCE_DIR) + "/bench/blender_twist.py -- " +
                                path + " 2>&1 | grep '^blender'";
    std::fflush(stdout);
    if (std::system(command.c_str()) != 0) std::printf("blender: not run (is it installed?)\n");
    std::remove(path.c_str());
  }
  return 0;
}
