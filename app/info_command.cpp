// deformd info MESH: load a mesh, precompute its model, report what came out.

#include <charconv>
#include <cstdio>
#include <iostream>
#include <string>

#include <nlohmann/json.hpp>

#include "app/arguments.hpp"
#include "app/cli_model.hpp"
#include "protocol/model_options.hpp"
#include "app/subcommand.hpp"

namespace deformd::app {
namespace {

/// A float as the shortest decimal that reads back as the same float (0.1f prints 0.1).
double shortest(float value) {
  char text[32];
  const auto end = std::to_chars(text, text + sizeof text, value).ptr;
  double result = value;
  std::from_chars(text, end, result);
  return result;
}

nlohmann::ordered_json info_json(const LoadedModel& loaded, bool list_points) {
  const DeformationModel& model = loaded.model;
  const ControlPoints& points = model.points;
  const PrecomputeTimings& t = model.timings;
  nlohmann::ordered_json info = {
      {"vertices", model.mesh.vertex_count()},
      {"faces", model.mesh.face_count()},
      {"control_points",
       {{"inner", points.count(ControlPointKind::inner)},
        {"outer", points.count(ControlPointKind::outer)},
        {"master", points.count(ControlPointKind::master)}}},
      {"weights_nnz", model.weights.nnz()},
      {"timings_ms",
       {{"load", loaded.load_ms},
        {"voronoi", t.voronoi_ms},
        {"inside", t.inside_ms},
        {"prune", t.prune_ms},
        {"weights", t.weights_ms},
        {"total", loaded.load_ms + t.total_ms()}}},
      {"voronoi_vertices", {{"all", t.voronoi_vertices}, {"inside", t.inside_vertices}}},
      {"read_report",
       {{"polygons_triangulated", loaded.read_report.polygons_triangulated},
        {"degenerate_faces_removed", loaded.read_report.degenerate_faces_removed},
        {"unreferenced_vertices", loaded.read_report.unreferenced_vertices}}},
  };
  if (list_points) {
    nlohmann::ordered_json list = nlohmann::ordered_json::array();
    for (std::size_t j = 0; j < points.size(); ++j) {
      const float* p = &points.positions[3 * j];
      list.push_back({{"id", j},
                      {"kind", control_point_kind_name(points.kinds[j])},
                      {"position", {shortest(p[0]), shortest(p[1]), shortest(p[2])}},
                      {"radius", shortest(points.radii[j])}});
    }
    info["control_point_list"] = std::move(list);
  }
  return info;
}

void print_summary(const std::string& path, const LoadedModel& loaded, bool list_points) {
  const DeformationModel& model = loaded.model;
  const ControlPoints& points = model.points;
  const PrecomputeTimings& t = model.timings;
  const MeshReadReport& report = loaded.read_report;
  std::printf("%s: %zu vertices, %zu faces\n", path.c_str(), model.mesh.vertex_count(),
              model.mesh.face_count());
  std::printf(
      "read: %zu polygons triangulated, %zu degenerate faces removed, %zu unreferenced "
      "vertices\n",
      report.polygons_triangulated, report.degenerate_faces_removed, report.unreferenced_vertices);
  std::printf(
      "control points: %zu inner, %zu outer, %zu master (from %zu Voronoi vertices, %zu "
      "inside)\n",
      points.count(ControlPointKind::inner), points.count(ControlPointKind::outer),
      points.count(ControlPointKind::master), t.voronoi_vertices, t.inside_vertices);
  std::printf(
      "weights: %zu non-zeros (%.1f per vertex)\n", model.weights.nnz(),
      model.mesh.vertex_count() ? double(model.weights.nnz()) / model.mesh.vertex_count() : 0.0);
  std::printf(
      "timings: load %.1f ms, voronoi %.1f ms, inside %.1f ms, prune %.1f ms, weights "
      "%.1f ms\n",
      loaded.load_ms, t.voronoi_ms, t.inside_ms, t.prune_ms, t.weights_ms);
  if (!list_points) return;
  for (std::size_t j = 0; j < points.size(); ++j) {
    const float* p = &points.positions[3 * j];
    std::printf("  %4zu %-6s (%g, %g, %g) radius %g\n", j, control_point_kind_name(points.kinds[j]), p[0], p[1],
                p[2], points.radii[j]);
  }
}

}  // namespace

std::string info_usage() {
  return "usage: deformd info MESH [options]\n"
         "\n"
         "Reads MESH (obj, off, ply or stl), places control points, computes the weights and\n"
         "prints counts and timings.\n"
         "\n"
         "  --json                      one JSON object: vertices, faces, control_points,\n"
         "                              weights_nnz, timings_ms, read_report, ...\n"
         "  --list-control-points       also every control point (id, kind, position, radius)\n" +
         protocol::model_options_help();
}

int run_info(std::span<const std::string_view> args) {
  ArgumentSpec spec{{"--json", "--list-control-points"}, model_option_flags()};
  const Arguments parsed = parse_arguments(args, spec);
  if (parsed.positional.size() != 1) throw UsageError("expected one MESH file");
  const ModelOptions options = model_options_from(parsed);
  const std::string path(parsed.positional[0]);
  const LoadedModel loaded = load_model(path, options);
  const bool list_points = parsed.has("--list-control-points");
  if (parsed.has("--json")) {
    std::cout << info_json(loaded, list_points).dump() << "\n";
  } else {
    print_summary(path, loaded, list_points);
  }
  return 0;
}

}  // namespace deformd::app
