// PB-FFD deformation figures (paper eq. 3 and 4): one control point moved through update()
// (eq. 4, the path every drag takes), and the memory held per vertex.
//
// Usage: bench_deform [--vertices N] [--repeats R] [--weights real|synthetic] [--mesh FILE]
//   --mesh: an obj, off, ply or stl file instead of the generated torus (--vertices ignored).

#include <algorithm>
#include <chrono>
#include <cmath>
#include <cstdio>
#include <cstdlib>
#include <cstring>
#include <functional>
#include <random>
#include <string>
#include <vector>

#include "core/deform.hpp"
#include "core/generate.hpp"
#include "core/mesh_io.hpp"
#include "core/model.hpp"
#include "core/weights.hpp"

namespace {

using namespace deformd;
using Clock = std::chrono::steady_clock;

struct Settings {
  std::string mesh;  ///< a mesh file, or empty for the generated torus
  std::size_t vertices = 400000;
  int repeats = 21;
  bool real_weights = true;
};

[[noreturn]] void usage() {
  std::fprintf(stderr,
               "usage: bench_deform [--vertices N] [--repeats R] [--weights real|synthetic] "
               "[--mesh FILE]\n");
  std::exit(2);
}

Settings parse(int argc, char** argv) {
  Settings settings;
  for (int k = 1; k < argc; ++k) {
    const std::string arg = argv[k];
    if (k + 1 >= argc) usage();
    const std::string value = argv[++k];
    if (arg == "--vertices") {
      settings.vertices = std::strtoull(value.c_str(), nullptr, 10);
    } else if (arg == "--repeats") {
      settings.repeats = std::max(1, std::atoi(value.c_str()));
    } else if (arg == "--mesh") {
      settings.mesh = value;
    } else if (arg == "--weights" && (value == "real" || value == "synthetic")) {
      settings.real_weights = value == "real";
    } else {
      usage();
    }
  }
  if (settings.vertices < 1000) usage();
  return settings;
}

// Runs every function of `runs` once per round, `repeats` rounds after one warm-up round, and
// returns each one's median wall time in nanoseconds. Interleaving the rounds lets every
// variant see the same noise from whatever else the machine is running.
std::vector<double> interleaved_medians(int repeats,
                                        const std::vector<std::function<void()>>& runs) {
  std::vector<std::vector<double>> times(runs.size());
  for (int round = -1; round < repeats; ++round) {
    for (std::size_t r = 0; r < runs.size(); ++r) {
      const auto start = Clock::now();
      runs[r]();
      const double ns = std::chrono::duration<double, std::nano>(Clock::now() - start).count();
      if (round >= 0) times[r].push_back(ns);
    }
  }
  std::vector<double> medians;
  for (std::vector<double>& t : times) {
    std::nth_element(t.begin(), t.begin() + t.size() / 2, t.end());
    medians.push_back(t[t.size() / 2]);
  }
  return medians;
}

// A torus split twice at its edge midpoints: 16 x segments^2 vertices, at least `vertices`.
Mesh make_mesh(std::size_t vertices) {
  const std::size_t base = (vertices + 15) / 16;
  const int minor = std::max(3, int(std::ceil(std::sqrt(double(base) / 1.6))));
  const int major = std::max(3, int((base + minor - 1) / minor));
  return subdivide_midpoint(make_torus({.major_radius = 1.0,
                                        .minor_radius = 0.3,
                                        .major_segments = major,
                                        .minor_segments = minor}),
                            2);
}

// Stand-in weights: each vertex takes its 7 nearest of `local_points` points sampled from the
// mesh plus a master point, phi = exp(-d^2 / (2 sigma^2)) normalised.
DeformationModel synthetic_model(Mesh mesh, std::uint32_t local_points) {
  DeformationModel model;
  const std::size_t vertex_count = mesh.vertex_count();
  std::mt19937 random(5);
  for (std::uint32_t j = 0; j < local_points; ++j) {
    const std::size_t i = random() % vertex_count;
    model.points.positions.insert(model.points.positions.end(), &mesh.positions[3 * i],
                                  &mesh.positions[3 * i + 3]);
    model.points.radii.push_back(0.5f);
    model.points.kinds.push_back(ControlPointKind::inner);
  }
  const Box3 box = bounding_box(mesh);
  const Vec3d centre = box.centre();
  model.points.positions.insert(model.points.positions.end(),
                                {float(centre[0]), float(centre[1]), float(centre[2])});
  model.points.radii.push_back(float(box.diagonal()));
  model.points.kinds.push_back(ControlPointKind::master);

  Weights& w = model.weights;
  w.vertex_count = std::uint32_t(vertex_count);
  w.point_count = local_points + 1;
  w.row_offsets.push_back(0);
  std::vector<std::pair<float, std::uint32_t>> nearest(local_points);
  for (std::size_t i = 0; i < vertex_count; ++i) {
    const float* v = &mesh.positions[3 * i];
    for (std::uint32_t j = 0; j < local_points; ++j) {
      const float* p = &model.points.positions[3 * j];
      const float dx = v[0] - p[0], dy = v[1] - p[1], dz = v[2] - p[2];
      nearest[j] = {dx * dx + dy * dy + dz * dz, j};
    }
    std::partial_sort(nearest.begin(), nearest.begin() + 7, nearest.end());
    std::sort(nearest.begin(), nearest.begin() + 7,
              [](const auto& a, const auto& b) { return a.second < b.second; });
    double phi[8], total = 0;
    for (int k = 0; k < 7; ++k) total += phi[k] = std::exp(-nearest[k].first / (2 * 0.25 * 0.25));
    total += phi[7] = 1e-4;
    for (int k = 0; k < 8; ++k) {
      w.row_points.push_back(k < 7 ? nearest[k].second : local_points);
      w.row_weights.push_back(float(phi[k] / total));
    }
    w.row_offsets.push_back(std::uint32_t(w.row_points.size()));
  }
  fill_columns_from_rows(w);
  model.mesh = std::move(mesh);
  return model;
}

template <typename T>
std::size_t bytes_of(const std::vector<T>& v) {
  return v.size() * sizeof(T);
}

}  // namespace

