#include "model_cache.hpp"

#include <cstdint>
#include <limits>
#include <stdexcept>
#include <string>
#include <type_traits>

#include "byte_codec.hpp"

namespace deformd {

// The blob, version 1: little-endian, packed (no padding), in this order:
//   char[8] "DFMDMODL", u32 version = 1
//   u32 V (vertices), u8 has_normals, u64 T (triangle indices, 3 a face)
//   f32 positions[3 V], f32 normals[3 V] (if has_normals), u32 triangles[T]
//   u32 P (control points), f32 point_positions[3 P], f32 radii[P], u8 kinds[P]
//   u64 N (weights), u32 row_offsets[V + 1], u32 row_points[N], f32 row_weights[N]
//   f64 voronoi_ms, inside_ms, prune_ms, weights_ms, u64 voronoi_vertices, inside_vertices
// Nothing follows. The weights' vertex and point counts are V and P.

namespace {

constexpr std::string_view model_magic{"DFMDMODL", 8};
constexpr std::uint32_t model_version = 1;
static_assert(sizeof(ControlPointKind) == 1);

[[noreturn]] void bad_model(const std::string& what) {
  throw std::invalid_argument("encode_model: " + what);
}

}  // namespace

std::string encode_model(const DeformationModel& model) {
  const Mesh& mesh = model.mesh;
  const ControlPoints& points = model.points;
  const Weights& weights = model.weights;
  const std::size_t v = mesh.vertex_count(), p = points.size(), nnz = weights.nnz();
  if (mesh.positions.size() % 3 != 0) bad_model("mesh positions not 3 a vertex");
  if (v > std::numeric_limits<std::uint32_t>::max() - 1) bad_model("too many vertices");
  if (!mesh.normals.empty() && mesh.normals.size() != 3 * v) {
    bad_model("mesh normals neither empty nor 3 a vertex");
  }
  if (mesh.triangles.size() % 3 != 0) bad_model("triangle indices not 3 a face");
  if (p > std::numeric_limits<std::uint32_t>::max() || points.positions.size() != 3 * p ||
      points.kinds.size() != p) {
    bad_model("control point positions, radii and kinds disagree in size");
  }
  if (weights.vertex_count != v || weights.point_count != p ||
      weights.row_offsets.size() != v + 1 || weights.row_points.size() != nnz) {
    bad_model("weights disagree in size with the mesh or the control points");
  }

  const std::size_t size = model_magic.size() + 4 + 4 + 1 + 8 +
                           (mesh.positions.size() + mesh.normals.size()) * sizeof(float) +
                           mesh.triangles.size() * 4 + 4 + 5 * p * sizeof(float) + p + 8 +
                           (v + 1) * 4 + nnz * 8 + 6 * 8;
  std::string blob;
  blob.reserve(size);
  byte_codec::Writer out(blob);
  out.put_bytes(model_magic);
  out.put(model_version);
  out.put(static_cast<std::uint32_t>(v));
  out.put<std::uint8_t>(!mesh.normals.empty());
  out.put(static_cast<std::uint64_t>(mesh.triangles.size()));
  out.put_array(mesh.positions.data(), mesh.positions.size());
  out.put_array(mesh.normals.data(), mesh.normals.size());
  out.put_array(mesh.triangles.data(), mesh.triangles.size());
  out.put(static_cast<std::uint32_t>(p));
  out.put_array(points.positions.data(), points.positions.size());
  out.put_array(points.radii.data(), points.radii.size());
  out.put_array(points.kinds.data(), points.kinds.size());
  out.put(static_cast<std::uint64_t>(nnz));
  out.put_array(weights.row_offsets.data(), weights.row_offsets.size());
  out.put_array(weights.row_points.data(), weights.row_points.size());
  out.put_array(weights.row_weights.data(), weights.row_weights.size());
  const PrecomputeTimings& t = model.timings;
  for (const double ms : {t.voronoi_ms, t.inside_ms, t.prune_ms, t.weights_ms}) out.put(ms);
  out.put(static_cast<std::uint64_t>(t.voronoi_vertices));
  out.put(static_cast<std::uint64_t>(t.inside_vertices));
  return blob;
}

DeformationModel decode_model(std::string_view bytes) {
  byte_codec::Reader in(bytes, "decode_model");
  in.expect_header(model_magic, model_version);
  DeformationModel model;
  Mesh& mesh = model.mesh;
  const auto v = in.get<std::uint32_t>("vertex count");
  if (v == std::numeric_limits<std::uint32_t>::max()) in.fail("too many vertices");
  const bool has_normals = in.get_flag("has_normals");
  const std::size_t triangle_indices = in.get_count<std::uint64_t>("triangle index count", 4);
  if (triangle_indices % 3 != 0) in.fail("triangle index count not a multiple of 3");
  in.get_array(mesh.positions, 3 * std::size_t{v}, "mesh positions");
  if (has_normals) in.get_array(mesh.normals, 3 * std::size_t{v}, "mesh normals");
  in.get_array(mesh.triangles, triangle_indices, "triangles");
  for (const std::uint32_t index : mesh.triangles) {
    if (index >= v) in.fail("triangle index " + std::to_string(index) + " out of range");
  }

  ControlPoints& points = model.points;
  const std::size_t p = in.get_count<std::uint32_t>("control point count", 4 * 4 + 1);
  in.get_array(points.positions, 3 * p, "control point positions");
  in.get_array(points.radii, p, "control point radii");
  in.get_array(points.kinds, p, "control point kinds");
  for (const ControlPointKind kind : points.kinds) {
    if (static_cast<std::uint8_t>(kind) > static_cast<std::uint8_t>(ControlPointKind::master)) {
      in.fail("unknown control point kind " + std::to_string(static_cast<int>(kind)));
    }
  }

  Weights& weights = model.weights;
  weights.vertex_count = v;
  weights.point_count = static_cast<std::uint32_t>(p);
  // The row offsets come first: nnz x 8 bytes must fit after them.
  const auto nnz = in.get<std::uint64_t>("weight count");
  if (nnz > std::numeric_limits<std::uint32_t>::max()) in.fail("weight count beyond 2^32 - 1");
  in.get_array(weights.row_offsets, std::size_t{v} + 1, "row offsets");
  in.need(static_cast<std::size_t>(nnz), 8, "row points and weights");
  const std::uint32_t* offsets = weights.row_offsets.data();
  if (offsets[0] != 0) in.fail("row offsets do not start at 0");
  for (std::size_t i = 0; i < v; ++i) {
    if (offsets[i + 1] < offsets[i]) in.fail("row offsets decrease at row " + std::to_string(i));
  }
  if (offsets[v] != nnz) in.fail("row offsets do not end at the weight count");
  in.get_array(weights.row_points, static_cast<std::size_t>(nnz), "row points");
  in.get_array(weights.row_weights, static_cast<std::size_t>(nnz), "row weights");
  for (std::size_t i = 0; i < v; ++i) {
    for (std::uint32_t k = offsets[i]; k < offsets[i + 1]; ++k) {
      const std::uint32_t j = weights.row_points[k];
      if (j >= p || (k > offsets[i] && j <= weights.row_points[k - 1])) {
        in.fail("row " + std::to_string(i) + ": control points not ascending ids in range");
      }
    }
  }

  PrecomputeTimings& t = model.timings;
  for (double* ms : {&t.voronoi_ms, &t.inside_ms, &t.prune_ms, &t.weights_ms}) {
    *ms = in.get<double>("timings");
  }
  const auto voronoi_vertices = in.get<std::uint64_t>("timings");
  const auto inside_vertices = in.get<std::uint64_t>("timings");
  in.expect_end();
  t.voronoi_vertices = static_cast<std::size_t>(voronoi_vertices);
  t.inside_vertices = static_cast<std::size_t>(inside_vertices);
  fill_columns_from_rows(weights);
  return model;
}

}  // namespace deformd
