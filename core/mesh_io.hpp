#pragma once
// Reading and writing meshes (OBJ, OFF, PLY ascii/binary, STL read; OBJ, OFF, PLY write).
// OpenMesh stays behind these functions: callers see plain Mesh arrays only.
//
// OpenMesh's parsers read into plain arrays (not its half-edge mesh), so non-manifold faces
// are kept and no vertex is added, merged or reordered. Before OpenMesh sees the data it is
// checked where OpenMesh would crash, loop or silently misread (PLY header, OBJ vertex lines,
// ascii STL corners, binary STL size); OpenMesh reads from a stream that throws at the first
// malformed or missing value. Supported: OBJ (v/f, relative indices, mtllib ignored); ascii OFF
// with its variants (COFF, NOFF, ..., comments, counts on the header line; not OFF BINARY, and
// no face colours in plain OFF); PLY ascii and binary little-endian (any scalar vertex or face
// properties, face corner list "vertex_indices" before other face properties; not big-endian);
// STL ascii and binary (binary when the size is 84 + 50 x the header's triangle count).
// A plain "OFF" file is read without OpenMesh, in one pass that reads the same numbers as its
// OFF reader (about 30 times faster; read_off_with_openmesh is the reference it is tested
// against).
// OpenMesh calls are serialised by a mutex (its reader and writer modules are singletons with
// per-call state); everything else runs in parallel. OpenMesh's console output is disabled.

#include <cstddef>
#include <cstdint>
#include <limits>
#include <optional>
#include <stdexcept>
#include <string>
#include <string_view>

#include "mesh.hpp"

namespace deformd {

enum class MeshFormat { obj, off, ply, stl };

/// "obj", "off", "ply", "stl" (case-insensitive) -> format; anything else -> nullopt.
std::optional<MeshFormat> parse_mesh_format(std::string_view name);
/// Format from a file name's extension; nullopt when unknown.
std::optional<MeshFormat> mesh_format_from_path(std::string_view path);
/// Lower-case extension without the dot ("obj", ...).
std::string_view mesh_format_name(MeshFormat format);

/// Limits applied while reading; over a limit is a MeshError, never an allocation attempt.
struct MeshLimits {
  std::uintmax_t max_bytes = std::uintmax_t{1} << 30;  ///< file or buffer size, bytes
  std::size_t max_vertices = 10'000'000;
  std::size_t max_faces = 20'000'000;  ///< triangles after triangulation
  /// Largest |coordinate| accepted (every float by default). A server reading uploads sets
  /// max_model_coordinate (core/model.hpp), so that a mesh the precompute would refuse is
  /// refused when read, naming the vertex.
  double max_coordinate = std::numeric_limits<float>::max();
};

/// What reading changed or noticed. Vertex order and count are always kept as in the file.
struct MeshReadReport {
  std::size_t polygons_triangulated = 0;     ///< faces with more than 3 corners, fan-split
  std::size_t degenerate_faces_removed = 0;  ///< repeated corner or zero area
  std::size_t unreferenced_vertices = 0;     ///< kept, with zero normals
};

/// A mesh that cannot be read or written. what() is "SOURCE: PROBLEM".
class MeshError : public std::runtime_error {
 public:
  /// over_limit: a size over MeshLimits (bytes, vertices, faces); malformed: everything else
  /// (missing or unreadable file, content that is not a mesh of its format, bad numbers).
  enum class Kind { malformed, over_limit };
  MeshError(std::string source, std::string problem, Kind kind = Kind::malformed);
  const std::string& source() const { return source_; }
  const std::string& problem() const { return problem_; }
  Kind kind() const { return kind_; }

 private:
  std::string source_;
  std::string problem_;
  Kind kind_;
};

/// Reads a mesh file; the format comes from the extension. Normals are computed.
/// Vertices are the file's, in its order. STL has no shared vertices: they are the distinct
/// corner positions in order of first appearance (OpenMesh's STL reader merges equal ones).
/// Polygons are fan-split (corner 0 with each pair of neighbours). Degenerate triangles (a
/// repeated corner, or exactly zero area) are removed; unreferenced vertices are kept.
/// Throws MeshError for: a missing or unreadable file, an unknown extension, content that is
/// not a mesh of that format, no vertices or no faces, NaN/Inf coordinates or coordinates
/// beyond limits.max_coordinate, a face indexing a missing vertex (or an OBJ index that does
/// not fit 32 bits), a negative or non-numeric OFF count (all Kind::malformed), or a size over
/// `limits` (Kind::over_limit).
Mesh read_mesh(const std::string& path, const MeshLimits& limits = {},
               MeshReadReport* report = nullptr);

/// Same, from bytes in memory (an upload). `source` names the data in error messages.
Mesh read_mesh(std::string_view bytes, MeshFormat format, std::string_view source,
               const MeshLimits& limits = {}, MeshReadReport* report = nullptr);

/// read_mesh(bytes, ...) of ascii OFF, always with OpenMesh's reader: read_mesh reads a plain
/// "OFF" file (no ST, C, N, 4 or n before the keyword) with its own one-pass reader, which this
/// is its reference for (the same arrays and report for a well-formed file; for a malformed one
/// a MeshError from both, or from the one-pass reader alone where the stream would read "3abc"
/// as 3). Throws as read_mesh.
Mesh read_off_with_openmesh(std::string_view bytes, std::string_view source,
                            const MeshLimits& limits = {}, MeshReadReport* report = nullptr);

/// The checks read_mesh(bytes, ...) makes before OpenMesh parses anything (the size, then the
/// pre-scan: OBJ vertex and face lines, the OFF or PLY header, the STL size and ascii corners
/// or binary coordinates), alone: throws the MeshError read_mesh would throw for what they find,
/// and nothing for problems only the parse itself finds. Reads no mesh.
void validate_mesh_bytes(std::string_view bytes, MeshFormat format, std::string_view source,
                         const MeshLimits& limits = {});

/// Writes `mesh` to `path` (format from the extension: obj, off or ply; ply is binary
/// little-endian, written by OpenMesh; obj and off text print each coordinate as the shortest
/// decimal that reads back as the same float32, so positions round-trip exactly and values read
/// from a file are written as they were). obj also writes mesh.normals when it holds 3 floats a
/// vertex (`vn` lines, faces `f a//a b//b c//c`); ply and off write positions and faces only.
/// Writes a temporary file beside it, flushes it to disk and renames it, so no partial file is
/// ever left at `path`. Throws MeshError for an unknown extension or stl, a mesh with an index
/// out of range or a NaN/Inf position, or a file system error (a normal that is not finite, as
/// from coordinates near float's range, is written as 0 0 0).
void write_mesh(const Mesh& mesh, const std::string& path);

/// Serialises `mesh` (obj, off or ply) to bytes. Throws MeshError for stl.
std::string write_mesh(const Mesh& mesh, MeshFormat format);

}  // namespace deformd
