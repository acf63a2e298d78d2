// Inside-test scaling (paper 2.2.1, step 2): the same query points (the Voronoi vertices of the
// input mesh's vertices, as the precompute tests them) against the same surface subdivided
// 0, 1 and 2 times (1x, 4x and 16x the triangles, or --levels; midpoint subdivision leaves the
// surface where it is, so every answer must be the same), in ns per query, for the robust (exact
// ray parity) test and, with --paper, the paper's heuristic (whose answers may change with the
// vertices).
//
// Usage: bench_inside [--paper] [--threads N] [--levels L] [MESH ...]   (default: the bunny)
//   MESH: obj, off, ply or stl; each is read, then subdivided.
//   --threads: TBB threads (default: all cores); --levels: subdivisions, 0-4 (default 2).

#include <tbb/global_control.h>

#include <chrono>
#include <cstdio>
#include <cstdlib>
#include <cstring>
#include <memory>
#include <string>
#include <vector>

#include "bench_timing.hpp"
#include "core/generate.hpp"
#include "core/inside_test.hpp"
#include "core/mesh_io.hpp"
#include "core/voronoi.hpp"

namespace {

using namespace deformd;
using bench::Clock;
using bench::ms_since;

[[noreturn]] void usage() {
  std::fprintf(stderr, "usage: bench_inside [--paper] [--threads N] [--levels L] [MESH ...]\n");
  std::exit(2);
}

/// Best of three, in ms, and the answers of the last run.
double best_ms(const Mesh& mesh, const std::vector<double>& points, InsideTest test,
               std::vector<std::uint8_t>& answers) {
  double best = 1e300;
  for (int run = 0; run < 3; ++run) {
    const auto start = Clock::now();
    answers = points_inside_mesh(mesh, points.data(), points.size() / 3, test);
    best = std::min(best, ms_since(start));
  }
  return best;
}

void measure(const std::string& path, const std::vector<InsideTest>& tests, int max_levels) {
  const Mesh base = read_mesh(path);
  const std::vector<double> points = voronoi_vertices(base.positions.data(), base.vertex_count());
  const std::size_t queries = points.size() / 3;
  std::printf("%s: %zu vertices, %zu queries\n", path.c_str(), base.vertex_count(), queries);
  for (const InsideTest test : tests) {
    std::vector<std::uint8_t> first;
    double first_ns = 0;
    for (int levels = 0; levels <= max_levels; ++levels) {
      Mesh mesh = levels == 0 ? base : subdivide_midpoint(base, levels);
      compute_vertex_normals(mesh);
      std::vector<std::uint8_t> answers;
      const double ms = best_ms(mesh, points, test, answers);
      const double ns = ms * 1e6 / static_cast<double>(queries);
      if (levels == 0) {
        first = answers;
        first_ns = ns;
      }
      std::size_t inside = 0, differ = 0;
      for (std::size_t k = 0; k < queries; ++k) {
        inside += answers[k];
        differ += answers[k] != first[k];
      }
      std::printf(
          "  %-6s %2dx %8zu triangles: %9.1f ms %8.1f ns/query (%.2fx of "
          "1x) inside %zu, differ from 1x %zu\n",
          test == InsideTest::robust ? "robust" : "paper", 1 << (2 * levels), mesh.face_count(), ms,
          ns, ns / first_ns, inside, differ);
      std::fflush(stdout);
    }
  }
}

}  // namespace

int main(int argc, char** argv) {
  std::vector<InsideTest> tests = {InsideTest::robust};
  std::vector<std::string> meshes;
  std::unique_ptr<tbb::global_control> threads;
  int levels = 2;
  for (int k = 1; k < argc; ++k) {
    if (std::strcmp(argv[k], "--paper") == 0) {
      tests.push_back(InsideTest::paper);
    } else if (std::strcmp(argv[k], "--threads") == 0 && k + 1 < argc) {
      const int n = std::atoi(argv[++k]);
      if (n < 1) usage();
      threads = std::make_unique<tbb::global_control>(tbb::global_control::max_allowed_parallelism,
                                                      static_cast<std::size_t>(n));
    } else if (std::strcmp(argv[k], "--levels") == 0 && k + 1 < argc) {
      levels = std::atoi(argv[++k]);
      if (levels < 0 || levels > 4) usage();
    } else if (argv[k][0] == '-') {
      usage();
    } else {
      meshes.emplace_back(argv[k]);
    }
  }
  if (meshes.empty()) meshes.push_back(std::string(DEFORMD_TESTDATA_DIR) + "/bunny.off");
  for (const std::string& path : meshes) measure(path, tests, levels);
  return 0;
}
