// Twist timings: twist_region (once per axis and options) and apply_twist (once per frame of a
// scrub) on a ~437k-vertex square pillar and on a bunny ear, in both region modes; with
// `--blender` also Blender's SimpleDeform twist re-evaluation of the same pillar, side by side
// (needs `blender` on PATH; runs bench/blender_twist.py).
//   bench_twist [--blender]

#include <tbb/global_control.h>

#include <algorithm>
#include <chrono>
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

namespace {

using namespace deformd;

double median_ms(int runs, const std::function<void()>& body) {
  std::vector<double> ms;
  for (int i = 0; i < runs; ++i) {
    const auto start = std::chrono::steady_clock::now();
    body();
    ms.push_back(std::chrono::duration<double, std::milli>(std::chrono::steady_clock::now() - start)
                     .count());
  }
  std::nth_element(ms.begin(), ms.begin() + ms.size() / 2, ms.end());
  return ms[ms.size() / 2];
}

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
      "%-22s V=%7zu region=%7zu | twist_region %8.2f ms (%6.1f ns/v of mesh) | apply_twist "
      "%7.3f ms (%5.2f ns/v), 1 thread %7.3f ms (%5.2f ns/v) | 90 deg: stretch %.3f, "
      "dihedral %.3f rad\n",
      name, mesh.vertex_count(), region.vertices.size(), region_ms,
      region_ms * 1e6 / mesh.vertex_count(), apply_ms, apply_ms * per_vertex, apply_1t_ms,
      apply_1t_ms * per_vertex, stretch, dihedral);
}

}  // namespace

int main(int argc, char** argv) {
  const bool with_blender = argc > 1 && std::strcmp(argv[1], "--blender") == 0;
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
