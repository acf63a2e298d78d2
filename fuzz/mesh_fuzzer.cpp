// libFuzzer target: read_mesh on any bytes, for the format DEFORMD_FUZZ_FORMAT (obj, off, ply or
// stl; fuzz/CMakeLists.txt builds this file once per format). MeshError is the reader's
// documented answer to bad input; anything else escaping is a bug. A mesh that is read must be
// within the limits and well formed, and must survive a write and a second read unchanged.

#include <cmath>
#include <cstddef>
#include <cstdint>
#include <cstdio>
#include <cstdlib>
#include <exception>
#include <string>
#include <string_view>

#include "core/mesh_io.hpp"

#ifndef DEFORMD_FUZZ_FORMAT
#error "define DEFORMD_FUZZ_FORMAT as obj, off, ply or stl"
#endif

namespace {

constexpr deformd::MeshFormat format = deformd::MeshFormat::DEFORMD_FUZZ_FORMAT;
/// The format a mesh read is written back in (STL is read only).
constexpr deformd::MeshFormat write_format =
    format == deformd::MeshFormat::stl ? deformd::MeshFormat::ply : format;

deformd::MeshLimits fuzz_limits() {
  deformd::MeshLimits limits;
  limits.max_bytes = std::uintmax_t{1} << 20;
  limits.max_vertices = 100'000;
  limits.max_faces = 200'000;
  return limits;
}

[[noreturn]] void fail(const char* what) {
  std::fprintf(stderr, "mesh_fuzzer (%s): %s\n",
               std::string(deformd::mesh_format_name(format)).c_str(), what);
  std::abort();
}

void check_mesh(const deformd::Mesh& mesh, const deformd::MeshLimits& limits) {
  if (mesh.positions.size() % 3 != 0 || mesh.triangles.size() % 3 != 0) fail("ragged arrays");
  if (mesh.vertex_count() == 0 || mesh.face_count() == 0) fail("a mesh without vertices or faces");
  if (mesh.vertex_count() > limits.max_vertices) fail("more vertices than the limit");
  if (mesh.face_count() > limits.max_faces) fail("more faces than the limit");
  if (mesh.normals.size() != mesh.positions.size()) fail("normals not computed");
  for (const float p : mesh.positions) {
    if (!std::isfinite(p)) fail("a position is not finite");
  }
  for (std::size_t f = 0; f < mesh.face_count(); ++f) {
    const std::uint32_t* t = &mesh.triangles[3 * f];
    for (int c = 0; c < 3; ++c) {
      if (t[c] >= mesh.vertex_count()) fail("a triangle index out of range");
    }
    if (t[0] == t[1] || t[1] == t[2] || t[0] == t[2]) fail("a degenerate triangle was kept");
  }
}

}  // namespace

extern "C" int LLVMFuzzerTestOneInput(const std::uint8_t* data, std::size_t size) {
  const std::string_view bytes(reinterpret_cast<const char*>(data), size);
  const deformd::MeshLimits limits = fuzz_limits();
  deformd::Mesh mesh;
  try {
    deformd::MeshReadReport report;
    mesh = deformd::read_mesh(bytes, format, "fuzz input", limits, &report);
    if (report.unreferenced_vertices > mesh.vertex_count()) fail("more unreferenced vertices");
  } catch (const deformd::MeshError& e) {
    if (std::string_view(e.what()).empty()) fail("a MeshError without a message");
    return 0;
  }
  check_mesh(mesh, limits);

  // Round trip: what was read is written and read back to the same arrays.
  deformd::Mesh again;
  try {
    const std::string written = deformd::write_mesh(mesh, write_format);
    deformd::MeshLimits relaxed = limits;
    relaxed.max_bytes = std::uintmax_t{1} << 30;  // the text written may be longer than read
    again = deformd::read_mesh(written, write_format, "written mesh", relaxed);
  } catch (const deformd::MeshError& e) {
    std::fprintf(stderr, "mesh_fuzzer: %s\n", e.what());
    fail("a mesh that was read cannot be written and read back");
  }
  if (again.positions != mesh.positions) fail("positions changed in a write and read back");
  if (again.triangles != mesh.triangles) fail("triangles changed in a write and read back");
  return 0;
}
