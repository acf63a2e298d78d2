// MeshEditor costs: a drag gesture, a twist scrub, undo/redo, on the bunny subdivided.
//   bench_editor [MIN_VERTICES]   (default 100000)

#include <algorithm>
#include <chrono>
#include <cstdio>
#include <cstdlib>
#include <string>
#include <vector>

#include "bench_timing.hpp"
#include "core/editor.hpp"
#include "core/generate.hpp"
#include "core/mesh_io.hpp"

namespace {

using deformd::Command;
using deformd::bench::Clock;
using deformd::bench::ms_since;

double median(std::vector<double> values) {
  std::sort(values.begin(), values.end());
  return values[values.size() / 2];
}

}  // namespace

int main(int argc, char** argv) {
  const std::size_t min_vertices = argc > 1 ? std::strtoul(argv[1], nullptr, 10) : 100000;
  const deformd::Mesh bunny = deformd::read_mesh(std::string(DEFORMD_TESTDATA_DIR) + "/bunny.off");
  deformd::Mesh mesh = deformd::subdivide_to(bunny, min_vertices);
  const std::size_t vertices = mesh.vertex_count();
  auto start = Clock::now();
  deformd::MeshEditor editor(deformd::precompute_model(std::move(mesh)));
  std::printf("mesh: %zu vertices, %zu control points, precompute %.0f ms\n", vertices,
              editor.control_points().size(), ms_since(start));

  // A drag: 100 moves of one inner point in one gesture.
  std::vector<double> drag_ms;
  std::size_t touched = 0;
  for (int i = 0; i < 100; ++i) {
    const Command move{deformd::MoveCommand{{deformd::PointMove{0, true, {0.001, 0.002, 0}}}},
                       "drag"};
    start = Clock::now();
    touched = editor.apply(move).changed.size();
    drag_ms.push_back(ms_since(start));
  }
  editor.end_gesture();
  std::printf("drag step (one point, %zu vertices touched): median %.3f ms\n", touched,
              median(drag_ms));
  start = Clock::now();
  editor.apply(Command{deformd::UndoCommand{}, {}});
  const double undo_ms = ms_since(start);
  start = Clock::now();
  editor.apply(Command{deformd::RedoCommand{}, {}});
  std::printf("undo of the drag %.3f ms, redo %.3f ms\n", undo_ms, ms_since(start));

  // A twist through the ears (bunny: y up, ears near the top), then a 50-step scrub.
  const deformd::TwistAxis axis{{-1.5, 6.0, -0.5}, {-1.5, 9.5, -0.5}};
  deformd::TwistOptions options;
  std::vector<double> scrub_ms;
  std::size_t region = 0;
  for (int i = 1; i <= 50; ++i) {
    options.end_angle = 0.02 * i;
    start = Clock::now();
    region = editor.apply(Command{deformd::TwistCommand{axis, options}, "scrub"}).changed.size();
    scrub_ms.push_back(ms_since(start));
  }
  editor.end_gesture();
  std::printf("twist: first (region of %zu vertices) %.3f ms, scrub step median %.3f ms\n", region,
              scrub_ms.front(), median({scrub_ms.begin() + 1, scrub_ms.end()}));
  start = Clock::now();
  editor.apply(Command{deformd::ResetCommand{}, {}});
  const double reset_ms = ms_since(start);
  start = Clock::now();
  editor.apply(Command{deformd::UndoCommand{}, {}});
  std::printf("reset %.3f ms, undo of reset %.3f ms\n", reset_ms, ms_since(start));
  return 0;
}