int main(int argc, char** argv) {
  const Settings settings = parse(argc, argv);
  Mesh mesh = settings.mesh.empty() ? make_mesh(settings.vertices) : read_mesh(settings.mesh);
  const std::size_t vertex_count = mesh.vertex_count();
  std::printf("mesh: %s, %zu vertices, %zu triangles\n",
              settings.mesh.empty() ? "torus split twice at edge midpoints" : settings.mesh.c_str(),
              vertex_count, mesh.face_count());

  const auto precompute_start = Clock::now();
  DeformationModel model = settings.real_weights ? precompute_model(std::move(mesh))
                                                 : synthetic_model(std::move(mesh), 192);
  const double precompute_ms =
      std::chrono::duration<double, std::milli>(Clock::now() - precompute_start).count();
  const Weights& weights = model.weights;
  std::printf("weights: %s, %zu control points, %zu nonzeros (%.2f per vertex), built in %.0f ms\n",
              settings.real_weights ? "real (precompute_model, default options)"
                                    : "synthetic (7 nearest of 192 points + master)",
              model.points.size(), weights.nnz(), double(weights.nnz()) / vertex_count,
              precompute_ms);

  ControlPointDeformer deformer(model.mesh.positions, model.points, weights);
  const std::size_t point_count = deformer.point_count();

  // One control point dragged: the local point whose column is the median size, moved back and
  // forth (warm: its column stays in cache between repeats).
  std::vector<float> positions = model.mesh.positions;
  std::vector<std::uint32_t> locals;
  for (std::uint32_t j = 0; j < point_count; ++j) {
    if (model.points.kinds[j] != ControlPointKind::master) locals.push_back(j);
  }
  const auto column_size = [&](std::uint32_t j) {
    return weights.column_offsets[j + 1] - weights.column_offsets[j];
  };
  std::sort(locals.begin(), locals.end(),
            [&](std::uint32_t a, std::uint32_t b) { return column_size(a) < column_size(b); });
  std::vector<std::uint32_t> touched;
  touched.reserve(vertex_count);
  const auto drag = [&](std::uint32_t j, bool rotate) {
    const PointPose rest = deformer.pose(j);
    PointPose moved = rest;
    moved.position[0] += 0.01f;
    if (rotate) moved.frame = {0.99f, -0.1f, 0, 0.1f, 0.99f, 0, 0, 0, 1};
    PoseChange forth{j, moved}, back{j, rest};
    std::size_t count = 0;
    bool flip = false;
    const double ns = interleaved_medians(
        settings.repeats * 10, {[&] {
          touched.clear();
          deformer.update({flip ? &back : &forth, 1}, positions.data(), touched);
          flip = !flip;
          count = touched.size();
        }})[0];
    return std::pair<double, std::size_t>{ns, count};
  };
  std::printf("\nupdate(), one control point moved back and forth, warm (median of %d):\n",
              settings.repeats * 10);
  const std::uint32_t median_point = locals[locals.size() / 2];
  const std::uint32_t largest_point = locals.back();
  for (const auto& [label, j, rotate] :
       {std::tuple{"median column, translation", median_point, false},
        std::tuple{"largest local column, translation", largest_point, false},
        std::tuple{"median column, translation + rotation", median_point, true},
        std::tuple{"master point, translation", std::uint32_t(point_count - 1), false}}) {
    const auto [ns, count] = drag(j, rotate);
    std::printf("  %-40s %8zu touched, %8.1f us, %.2f ns per touched vertex\n", label, count,
                ns * 1e-3, ns / double(count));
  }

  const double v = double(vertex_count);
  const double rest_bytes = double(bytes_of(deformer.rest_positions())) / v;
  const double weight_bytes = double(deformer.weight_bytes()) / v;
  const double marker_bytes = double(sizeof(std::uint32_t));
  const double current_bytes = 3 * sizeof(float);
  const double index_bytes = double(bytes_of(model.mesh.triangles)) / v;
  std::printf(
      "\nmemory per vertex (bytes): rest positions %.1f, current positions %.1f,"
      " weights (CSC) %.1f, triangle indices %.1f, touch markers %.1f;"
      " total %.1f\n",
      rest_bytes, current_bytes, weight_bytes, index_bytes, marker_bytes,
      rest_bytes + current_bytes + weight_bytes + index_bytes + marker_bytes);
  return 0;
}
