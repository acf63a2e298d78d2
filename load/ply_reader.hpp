#pragma once
// A reader of the vertex positions of a binary little-endian PLY file, the format of the
// server's export (GET /api/meshes/{id}/mesh?format=ply), with exact float32 positions.

#include <cstddef>
#include <stdexcept>
#include <string_view>
#include <vector>

namespace deformd::load {

/// A file that is not a binary little-endian PLY with float x, y, z vertex properties, or
/// whose body does not match its header exactly. The message says what and where.
class PlyError : public std::runtime_error {
 public:
  using std::runtime_error::runtime_error;
};

struct PlyPositions {
  std::vector<float> positions;  ///< 3 floats a vertex, vertex i at [3i, 3i+3), bits as stored
  std::size_t vertex_count = 0;
  std::size_t face_count = 0;  ///< the count of the `face` element (0 without one)
};

/// Reads `bytes`, a whole PLY file: the header ("ply", "format binary_little_endian 1.0",
/// comment/obj_info lines, elements with scalar and list properties of every PLY type, up to
/// "end_header" within the first 64 KiB), then every element's records in order. The `vertex`
/// element must appear once with properties x, y and z of type float (float32), each once;
/// other properties and elements are skipped by their sizes. The body must end exactly after
/// the last element: a truncated file or trailing bytes are a PlyError. Safe for any input:
/// every count is checked against the bytes left before it is read or allocated.
PlyPositions read_ply_positions(std::string_view bytes);

}  // namespace deformd::load
