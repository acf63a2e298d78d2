#include "mesh_io.hpp"

#include <fcntl.h>
#include <unistd.h>

#include <OpenMesh/Core/IO/IOManager.hh>
#include <OpenMesh/Core/IO/exporter/BaseExporter.hh>
#include <OpenMesh/Core/IO/importer/BaseImporter.hh>
#include <OpenMesh/Core/System/omstream.hh>
#include <algorithm>
#include <atomic>
#include <cctype>
#include <cerrno>
#include <charconv>
#include <climits>
#include <cmath>
#include <cstdint>
#include <cstdio>
#include <cstdlib>
#include <cstring>
#include <filesystem>
#include <fstream>
#include <istream>
#include <limits>
#include <mutex>
#include <sstream>
#include <streambuf>
#include <utility>
#include <vector>

namespace deformd {

MeshError::MeshError(std::string source, std::string problem, Kind kind)
    : std::runtime_error(source + ": " + problem),
      source_(std::move(source)),
      problem_(std::move(problem)),
      kind_(kind) {}

namespace {

using OpenMesh::FaceHandle;
using OpenMesh::HalfedgeHandle;
using OpenMesh::VertexHandle;
namespace omio = OpenMesh::IO;

char lower(char c) {
  return static_cast<char>(std::tolower(static_cast<unsigned char>(c)));
}
bool is_space(char c) {
  return std::isspace(static_cast<unsigned char>(c)) != 0;
}

bool iequals(std::string_view a, std::string_view b) {
  return a.size() == b.size() && std::equal(a.begin(), a.end(), b.begin(),
                                            [](char x, char y) { return lower(x) == lower(y); });
}

std::string quoted(std::string_view text) {
  constexpr std::size_t max_shown = 40;
  std::string out = "'";
  for (char c : text.substr(0, max_shown))
    out += std::isprint(static_cast<unsigned char>(c)) ? c : '?';
  if (text.size() > max_shown) out += "...";
  return out + "'";
}

/// OpenMesh's reader and writer modules are singletons with per-call state (header options,
/// element lists, material tables), so at most one OpenMesh read or write runs at a time.
std::unique_lock<std::mutex> lock_openmesh() {
  static std::mutex mutex;
  static std::once_flag silenced;
  std::call_once(silenced, [] {
    // Problems reach callers as MeshError only, never as console output.
    ::omerr().disable();
    ::omlog().disable();
    ::omout().disable();
  });
  return std::unique_lock<std::mutex>(mutex);
}

/// A read-only, seekable stream buffer over bytes in memory, as `head` followed by `tail`
/// (a rewritten PLY header before the file's own body), without copying either.
class ByteStreamBuffer final : public std::streambuf {
 public:
  explicit ByteStreamBuffer(std::string_view head, std::string_view tail = {})
      : head_(head), tail_(tail) {
    set_position(0);
  }
  /// Position of the next byte to read, counted from the start of `head`.
  std::size_t offset() const { return base_ + std::size_t(gptr() - eback()); }

 protected:
  int_type underflow() override {
    if (gptr() < egptr()) return traits_type::to_int_type(*gptr());
    if (base_ == 0 && !tail_.empty()) {
      set_position(head_.size());
      return traits_type::to_int_type(*gptr());
    }
    return traits_type::eof();
  }
  pos_type seekoff(off_type off, std::ios_base::seekdir dir,
                   std::ios_base::openmode which) override {
    const auto size = off_type(head_.size() + tail_.size());
    const off_type base = dir == std::ios_base::beg   ? 0
                          : dir == std::ios_base::cur ? off_type(offset())
                                                      : size;
    const off_type target = base + off;
    if (!(which & std::ios_base::in) || target < 0 || target > size) return pos_type(off_type(-1));
    set_position(std::size_t(target));
    return pos_type(target);
  }
  pos_type seekpos(pos_type pos, std::ios_base::openmode which) override {
    return seekoff(off_type(pos), std::ios_base::beg, which);
  }

 private:
  void set_position(std::size_t position) {
    const bool in_tail = position >= head_.size() && !tail_.empty();
    const std::string_view part = in_tail ? tail_ : head_;
    base_ = in_tail ? head_.size() : 0;
    // The get area is never written through: no putback of a different character is possible.
    char* begin = const_cast<char*>(part.data());
    setg(begin, begin + (position - base_), begin + part.size());
  }

  std::string_view head_;
  std::string_view tail_;
  std::size_t base_ = 0;
};

/// Receives what OpenMesh's readers parse, as plain arrays: no half-edge structure, so no face
/// is refused as non-manifold and no vertex is duplicated or reordered. Polygons are fan-split.
/// Every limit and index is checked here, throwing MeshError to stop the reader at once.
class ArrayImporter final : public omio::BaseImporter {
 public:
  ArrayImporter(std::string_view source, const MeshLimits& limits, std::size_t byte_count)
      : source_(source), limits_(limits), byte_count_(byte_count) {}

  std::vector<float> positions;
  std::vector<std::uint32_t> triangles;
  std::size_t polygons_triangulated = 0;
  std::size_t short_faces = 0;  ///< faces of fewer than three corners, dropped
  std::size_t polygon_count = 0;

  VertexHandle add_vertex(const OpenMesh::Vec3f& point) override {
    const VertexHandle vh = add_vertex();
    set_point(vh, point);
    return vh;
  }
  VertexHandle add_vertex(const OpenMesh::Vec3d& point) override {
    for (int k = 0; k < 3; ++k) {
      if (!std::isfinite(point[k]) || std::abs(point[k]) > std::numeric_limits<float>::max()) {
        throw_non_finite(vertex_count());
      }
    }
    return add_vertex(OpenMesh::Vec3f(point));
  }
  VertexHandle add_vertex() override {
    const std::size_t count = vertex_count();
    if (count >= limits_.max_vertices || count >= std::size_t(INT_MAX)) {
      throw MeshError(
          std::string(source_),
          "more than " + std::to_string(limits_.max_vertices) + " vertices, over the vertex limit",
          MeshError::Kind::over_limit);
    }
    positions.insert(positions.end(), {0.0f, 0.0f, 0.0f});
    return VertexHandle(static_cast<int>(count));
  }
  void set_point(VertexHandle vh, const OpenMesh::Vec3f& point) override {
    const std::size_t i = checked_vertex(vh, "a vertex position");
    if (!std::isfinite(point[0]) || !std::isfinite(point[1]) || !std::isfinite(point[2])) {
      throw_non_finite(i);
    }
    std::copy(point.data(), point.data() + 3, positions.begin() + std::ptrdiff_t(3 * i));
  }

  FaceHandle add_face(const VHandles& corners) override {
    const std::size_t face = polygon_count++;
    if (corners.size() < 3) {
      ++short_faces;
      return FaceHandle();
    }
    for (const VertexHandle corner : corners) {
      if (corner.idx() < 0 || std::size_t(corner.idx()) >= vertex_count()) {
        throw MeshError(std::string(source_),
                        "face " + std::to_string(face) + " refers to a missing vertex (index " +
                            std::to_string(corner.idx()) + ", counting from 0, of " +
                            std::to_string(vertex_count()) + " vertices)");
      }
    }
    if (face_count() + corners.size() - 2 > limits_.max_faces) throw_face_limit();
    if (corners.size() > 3) ++polygons_triangulated;
    const auto first = static_cast<std::uint32_t>(corners[0].idx());
    for (std::size_t k = 1; k + 1 < corners.size(); ++k) {
      triangles.insert(triangles.end(), {first, static_cast<std::uint32_t>(corners[k].idx()),
                                         static_cast<std::uint32_t>(corners[k + 1].idx())});
    }
    return FaceHandle(static_cast<int>(std::min<std::size_t>(face, INT_MAX)));
  }

  void reserve(unsigned int vertices, unsigned int /*edges*/, unsigned int faces) override {
    if (vertices > limits_.max_vertices) {
      throw MeshError(std::string(source_),
                      "the header declares " + std::to_string(vertices) +
                          " vertices, over the limit of " + std::to_string(limits_.max_vertices),
                      MeshError::Kind::over_limit);
    }
    if (faces > limits_.max_faces) {
      throw MeshError(std::string(source_),
                      "the header declares " + std::to_string(faces) +
                          " faces, over the limit of " + std::to_string(limits_.max_faces),
                      MeshError::Kind::over_limit);
    }
    // A header may claim more than the data holds: reserve no more than the bytes can carry
    // (a vertex or a face takes at least six bytes even as text).
    const std::size_t plausible = byte_count_ / 6;
    positions.reserve(3 * std::min<std::size_t>(vertices, plausible));
    triangles.reserve(3 * std::min<std::size_t>(faces, plausible));
  }

  std::size_t n_vertices() const override { return vertex_count(); }
  std::size_t n_faces() const override { return polygon_count; }
  std::size_t n_edges() const override { return 0; }

  // Attributes deformd does not keep (normals are recomputed, colours and texture coordinates
  // are dropped); the half-edge calls are used by OpenMesh's own .om format only.
  HalfedgeHandle add_edge(VertexHandle, VertexHandle) override { return HalfedgeHandle(); }
  FaceHandle add_face(HalfedgeHandle) override { return FaceHandle(); }
  void add_face_texcoords(FaceHandle, VertexHandle, const std::vector<OpenMesh::Vec2f>&) override {}
  void add_face_texcoords(FaceHandle, VertexHandle, const std::vector<OpenMesh::Vec3f>&) override {}
  void set_face_texindex(FaceHandle, int) override {}
  void set_halfedge(VertexHandle, HalfedgeHandle) override {}
  void set_normal(VertexHandle, const OpenMesh::Vec3f&) override {}
  void set_normal(VertexHandle, const OpenMesh::Vec3d&) override {}
  void set_color(VertexHandle, const OpenMesh::Vec3uc&) override {}
  void set_color(VertexHandle, const OpenMesh::Vec4uc&) override {}
  void set_color(VertexHandle, const OpenMesh::Vec3f&) override {}
  void set_color(VertexHandle, const OpenMesh::Vec4f&) override {}
  void set_texcoord(VertexHandle, const OpenMesh::Vec2f&) override {}
  void set_status(VertexHandle, const OpenMesh::Attributes::StatusInfo&) override {}
  void set_next(HalfedgeHandle, HalfedgeHandle) override {}
  void set_face(HalfedgeHandle, FaceHandle) override {}
  void request_face_texcoords2D() override {}
  void set_texcoord(HalfedgeHandle, const OpenMesh::Vec2f&) override {}
  void set_texcoord(VertexHandle, const OpenMesh::Vec3f&) override {}
  void set_texcoord(HalfedgeHandle, const OpenMesh::Vec3f&) override {}
  void set_status(HalfedgeHandle, const OpenMesh::Attributes::StatusInfo&) override {}
  void set_color(OpenMesh::EdgeHandle, const OpenMesh::Vec3uc&) override {}
  void set_color(OpenMesh::EdgeHandle, const OpenMesh::Vec4uc&) override {}
  void set_color(OpenMesh::EdgeHandle, const OpenMesh::Vec3f&) override {}
  void set_color(OpenMesh::EdgeHandle, const OpenMesh::Vec4f&) override {}
  void set_status(OpenMesh::EdgeHandle, const OpenMesh::Attributes::StatusInfo&) override {}
  void set_normal(FaceHandle, const OpenMesh::Vec3f&) override {}
  void set_normal(FaceHandle, const OpenMesh::Vec3d&) override {}
  void set_color(FaceHandle, const OpenMesh::Vec3uc&) override {}
  void set_color(FaceHandle, const OpenMesh::Vec4uc&) override {}
  void set_color(FaceHandle, const OpenMesh::Vec3f&) override {}
  void set_color(FaceHandle, const OpenMesh::Vec4f&) override {}
  void set_status(FaceHandle, const OpenMesh::Attributes::StatusInfo&) override {}
  void add_texture_information(int, std::string) override {}

  std::size_t vertex_count() const { return positions.size() / 3; }
  std::size_t face_count() const { return triangles.size() / 3; }

  [[noreturn]] void throw_face_limit() const {
    throw MeshError(
        std::string(source_),
        "more than " + std::to_string(limits_.max_faces) + " triangles, over the face limit",
        MeshError::Kind::over_limit);
  }

 private:
  std::size_t checked_vertex(VertexHandle vh, const char* what) const {
    if (vh.idx() < 0 || std::size_t(vh.idx()) >= vertex_count()) {
      throw MeshError(std::string(source_), std::string(what) + " refers to a missing vertex " +
                                                std::to_string(vh.idx()));
    }
    return std::size_t(vh.idx());
  }
  [[noreturn]] void throw_non_finite(std::size_t vertex) const {
    throw MeshError(std::string(source_),
                    "vertex " + std::to_string(vertex) + " has a NaN or infinite coordinate");
  }

  std::string_view source_;
  const MeshLimits& limits_;
  std::size_t byte_count_;
};

/// Hands plain arrays to OpenMesh's writers: positions and triangles only, in their order.
class ArrayExporter final : public omio::BaseExporter {
 public:
  explicit ArrayExporter(const Mesh& mesh) : mesh_(mesh) {}

  OpenMesh::Vec3f point(VertexHandle vh) const override {
    const float* p = mesh_.positions.data() + 3 * std::size_t(vh.idx());
    return OpenMesh::Vec3f(p[0], p[1], p[2]);
  }
  OpenMesh::Vec3d pointd(VertexHandle vh) const override { return OpenMesh::Vec3d(point(vh)); }
  bool is_point_double() const override { return false; }
  unsigned int get_vhandles(FaceHandle fh, std::vector<VertexHandle>& corners) const override {
    const std::uint32_t* t = mesh_.triangles.data() + 3 * std::size_t(fh.idx());
    corners.assign({VertexHandle(int(t[0])), VertexHandle(int(t[1])), VertexHandle(int(t[2]))});
    return 3;
  }
  std::size_t n_vertices() const override { return mesh_.vertex_count(); }
  std::size_t n_faces() const override { return mesh_.face_count(); }
  std::size_t n_edges() const override { return 0; }
  bool is_triangle_mesh() const override { return true; }
  // The PLY writer looks for custom properties in a kernel: this one has none.
  const OpenMesh::BaseKernel* kernel() override { return &no_properties_; }

  // Attributes that are not written (no option asks for them).
  OpenMesh::Vec3f normal(VertexHandle) const override { return {0, 0, 0}; }
  OpenMesh::Vec3d normald(VertexHandle) const override { return {0, 0, 0}; }
  bool is_normal_double() const override { return false; }
  OpenMesh::Vec3uc color(VertexHandle) const override { return {0, 0, 0}; }
  OpenMesh::Vec4uc colorA(VertexHandle) const override { return {0, 0, 0, 0}; }
  OpenMesh::Vec3ui colori(VertexHandle) const override { return {0, 0, 0}; }
  OpenMesh::Vec4ui colorAi(VertexHandle) const override { return {0, 0, 0, 0}; }
  OpenMesh::Vec3f colorf(VertexHandle) const override { return {0, 0, 0}; }
  OpenMesh::Vec4f colorAf(VertexHandle) const override { return {0, 0, 0, 0}; }
  OpenMesh::Vec2f texcoord(VertexHandle) const override { return {0, 0}; }
  OpenMesh::Vec2f texcoord(HalfedgeHandle) const override { return {0, 0}; }
  OpenMesh::Attributes::StatusInfo status(VertexHandle) const override { return {}; }
  HalfedgeHandle getHeh(FaceHandle, VertexHandle) const override { return HalfedgeHandle(); }
  unsigned int get_face_texcoords(std::vector<OpenMesh::Vec2f>&) const override { return 0; }
  OpenMesh::Vec3f normal(FaceHandle) const override { return {0, 0, 0}; }
  OpenMesh::Vec3d normald(FaceHandle) const override { return {0, 0, 0}; }
  OpenMesh::Vec3uc color(FaceHandle) const override { return {0, 0, 0}; }
  OpenMesh::Vec4uc colorA(FaceHandle) const override { return {0, 0, 0, 0}; }
  OpenMesh::Vec3ui colori(FaceHandle) const override { return {0, 0, 0}; }
  OpenMesh::Vec4ui colorAi(FaceHandle) const override { return {0, 0, 0, 0}; }
  OpenMesh::Vec3f colorf(FaceHandle) const override { return {0, 0, 0}; }
  OpenMesh::Vec4f colorAf(FaceHandle) const override { return {0, 0, 0, 0}; }
  OpenMesh::Attributes::StatusInfo status(FaceHandle) const override { return {}; }
  OpenMesh::Vec3uc color(OpenMesh::EdgeHandle) const override { return {0, 0, 0}; }
  OpenMesh::Vec4uc colorA(OpenMesh::EdgeHandle) const override { return {0, 0, 0, 0}; }
  OpenMesh::Vec3ui colori(OpenMesh::EdgeHandle) const override { return {0, 0, 0}; }
  OpenMesh::Vec4ui colorAi(OpenMesh::EdgeHandle) const override { return {0, 0, 0, 0}; }
  OpenMesh::Vec3f colorf(OpenMesh::EdgeHandle) const override { return {0, 0, 0}; }
  OpenMesh::Vec4f colorAf(OpenMesh::EdgeHandle) const override { return {0, 0, 0, 0}; }
  OpenMesh::Attributes::StatusInfo status(OpenMesh::EdgeHandle) const override { return {}; }
  int get_halfedge_id(VertexHandle) override { return -1; }
  int get_halfedge_id(FaceHandle) override { return -1; }
  int get_next_halfedge_id(HalfedgeHandle) override { return -1; }
  int get_to_vertex_id(HalfedgeHandle) override { return -1; }
  int get_face_id(HalfedgeHandle) override { return -1; }
  OpenMesh::Attributes::StatusInfo status(HalfedgeHandle) const override { return {}; }

 private:
  const Mesh& mesh_;
  OpenMesh::BaseKernel no_properties_;
};

// ---- Checks before OpenMesh sees the data -------------------------------------------------

/// Lines of text, split at '\n', with their 1-based numbers.
class LineCursor {
 public:
  explicit LineCursor(std::string_view text) : text_(text) {}
  bool next(std::string_view& line) {
    if (pos_ >= text_.size()) return false;
    const std::size_t end = std::min(text_.find('\n', pos_), text_.size());
    line = text_.substr(pos_, end - pos_);
    start_ = pos_;
    pos_ = end + 1;
    ++number_;
    return true;
  }
  std::size_t number() const { return number_; }
  bool at_end() const { return pos_ >= text_.size(); }
  std::size_t line_start() const { return start_; }

 private:
  std::string_view text_;
  std::size_t pos_ = 0;
  std::size_t start_ = 0;
  std::size_t number_ = 0;
};

std::string_view trim(std::string_view s) {
  while (!s.empty() && is_space(s.front())) s.remove_prefix(1);
  while (!s.empty() && is_space(s.back())) s.remove_suffix(1);
  return s;
}

/// Next whitespace-separated token of `s`, removed from it; empty at the end.
std::string_view next_token(std::string_view& s) {
  while (!s.empty() && is_space(s.front())) s.remove_prefix(1);
  std::size_t n = 0;
  while (n < s.size() && !is_space(s[n])) ++n;
  const std::string_view token = s.substr(0, n);
  s.remove_prefix(n);
  return token;
}

enum class NumberStatus { ok, non_finite, malformed };

NumberStatus parse_coordinate(std::string_view token) {
  if (!token.empty() && token.front() == '+') token.remove_prefix(1);
  float value = 0;
  const auto [end, ec] = std::from_chars(token.data(), token.data() + token.size(), value);
  if (token.empty() || end != token.data() + token.size()) return NumberStatus::malformed;
  if (ec == std::errc::result_out_of_range) {
    // Overflow is an infinite coordinate; underflow to a denormal or zero is a number.
    const double wide = std::strtod(std::string(token).c_str(), nullptr);
    return std::abs(wide) > 1.0 ? NumberStatus::non_finite : NumberStatus::ok;
  }
  if (ec != std::errc()) return NumberStatus::malformed;
  return std::isfinite(value) ? NumberStatus::ok : NumberStatus::non_finite;
}

/// Checks three coordinates at the front of `rest` (removed from it); throws with the line.
void check_coordinates(std::string_view& rest, std::string_view source, std::size_t line,
                       const char* what) {
  for (int k = 0; k < 3; ++k) {
    const std::string_view token = next_token(rest);
    const auto where = " at line " + std::to_string(line);
    if (token.empty()) {
      throw MeshError(std::string(source), std::string(what) + " needs three coordinates" + where);
    }
    switch (parse_coordinate(token)) {
      case NumberStatus::ok:
        break;
      case NumberStatus::non_finite:
        throw MeshError(std::string(source), "NaN or infinite coordinate " + quoted(token) + where);
      case NumberStatus::malformed:
        throw MeshError(std::string(source), "cannot read coordinate " + quoted(token) + where);
    }
  }
}

/// What the OBJ pre-scan found. OpenMesh's OBJ reader silently skips a "v" line it cannot
/// parse (shifting every later index), drops a face with fewer than three distinct corners,
/// and opens any file a "mtllib" line names; the scan rejects the first and counts the second,
/// and `patched` holds a copy with "mtllib" lines turned into comments when there are any.
struct ObjScan {
  std::size_t vertex_lines = 0;
  std::size_t face_lines = 0;
  std::string patched;
  bool has_patch = false;
};

ObjScan scan_obj(std::string_view text, std::string_view source, const MeshLimits& limits) {
  ObjScan scan;
  std::size_t triangle_count = 0;
  LineCursor lines(text);
  std::string_view line;
  while (lines.next(line)) {
    std::string_view rest = trim(line);
    if (rest.empty() || rest.front() == '#') continue;
    const std::string_view keyword = next_token(rest);
    const std::size_t number = lines.number();
    if (keyword == "v") {
      check_coordinates(rest, source, number, "a vertex");
      if (++scan.vertex_lines > limits.max_vertices) {
        throw MeshError(
            std::string(source),
            "more than " + std::to_string(limits.max_vertices) + " vertices, over the vertex limit",
            MeshError::Kind::over_limit);
      }
    } else if (keyword == "f") {
      std::size_t corners = 0;
      for (std::string_view corner = next_token(rest); !corner.empty();
           corner = next_token(rest), ++corners) {
        const std::string_view index = corner.substr(0, corner.find('/'));
        long value = 0;
        const auto [end, ec] = std::from_chars(index.data(), index.data() + index.size(), value);
        if (index.empty() || end != index.data() + index.size() ||
            (ec != std::errc() && ec != std::errc::result_out_of_range) || value == 0) {
          throw MeshError(std::string(source), "bad face corner " + quoted(corner) + " at line " +
                                                   std::to_string(number) +
                                                   " (OBJ indices count from 1)");
        }
        // OpenMesh reads an index as an int and drops a face whose index overflows it.
        if (ec == std::errc::result_out_of_range || value > INT_MAX || value < -INT_MAX) {
          throw MeshError(std::string(source), "face corner " + quoted(corner) + " at line " +
                                                   std::to_string(number) +
                                                   " is out of range (|index| <= 2147483647)");
        }
      }
      ++scan.face_lines;
      if (corners >= 3) triangle_count += corners - 2;
      if (triangle_count > limits.max_faces) {
        throw MeshError(
            std::string(source),
            "more than " + std::to_string(limits.max_faces) + " triangles, over the face limit",
            MeshError::Kind::over_limit);
      }
    } else if (keyword == "mtllib") {
      if (!scan.has_patch) scan.patched.assign(text);
      scan.has_patch = true;
      scan.patched[lines.line_start() + std::size_t(keyword.data() - line.data())] = '#';
    }
  }
  return scan;
}

/// ASCII OFF as OpenMesh's reader accepts it: reading starts at the header keyword, comments
/// ('#' to the end of a line) are blanked out and the text ends with a newline; `patched`
/// holds the copy when anything had to change.
struct OffText {
  std::string patched;
  std::string_view text;
  std::size_t first_line = 1;   ///< line number of text's first line in the original
  std::size_t first_byte = 0;   ///< where text starts in the original
  std::string_view keyword;     ///< "OFF", "COFF", "NOFF", ...
  std::size_t keyword_end = 0;  ///< where it ends in text (and in the original's part)
};

/// One of the three counts after the OFF header keyword (`what`: "vertex", "face", "edge"):
/// an integer >= 0, else a MeshError naming it (OpenMesh reads them as unsigned, so "-3" would
/// become 4294967293).
std::uint64_t off_count(std::string_view token, const char* what, std::string_view source) {
  std::uint64_t value = 0;
  const auto [end, ec] = std::from_chars(token.data(), token.data() + token.size(), value);
  if (token.empty() || ec != std::errc() || end != token.data() + token.size()) {
    throw MeshError(std::string(source), std::string("the ") + what + " count " + quoted(token) +
                                             " after the OFF header is not a count (an "
                                             "integer >= 0)");
  }
  return value;
}

/// Finds the OFF header: skips blank and comment lines, checks the keyword (refusing OFF
/// BINARY) and sets first_line, first_byte, keyword and keyword_end, with `text` the original
/// from the keyword on (not patched).
OffText find_off_header(std::string_view bytes, std::string_view source) {
  OffText off;
  std::string_view rest = bytes;
  // Skip blank and comment lines before the header.
  while (true) {
    const std::size_t start = rest.find_first_not_of(" \t\r\n\f\v");
    if (start == std::string_view::npos) {
      throw MeshError(std::string(source), "not an OFF file: no 'OFF' header");
    }
    off.first_line +=
        std::size_t(std::count(rest.begin(), rest.begin() + std::ptrdiff_t(start), '\n'));
    rest.remove_prefix(start);
    if (rest.front() != '#') break;
    const std::size_t end = rest.find('\n');
    if (end == std::string_view::npos) {
      throw MeshError(std::string(source), "not an OFF file: no 'OFF' header");
    }
    rest.remove_prefix(end);
  }
  std::string_view header_line = rest.substr(0, rest.find('\n'));
  const std::string_view keyword = next_token(header_line);
  if (keyword.size() < 3 || keyword.size() > 8 || keyword.substr(keyword.size() - 3) != "OFF") {
    throw MeshError(std::string(source),
                    "not an OFF file: it starts with " + quoted(keyword) + " instead of 'OFF'");
  }
  const std::size_t keyword_end = std::size_t(keyword.data() + keyword.size() - rest.data());
  if (next_token(header_line) == "BINARY") {
    // OpenMesh 9 misreads it from a stream.
    throw MeshError(std::string(source), "binary OFF is not supported (use ascii OFF or PLY)");
  }
  off.first_byte = std::size_t(rest.data() - bytes.data());
  off.text = rest;
  off.keyword = keyword;
  off.keyword_end = keyword_end;
  return off;
}

OffText prepare_off(std::string_view bytes, std::string_view source) {
  OffText off = find_off_header(bytes, source);
  const std::string_view rest = off.text;
  const std::size_t keyword_end = off.keyword_end;
  std::string_view header_line = rest.substr(keyword_end, rest.find('\n') - keyword_end);
  // Counts on the header line ("OFF 8 6 0") go to the next line, where OpenMesh looks.
  const bool counts_on_header_line = !trim(header_line).empty();
  if (counts_on_header_line || rest.find('#') != std::string_view::npos || rest.back() != '\n') {
    off.patched.assign(rest);
    if (counts_on_header_line) off.patched[keyword_end] = '\n';
    for (std::size_t i = off.patched.find('#'); i != std::string::npos;
         i = off.patched.find('#', i)) {
      for (; i < off.patched.size() && off.patched[i] != '\n'; ++i) off.patched[i] = ' ';
    }
    if (off.patched.back() != '\n') off.patched.push_back('\n');
    off.text = off.patched;
  }
  std::string_view counts = off.text.substr(keyword_end);
  for (const char* what : {"vertex", "face", "edge"}) off_count(next_token(counts), what, source);
  return off;
}

/// A PLY file as OpenMesh's reader can take it: its header checked and rewritten in the one
/// layout that reader parses safely (it crashes on a property before any element, loops on a
/// header without end_header, and misplaces binary data after a comment or stray spaces),
/// followed by the file's own body.
struct PlyText {
  std::string header;
  std::string_view body;
  std::size_t body_first_line = 1;
  std::size_t body_offset = 0;
  bool binary = false;
};

bool is_ply_scalar_type(std::string_view type) {
  for (const std::string_view known :
       {"char", "uchar", "short", "ushort", "int", "uint", "float", "double", "int8", "uint8",
        "int16", "uint16", "int32", "uint32", "float32", "float64"}) {
    if (type == known) return true;
  }
  return false;
}

/// The list-count type of the same size that OpenMesh reads (it knows uchar, uint16 and int);
/// empty if `type` cannot count.
std::string_view ply_count_type(std::string_view type) {
  for (const std::string_view one : {"uchar", "uint8", "char", "int8"}) {
    if (type == one) return "uchar";
  }
  for (const std::string_view two : {"ushort", "uint16", "short", "int16"}) {
    if (type == two) return "uint16";
  }
  for (const std::string_view four : {"int", "uint", "int32", "uint32"}) {
    if (type == four) return "int";
  }
  return {};
}

/// The MeshError for `problem` found at line `line` of a PLY header.
MeshError ply_header_error(std::string_view source, const std::string& problem, std::size_t line) {
  return MeshError(std::string(source),
                   problem + " (PLY header line " + std::to_string(line) + ")");
}

/// The MeshError (Kind::over_limit) for a header declaring `count` `what`, over `limit`.
MeshError ply_over_limit(std::string_view source, std::uint32_t count, const char* what,
                         std::size_t limit) {
  return MeshError(std::string(source),
                   "the header declares " + std::to_string(count) + " " + what +
                       ", over the limit of " + std::to_string(limit),
                   MeshError::Kind::over_limit);
}

enum class PlyElement { none, vertex, face, other };

/// What the PLY header has declared so far: the element being declared, what it and the ones
/// before it hold, the format, and the element and property lines rewritten.
struct PlyHeader {
  PlyElement element = PlyElement::none;
  bool seen_face = false;
  int coordinates = 0;
  bool has_indices = false;
  std::string format;
  std::string declarations;
  std::uint32_t element_size = 0;
  int element_properties = 0;
};

/// Throws unless the element being declared is complete: properties if it has records, x, y
/// and z for the vertex element, a corner list for the face element. `line`: for the message.
void check_ply_element_complete(const PlyHeader& header, std::string_view source,
                                std::size_t line) {
  if (header.element_size > 0 && header.element_properties == 0) {
    // OpenMesh would loop over its records without reading anything.
    throw ply_header_error(source, "an element without properties", line);
  }
  if (header.element == PlyElement::vertex && header.coordinates != 3) {
    throw ply_header_error(source, "the vertex element needs properties x, y and z", line);
  }
  if (header.element == PlyElement::face && !header.has_indices) {
    throw ply_header_error(source, "the face element needs a 'vertex_indices' list", line);
  }
}

/// Throws if a header line holds a character that is neither printable nor a tab or a CR.
void check_ply_header_characters(std::string_view text, std::string_view source, std::size_t line) {
  for (const char c : text) {
    if (!std::isprint(static_cast<unsigned char>(c)) && c != '\t' && c != '\r') {
      throw ply_header_error(source, "not a PLY header: it holds a binary character", line);
    }
  }
}

/// Reads a "format" line (`rest`: what follows the keyword) into header.format; throws for a
/// repeated or misplaced one, big-endian binary or an unknown format.
void read_ply_format(std::string_view rest, PlyHeader& header, std::string_view source,
                     std::size_t line) {
  const std::string_view type = next_token(rest);
  if (!header.format.empty() || header.element != PlyElement::none) {
    throw ply_header_error(source, "misplaced or repeated 'format'", line);
  }
  if (type == "binary_big_endian") {
    throw ply_header_error(source, "big-endian binary PLY is not supported", line);
  }
  if (type != "ascii" && type != "binary_little_endian") {
    throw ply_header_error(source, "unknown PLY format " + quoted(type), line);
  }
  header.format = type;
}

/// Reads an "element" line (`text`; `rest`: what follows the keyword): checks that the previous
/// element is complete and the count is within `limits`, starts the new element and appends
/// its declaration.
void read_ply_element(std::string_view text, std::string_view rest, PlyHeader& header,
                      std::string_view source, const MeshLimits& limits, std::size_t line) {
  check_ply_element_complete(header, source, line);
  const std::string_view name = next_token(rest);
  const std::string_view count_text = next_token(rest);
  std::uint32_t count = 0;
  const auto [end, ec] =
      std::from_chars(count_text.data(), count_text.data() + count_text.size(), count);
  if (name.empty() || count_text.empty() || ec != std::errc() ||
      end != count_text.data() + count_text.size() || !next_token(rest).empty()) {
    throw ply_header_error(source, "bad element line " + quoted(trim(text)), line);
  }
  header.element = name == "vertex" ? PlyElement::vertex
                   : name == "face" ? PlyElement::face
                                    : PlyElement::other;
  if (header.element == PlyElement::vertex && count > limits.max_vertices) {
    throw ply_over_limit(source, count, "vertices", limits.max_vertices);
  }
  if (header.element == PlyElement::face && count > limits.max_faces) {
    throw ply_over_limit(source, count, "faces", limits.max_faces);
  }
  header.seen_face = header.seen_face || header.element == PlyElement::face;
  header.element_size = count;
  header.element_properties = 0;
  header.declarations += "element " + std::string(name) + " " + std::to_string(count) + "\n";
}

/// Reads a list property (`text`; `rest`: what follows "property list"): the face corner list,
/// or any list of an element after the faces; appends its declaration with the count type
/// OpenMesh reads.
void read_ply_list_property(std::string_view text, std::string_view rest, PlyHeader& header,
                            std::string_view source, std::size_t line) {
  const std::string_view count_type = ply_count_type(next_token(rest));
  const std::string_view entry_type = next_token(rest);
  const std::string_view name = next_token(rest);
  if (count_type.empty() || !is_ply_scalar_type(entry_type) || name.empty()) {
    throw ply_header_error(source, "bad list property " + quoted(trim(text)), line);
  }
  // OpenMesh reads the face corner list only and misreads other lists, except after
  // the faces, where it stops reading.
  const bool corners = header.element == PlyElement::face && !header.has_indices &&
                       (name == "vertex_indices" || name == "vertex_index");
  if (!corners && !(header.seen_face && header.element == PlyElement::other)) {
    throw ply_header_error(source, "unsupported list property " + quoted(name), line);
  }
  header.has_indices = header.has_indices || corners;
  header.declarations += "property list " + std::string(count_type) + " " +
                         std::string(entry_type) + " " + std::string(name) + "\n";
}

/// Reads a scalar property of type `type` (`text`; `rest`: what follows the type): counts the
/// vertex coordinates and appends its declaration; throws for one OpenMesh would misread.
void read_ply_scalar_property(std::string_view text, std::string_view type, std::string_view rest,
                              PlyHeader& header, std::string_view source, std::size_t line) {
  const std::string_view name = next_token(rest);
  if (!is_ply_scalar_type(type) || name.empty()) {
    throw ply_header_error(source, "bad property " + quoted(trim(text)), line);
  }
  if (header.element == PlyElement::face && !header.has_indices) {
    // OpenMesh's ascii reader loses its place on these.
    throw ply_header_error(source, "face properties before 'vertex_indices' are not supported",
                           line);
  }
  if (header.element == PlyElement::vertex && (name == "x" || name == "y" || name == "z")) {
    ++header.coordinates;
  }
  header.declarations += "property " + std::string(type) + " " + std::string(name) + "\n";
}

/// Reads a "property" line (`text`; `rest`: what follows the keyword) of the current element.
void read_ply_property(std::string_view text, std::string_view rest, PlyHeader& header,
                       std::string_view source, std::size_t line) {
  if (header.element == PlyElement::none) {
    throw ply_header_error(source, "a property before any element", line);
  }
  ++header.element_properties;
  const std::string_view type = next_token(rest);
  if (type == "list") {
    read_ply_list_property(text, rest, header, source, line);
  } else {
    read_ply_scalar_property(text, type, rest, header, source, line);
  }
}

/// Reads header line number `line` (after "ply") into `header`; returns true at end_header,
/// once the last element is checked complete. Comments and blank lines are skipped.
bool read_ply_header_line(std::string_view text, PlyHeader& header, std::string_view source,
                          const MeshLimits& limits, std::size_t line) {
  check_ply_header_characters(text, source, line);
  std::string_view rest = text;
  const std::string_view keyword = next_token(rest);
  if (keyword.empty() || keyword == "comment" || keyword == "obj_info") return false;
  if (keyword == "end_header") {
    check_ply_element_complete(header, source, line);
    return true;
  }
  if (keyword == "format") {
    read_ply_format(rest, header, source, line);
  } else if (keyword == "element") {
    read_ply_element(text, rest, header, source, limits, line);
  } else if (keyword == "property") {
    read_ply_property(text, rest, header, source, line);
  } else {
    throw ply_header_error(source, "unknown PLY header keyword " + quoted(keyword), line);
  }
  return false;
}

/// Checks the PLY header of `bytes` and rewrites it (PlyText); throws MeshError for a header
/// OpenMesh's reader would crash, loop on or misread, or declaring counts over `limits`.
PlyText prepare_ply(std::string_view bytes, std::string_view source, const MeshLimits& limits) {
  LineCursor lines(bytes);
  std::string_view line;
  if (!lines.next(line) || trim(line) != "ply") {
    throw MeshError(std::string(source), "not a PLY file: it does not start with 'ply'");
  }
  PlyHeader header;
  do {
    if (!lines.next(line)) {
      throw MeshError(std::string(source), "the PLY header has no end_header (truncated file?)");
    }
  } while (!read_ply_header_line(line, header, source, limits, lines.number()));
  if (header.format.empty()) {
    throw MeshError(std::string(source), "the PLY header has no format line");
  }
  PlyText ply;
  ply.binary = header.format != "ascii";
  ply.header = "ply\nformat " + header.format + " 1.0\n" + header.declarations + "end_header\n";
  ply.body_offset = std::min(bytes.size(), lines.line_start() + line.size() + 1);
  ply.body = bytes.substr(ply.body_offset);
  ply.body_first_line = lines.number() + 1;
  return ply;
}

std::uint32_t load_u32_le(const char* p) {
  std::uint32_t v = 0;
  for (int k = 3; k >= 0; --k) v = (v << 8) | static_cast<unsigned char>(p[k]);
  return v;
}

float load_f32_le(const char* p) {
  const std::uint32_t bits = load_u32_le(p);
  float value;
  std::memcpy(&value, &bits, sizeof value);
  return value;
}

constexpr std::size_t stl_header_bytes = 84;
constexpr std::size_t stl_triangle_bytes = 50;

/// Binary when the size is exactly what the triangle count after the 80-byte header says
/// (binary files may start with "solid" too); ascii when it starts with "solid".
bool stl_is_binary(std::string_view bytes, std::string_view source) {
  if (bytes.size() >= stl_header_bytes) {
    const std::uint64_t count = load_u32_le(bytes.data() + 80);
    if (stl_header_bytes + stl_triangle_bytes * count == bytes.size()) return true;
  }
  const std::string_view text = trim(bytes.substr(0, 64));
  if (text.size() >= 5 && iequals(text.substr(0, 5), "solid")) return false;
  throw MeshError(std::string(source),
                  "not an STL file: neither ascii (starting with 'solid') nor binary (" +
                      std::to_string(bytes.size()) +
                      " bytes, which is not 84 + 50 x the triangle count in the header)");
}

/// Checks a binary STL's triangle count against the limit and its corners for NaN/Inf.
/// Returns the triangle count.
std::size_t check_binary_stl(std::string_view bytes, std::string_view source,
                             const MeshLimits& limits) {
  const std::size_t count = load_u32_le(bytes.data() + 80);
  if (count > limits.max_faces) {
    throw MeshError(std::string(source),
                    "the header declares " + std::to_string(count) +
                        " triangles, over the limit of " + std::to_string(limits.max_faces),
                    MeshError::Kind::over_limit);
  }
  for (std::size_t t = 0; t < count; ++t) {
    const char* corners = bytes.data() + stl_header_bytes + stl_triangle_bytes * t + 12;
    for (int k = 0; k < 9; ++k) {
      if (!std::isfinite(load_f32_le(corners + 4 * k))) {
        throw MeshError(std::string(source),
                        "triangle " + std::to_string(t) + " has a NaN or infinite coordinate");
      }
    }
  }
  return count;
}

/// OpenMesh's ascii STL reader takes the three lines after each line holding "outer" as the
/// corners, and silently keeps the previous values where one does not parse: check them first.
/// Returns the number of facets.
std::size_t check_ascii_stl(std::string_view text, std::string_view source,
                            const MeshLimits& limits) {
  std::size_t facets = 0;
  LineCursor lines(text);
  std::string_view line;
  while (lines.next(line)) {
    if (line.find("outer") == std::string_view::npos &&
        line.find("OUTER") == std::string_view::npos) {
      continue;
    }
    if (++facets > limits.max_faces) {
      throw MeshError(
          std::string(source),
          "more than " + std::to_string(limits.max_faces) + " triangles, over the face limit",
          MeshError::Kind::over_limit);
    }
    for (int corner = 0; corner < 3; ++corner) {
      if (!lines.next(line)) {
        throw MeshError(std::string(source),
                        "facet " + std::to_string(facets - 1) + " ends early (truncated file?)");
      }
      std::string_view rest = line;
      if (trim(line).empty() && lines.at_end()) {
        throw MeshError(std::string(source),
                        "facet " + std::to_string(facets - 1) + " ends early (truncated file?)");
      }
      if (!iequals(next_token(rest), "vertex")) {
        throw MeshError(std::string(source), "expected 'vertex x y z' at line " +
                                                 std::to_string(lines.number()) + ", found " +
                                                 quoted(trim(line)));
      }
      check_coordinates(rest, source, lines.number(), "a vertex");
    }
  }
  return facets;
}

/// What went wrong where an OpenMesh reader's stream failed (reading stops at the first
/// failure: the stream throws).
std::string describe_stream_failure(std::string_view data, std::size_t offset,
                                    std::size_t first_line, std::size_t first_byte, bool binary) {
  offset = std::min(offset, data.size());
  if (binary) {
    return "truncated or malformed binary data at byte " + std::to_string(first_byte + offset);
  }
  const std::string line =
      std::to_string(first_line + std::size_t(std::count(
                                      data.begin(), data.begin() + std::ptrdiff_t(offset), '\n')));
  if (offset == data.size()) return "the data ends early at line " + line + " (truncated file?)";
  // The token the reader stopped in (partly read) or at.
  std::size_t begin = offset;
  while (begin > 0 && !is_space(data[begin - 1])) --begin;
  if (begin == offset) {
    while (begin < data.size() && is_space(data[begin])) ++begin;
  }
  std::size_t end = begin;
  while (end < data.size() && !is_space(data[end])) ++end;
  const std::string_view token = data.substr(begin, end - begin);
  if (token.empty()) return "the data ends early at line " + line + " (truncated file?)";
  if (parse_coordinate(token) == NumberStatus::non_finite ||
      iequals(token.substr(token.front() == '-' || token.front() == '+'), "nan")) {
    return "NaN or infinite coordinate " + quoted(token) + " at line " + line;
  }
  return "cannot read " + quoted(token) + " at line " + line;
}

/// The plain ascii OFF reader: one pass over the text, no OpenMesh, no copy. It reads what
/// OpenMesh's OFF reader reads from a file with the keyword "OFF" alone (no ST, C, N, 4 or n
/// prefix), number for number: after the keyword the three counts; then per vertex three
/// floats (rounded as istream >> float rounds them: correctly; a leading '+' allowed; an
/// underflow is the zero or denormal it rounds to), the rest of its line ignored; then per face
/// its corner count and that many corner indices as a stream of numbers (lines do not matter;
/// an index read as unsigned, so "-1" is the missing vertex -1), anything after the last face
/// ignored. '#' starts a comment to the end of its line. Stricter than the stream only on
/// malformed text: a number must end at whitespace, '#' or the end (the stream would read
/// "3abc" as 3 and go on). Every failure throws the MeshError the OpenMesh path gives for the
/// same place (describe_stream_failure).
class PlainOffReader {
 public:
  /// `off`: find_off_header's, of the plain keyword "OFF".
  PlainOffReader(const OffText& off, std::string_view source, ArrayImporter& importer)
      : text_(off.text), pos_(off.keyword_end), off_(off), source_(source), importer_(importer) {}

  void read() {
    const std::uint32_t vertex_count = next_count("vertex");
    const std::uint32_t face_count = next_count("face");
    next_count("edge");  // unused
    importer_.reserve(vertex_count, 3 * vertex_count, face_count);
    for (std::uint32_t i = 0; i < vertex_count; ++i) {
      OpenMesh::Vec3f point;
      for (int k = 0; k < 3; ++k) point[k] = next_float();
      importer_.add_vertex(point);
      const std::size_t end = text_.find('\n', pos_);
      pos_ = end == std::string_view::npos ? text_.size() : end + 1;
    }
    omio::BaseImporter::VHandles corners;
    for (std::uint32_t f = 0; f < face_count; ++f) {
      const std::uint32_t n = next_index();
      skip_space();
      // Each corner takes at least two bytes ("0 "): a count beyond that cannot be read.
      if (n > (text_.size() - pos_ + 1) / 2) fail();
      corners.resize(n);
      for (std::uint32_t k = 0; k < n; ++k) corners[k] = VertexHandle(int(next_index()));
      importer_.add_face(corners);
    }
  }

 private:
  /// isspace in the C locale, inline (the stream's whitespace).
  static bool blank(char c) { return c == ' ' || (c >= '\t' && c <= '\r'); }

  /// Skips whitespace and comments ('#' to the end of its line).
  void skip_space() {
    while (pos_ < text_.size()) {
      const char c = text_[pos_];
      if (c == '#') {
        const std::size_t end = text_.find('\n', pos_);
        pos_ = end == std::string_view::npos ? text_.size() : end;
      } else if (blank(c)) {
        ++pos_;
      } else {
        return;
      }
    }
  }

  /// The token that starts at pos_ (after skip_space), up to whitespace, '#' or the end.
  std::string_view token() const {
    std::size_t end = pos_;
    while (end < text_.size() && !blank(text_[end]) && text_[end] != '#') ++end;
    return text_.substr(pos_, end - pos_);
  }

  [[noreturn]] void fail() const {
    throw MeshError(std::string(source_),
                    describe_stream_failure(text_, pos_, off_.first_line, off_.first_byte, false));
  }

  /// A count after the keyword (off_count's rule and message; beyond 32 bits the stream fails).
  std::uint32_t next_count(const char* what) {
    skip_space();
    const std::string_view t = token();
    const std::uint64_t value = off_count(t, what, source_);
    if (value > std::numeric_limits<std::uint32_t>::max()) fail();
    pos_ += t.size();
    return static_cast<std::uint32_t>(value);
  }

  /// An unsigned 32-bit number as istream >> unsigned reads it: digits after an optional '+',
  /// or after '-' the value negated modulo 2^32.
  std::uint32_t next_index() {
    skip_space();
    const char* first = text_.data() + pos_;
    const char* const last = text_.data() + text_.size();
    const bool negative = first != last && *first == '-';
    if (first != last && (*first == '+' || negative)) ++first;
    std::uint32_t value = 0;
    const auto [end, ec] = std::from_chars(first, last, value);
    if (ec != std::errc() || !ends_number(end)) fail();
    pos_ = std::size_t(end - text_.data());
    return negative ? std::uint32_t(0u - value) : value;
  }

  /// A number ends at whitespace, '#' or the end of the text.
  bool ends_number(const char* end) const {
    return end == text_.data() + text_.size() || blank(*end) || *end == '#';
  }

  /// A float as istream >> float reads a well-formed one (see the class comment); "inf",
  /// "nan", hexadecimal and a value beyond the float range fail, as they do there.
  float next_float() {
    skip_space();
    const char* first = text_.data() + pos_;
    const char* const last = text_.data() + text_.size();
    if (first != last && *first == '+') {
      ++first;
      if (first != last && *first == '-') fail();
    }
    // Digits, a point or a minus first: from_chars would also take "inf" and "nan".
    if (first == last ||
        !(std::isdigit(static_cast<unsigned char>(*first)) || *first == '.' || *first == '-')) {
      fail();
    }
    float value = 0;
    const auto [end, ec] = std::from_chars(first, last, value, std::chars_format::general);
    if (!ends_number(end)) fail();
    if (ec == std::errc::result_out_of_range) {
      // Underflow is the number strtof rounds it to (as the stream, which uses strtof);
      // overflow fails.
      value = std::strtof(std::string(first, end).c_str(), nullptr);
      if (!std::isfinite(value)) fail();
    } else if (ec != std::errc() || !std::isfinite(value)) {
      fail();
    }
    pos_ = std::size_t(end - text_.data());
    return value;
  }

  std::string_view text_;
  std::size_t pos_;
  const OffText& off_;
  std::string_view source_;
  ArrayImporter& importer_;
};

/// Removes degenerate triangles (a repeated corner or zero area) in place; returns how many.
std::size_t remove_degenerate_triangles(const std::vector<float>& positions,
                                        std::vector<std::uint32_t>& triangles) {
  std::size_t kept = 0;
  const std::size_t count = triangles.size() / 3;
  for (std::size_t f = 0; f < count; ++f) {
    const std::uint32_t a = triangles[3 * f], b = triangles[3 * f + 1], c = triangles[3 * f + 2];
    if (a == b || b == c || a == c) continue;
    double e1[3], e2[3];
    for (int k = 0; k < 3; ++k) {
      e1[k] = double(positions[3 * b + k]) - positions[3 * a + k];
      e2[k] = double(positions[3 * c + k]) - positions[3 * a + k];
    }
    const double nx = e1[1] * e2[2] - e1[2] * e2[1];
    const double ny = e1[2] * e2[0] - e1[0] * e2[2];
    const double nz = e1[0] * e2[1] - e1[1] * e2[0];
    if (nx == 0.0 && ny == 0.0 && nz == 0.0) continue;
    triangles[3 * kept] = a;
    triangles[3 * kept + 1] = b;
    triangles[3 * kept + 2] = c;
    ++kept;
  }
  triangles.resize(3 * kept);
  return count - kept;
}

std::size_t count_unreferenced(std::size_t vertex_count,
                               const std::vector<std::uint32_t>& triangles) {
  std::vector<bool> used(vertex_count, false);
  for (const std::uint32_t v : triangles) used[v] = true;
  return std::size_t(std::count(used.begin(), used.end(), false));
}

/// Throws MeshError for no bytes (malformed) or more than limits.max_bytes (over_limit).
void check_byte_count(std::string_view bytes, std::string_view source, const MeshLimits& limits) {
  if (bytes.size() > limits.max_bytes) {
    throw MeshError(std::string(source),
                    "size " + std::to_string(bytes.size()) + " bytes is over the limit of " +
                        std::to_string(limits.max_bytes) + " bytes",
                    MeshError::Kind::over_limit);
  }
  if (bytes.empty()) throw MeshError(std::string(source), "empty file (0 bytes)");
}

/// The extension by which OpenMesh's IOManager picks its reader or writer module.
std::string openmesh_extension(MeshFormat format) {
  std::string extension(mesh_format_name(format));
  extension.insert(extension.begin(), '.');
  return extension;
}

/// The bytes one OpenMesh reader parses: `head` (the file, or a rewritten header) followed by
/// `body`; where the file's part starts in the original file, for error messages.
struct ReaderInput {
  std::string_view head;
  std::string_view body;
  bool rewritten_head = false;
  std::size_t body_first_line = 1;
  std::size_t body_offset = 0;
  bool binary = false;
};

/// Runs one OpenMesh reader into `importer`. `throw_on_failure`: the stream throws at the first
/// failed extraction, which stops readers that loop on a header's counts without checking the
/// stream (OFF, PLY, binary STL).
void run_openmesh_reader(const ReaderInput& input, MeshFormat format, bool throw_on_failure,
                         std::string_view source, ArrayImporter& importer) {
  ByteStreamBuffer buffer(input.head, input.body);
  std::istream in(&buffer);
  omio::Options options;
  if (input.binary) options += omio::Options::Binary;
  bool ok = false;
  {
    const auto lock = lock_openmesh();
    try {
      if (throw_on_failure) in.exceptions(std::ios_base::failbit | std::ios_base::badbit);
      ok = omio::IOManager().read(in, openmesh_extension(format), importer, options);
    } catch (const MeshError&) {
      throw;
    } catch (const std::ios_base::failure&) {
      // A failure inside a rewritten header is reported at the start of the body.
      const std::size_t offset = buffer.offset();
      const std::string_view data = input.rewritten_head ? input.body : input.head;
      const std::size_t data_offset = !input.rewritten_head         ? offset
                                      : offset >= input.head.size() ? offset - input.head.size()
                                                                    : 0;
      throw MeshError(std::string(source),
                      describe_stream_failure(data, data_offset, input.body_first_line,
                                              input.body_offset, input.binary));
    } catch (const std::exception& e) {
      throw MeshError(std::string(source), std::string("OpenMesh failed: ") + e.what());
    }
  }
  if (!ok) {
    throw MeshError(std::string(source), "not a valid " + std::string(mesh_format_name(format)) +
                                             " file (OpenMesh could not read it)");
  }
}

void validate_for_writing(const Mesh& mesh, const std::string& target) {
  if (mesh.positions.size() % 3 != 0 || mesh.triangles.size() % 3 != 0) {
    throw MeshError(target, "invalid mesh: array sizes are not multiples of 3");
  }
  const std::size_t vertex_count = mesh.vertex_count();
  if (vertex_count > std::size_t(INT_MAX) || mesh.face_count() > std::size_t(INT_MAX)) {
    throw MeshError(target, "mesh too large to write");
  }
  for (std::size_t i = 0; i < mesh.positions.size(); ++i) {
    if (!std::isfinite(mesh.positions[i])) {
      throw MeshError(target,
                      "vertex " + std::to_string(i / 3) + " has a NaN or infinite coordinate");
    }
  }
  for (std::size_t f = 0; f < mesh.triangles.size(); ++f) {
    if (mesh.triangles[f] >= vertex_count) {
      throw MeshError(target, "face " + std::to_string(f / 3) + " refers to a missing vertex " +
                                  std::to_string(mesh.triangles[f]));
    }
  }
}

void append_float(std::string& out, float value) {
  char buffer[32];
  const auto result = std::to_chars(buffer, buffer + sizeof buffer, value);
  out.append(buffer, result.ptr);
}

void append_index(std::string& out, std::uint64_t value) {
  char buffer[24];
  const auto result = std::to_chars(buffer, buffer + sizeof buffer, value);
  out.append(buffer, result.ptr);
}

/// OBJ and OFF as text. Coordinates are printed as the shortest decimal that reads back as the
/// same float32 (std::to_chars), so "1.301895" stays "1.301895" and every value round-trips.
/// OBJ with normals (3 a vertex): a `vn` after each `v` (0 0 0 for a normal that is not
/// finite) and faces `f a//a b//b c//c`.
std::string serialise_text(const Mesh& mesh, MeshFormat format) {
  const bool obj = format == MeshFormat::obj;
  const bool normals = obj && mesh.normals.size() == mesh.positions.size();
  std::string out;
  out.reserve(mesh.positions.size() * (normals ? 20 : 10) + mesh.triangles.size() * 8 + 64);
  if (obj) {
    out += "# deformd\n";
  } else {
    out += "OFF\n";
    append_index(out, mesh.vertex_count());
    out += ' ';
    append_index(out, mesh.face_count());
    out += " 0\n";
  }
  for (std::size_t i = 0; i < mesh.vertex_count(); ++i) {
    if (obj) out += "v ";
    for (int k = 0; k < 3; ++k) {
      if (k) out += ' ';
      append_float(out, mesh.positions[3 * i + k]);
    }
    out += '\n';
    if (normals) {
      // A normal that overflowed (coordinates near float's range) is written as none: 0 0 0.
      const float* n = &mesh.normals[3 * i];
      const bool finite = std::isfinite(n[0]) && std::isfinite(n[1]) && std::isfinite(n[2]);
      out += "vn";
      for (int k = 0; k < 3; ++k) {
        out += ' ';
        append_float(out, finite ? n[k] : 0.0f);
      }
      out += '\n';
    }
  }
  for (std::size_t f = 0; f < mesh.face_count(); ++f) {
    out += obj ? "f" : "3";
    for (int k = 0; k < 3; ++k) {
      out += ' ';
      const std::uint64_t index = std::uint64_t{mesh.triangles[3 * f + k]} + (obj ? 1 : 0);
      append_index(out, index);
      if (normals) {
        out += "//";
        append_index(out, index);
      }
    }
    out += '\n';
  }
  return out;
}

std::string serialise(const Mesh& mesh, MeshFormat format, const std::string& target) {
  if (format == MeshFormat::stl) {
    throw MeshError(target, "writing STL is not supported (write obj, off or ply)");
  }
  validate_for_writing(mesh, target);
  if (format != MeshFormat::ply) return serialise_text(mesh, format);
  ArrayExporter exporter(mesh);
  omio::Options options;
  options += omio::Options::Binary;  // little-endian
  std::ostringstream out(std::ios_base::out | std::ios_base::binary);
  bool ok = false;
  {
    const auto lock = lock_openmesh();
    try {
      ok = omio::IOManager().write(out, openmesh_extension(format), exporter, options);
    } catch (const std::exception& e) {
      throw MeshError(target, std::string("OpenMesh failed: ") + e.what());
    }
  }
  if (!ok || !out) throw MeshError(target, "OpenMesh could not write the mesh");
  return std::move(out).str();
}

std::string errno_text(int error) {
  return std::strerror(error);
}

/// Writes `bytes` to a new file beside `path`, flushes it to disk and renames it over `path`.
void write_file_atomically(const std::string& path, std::string_view bytes) {
  static std::atomic<unsigned> counter{0};
  const std::string temporary =
      path + ".tmp-" + std::to_string(::getpid()) + "-" + std::to_string(counter.fetch_add(1));
  const int fd = ::open(temporary.c_str(), O_WRONLY | O_CREAT | O_EXCL | O_CLOEXEC, 0666);
  if (fd < 0) {
    throw MeshError(path, "cannot create a temporary file beside it: " + errno_text(errno));
  }
  const auto fail = [&](const char* step, int error) {
    ::unlink(temporary.c_str());
    throw MeshError(path, std::string(step) + ": " + errno_text(error));
  };
  std::size_t written = 0;
  while (written < bytes.size()) {
    const ssize_t n = ::write(fd, bytes.data() + written, bytes.size() - written);
    if (n < 0 && errno == EINTR) continue;
    if (n < 0) {
      const int error = errno;
      ::close(fd);
      fail("cannot write", error);
    }
    written += std::size_t(n);
  }
  if (::fsync(fd) != 0) {
    const int error = errno;
    ::close(fd);
    fail("cannot flush to disk", error);
  }
  if (::close(fd) != 0) fail("cannot close", errno);
  if (::rename(temporary.c_str(), path.c_str()) != 0) fail("cannot rename into place", errno);
}

}  // namespace

std::optional<MeshFormat> parse_mesh_format(std::string_view name) {
  for (const MeshFormat format :
       {MeshFormat::obj, MeshFormat::off, MeshFormat::ply, MeshFormat::stl}) {
    if (iequals(name, mesh_format_name(format))) return format;
  }
  return std::nullopt;
}

std::optional<MeshFormat> mesh_format_from_path(std::string_view path) {
  const std::size_t slash = path.find_last_of('/');
  const std::string_view name = slash == std::string_view::npos ? path : path.substr(slash + 1);
  const std::size_t dot = name.find_last_of('.');
  if (dot == std::string_view::npos) return std::nullopt;
  return parse_mesh_format(name.substr(dot + 1));
}

std::string_view mesh_format_name(MeshFormat format) {
  switch (format) {
    case MeshFormat::obj:
      return "obj";
    case MeshFormat::off:
      return "off";
    case MeshFormat::ply:
      return "ply";
    case MeshFormat::stl:
      return "stl";
  }
  return "unknown";
}

void validate_mesh_bytes(std::string_view bytes, MeshFormat format, std::string_view source,
                         const MeshLimits& limits) {
  check_byte_count(bytes, source, limits);
  switch (format) {
    case MeshFormat::obj:
      scan_obj(bytes, source, limits);
      break;
    case MeshFormat::off:
      prepare_off(bytes, source);
      break;
    case MeshFormat::ply:
      prepare_ply(bytes, source, limits);
      break;
    case MeshFormat::stl:
      if (stl_is_binary(bytes, source)) {
        check_binary_stl(bytes, source, limits);
      } else {
        check_ascii_stl(bytes, source, limits);
      }
      break;
  }
}

namespace {

/// read_mesh(bytes, ...); `openmesh_off`: ascii OFF through OpenMesh's reader even when plain.
Mesh read_mesh_bytes(std::string_view bytes, MeshFormat format, std::string_view source,
                     const MeshLimits& limits, MeshReadReport* report, bool openmesh_off) {
  const std::string source_name(source);
  check_byte_count(bytes, source, limits);

  ArrayImporter importer(source, limits, bytes.size());
  // Faces the reader drops without telling the importer (fewer than three distinct corners).
  std::size_t faces_in_file = 0;
  switch (format) {
    case MeshFormat::obj: {
      const ObjScan scan = scan_obj(bytes, source, limits);
      run_openmesh_reader(
          {.head = scan.has_patch ? std::string_view(scan.patched) : bytes, .body = {}}, format,
          false, source, importer);
      if (importer.vertex_count() != scan.vertex_lines) {
        throw MeshError(source_name, "OpenMesh read " + std::to_string(importer.vertex_count()) +
                                         " of the " + std::to_string(scan.vertex_lines) +
                                         " vertex lines");
      }
      faces_in_file = scan.face_lines;
      break;
    }
    case MeshFormat::off: {
      if (!openmesh_off) {
        const OffText header = find_off_header(bytes, source);
        if (header.keyword == "OFF") {
          PlainOffReader(header, source, importer).read();
          faces_in_file = importer.polygon_count;
          break;
        }
      }
      const OffText off = prepare_off(bytes, source);
      run_openmesh_reader({.head = off.text,
                           .body = {},
                           .body_first_line = off.first_line,
                           .body_offset = off.first_byte},
                          format, true, source, importer);
      faces_in_file = importer.polygon_count;
      break;
    }
    case MeshFormat::ply: {
      const PlyText ply = prepare_ply(bytes, source, limits);
      run_openmesh_reader({.head = ply.header,
                           .body = ply.body,
                           .rewritten_head = true,
                           .body_first_line = ply.body_first_line,
                           .body_offset = ply.body_offset,
                           .binary = ply.binary},
                          format, true, source, importer);
      faces_in_file = importer.polygon_count;
      break;
    }
    case MeshFormat::stl: {
      const bool binary = stl_is_binary(bytes, source);
      faces_in_file =
          binary ? check_binary_stl(bytes, source, limits) : check_ascii_stl(bytes, source, limits);
      run_openmesh_reader({.head = bytes, .body = {}, .binary = binary}, format, binary, source,
                          importer);
      break;
    }
  }

  if (importer.vertex_count() == 0) throw MeshError(source_name, "no vertices");
  for (std::size_t i = 0; i < importer.positions.size(); ++i) {
    if (std::abs(importer.positions[i]) > limits.max_coordinate) {
      char value[32];
      std::snprintf(value, sizeof value, "%.9g", double(importer.positions[i]));
      char bound[32];
      std::snprintf(bound, sizeof bound, "%g", limits.max_coordinate);
      throw MeshError(source_name, "vertex " + std::to_string(i / 3) + " has the coordinate " +
                                       value + ", beyond +-" + bound +
                                       " (scale the mesh down: the weights are computed in "
                                       "float)");
    }
  }
  Mesh mesh;
  mesh.positions = std::move(importer.positions);
  mesh.triangles = std::move(importer.triangles);
  const std::size_t dropped_by_reader =
      faces_in_file - std::min(faces_in_file, importer.polygon_count) + importer.short_faces;
  const std::size_t degenerate =
      dropped_by_reader + remove_degenerate_triangles(mesh.positions, mesh.triangles);
  if (mesh.triangles.empty()) {
    throw MeshError(source_name, degenerate == 0 ? std::string("no faces")
                                                 : "no faces (all " + std::to_string(degenerate) +
                                                       " are degenerate)");
  }
  compute_vertex_normals(mesh);
  if (report) {
    report->polygons_triangulated = importer.polygons_triangulated;
    report->degenerate_faces_removed = degenerate;
    report->unreferenced_vertices = count_unreferenced(mesh.vertex_count(), mesh.triangles);
  }
  return mesh;
}

}  // namespace

Mesh read_mesh(std::string_view bytes, MeshFormat format, std::string_view source,
               const MeshLimits& limits, MeshReadReport* report) {
  return read_mesh_bytes(bytes, format, source, limits, report, false);
}

Mesh read_off_with_openmesh(std::string_view bytes, std::string_view source,
                            const MeshLimits& limits, MeshReadReport* report) {
  return read_mesh_bytes(bytes, MeshFormat::off, source, limits, report, true);
}

Mesh read_mesh(const std::string& path, const MeshLimits& limits, MeshReadReport* report) {
  const std::optional<MeshFormat> format = mesh_format_from_path(path);
  if (!format) {
    throw MeshError(path, "unknown mesh format: the extension must be .obj, .off, .ply or .stl");
  }
  std::error_code error;
  const auto status = std::filesystem::status(path, error);
  if (!std::filesystem::exists(status)) throw MeshError(path, "file not found");
  if (!std::filesystem::is_regular_file(status)) throw MeshError(path, "not a regular file");
  const std::uintmax_t size = std::filesystem::file_size(path, error);
  if (error) throw MeshError(path, "cannot read the file size: " + error.message());
  if (size > limits.max_bytes) {
    throw MeshError(path,
                    "file size " + std::to_string(size) + " bytes is over the limit of " +
                        std::to_string(limits.max_bytes) + " bytes",
                    MeshError::Kind::over_limit);
  }
  std::ifstream in(path, std::ios_base::binary);
  if (!in) throw MeshError(path, "cannot open: " + errno_text(errno));
  std::string bytes(size, '\0');
  in.read(bytes.data(), std::streamsize(size));
  if (std::size_t(in.gcount()) != size) throw MeshError(path, "cannot read the whole file");
  return read_mesh(bytes, *format, path, limits, report);
}

void write_mesh(const Mesh& mesh, const std::string& path) {
  const std::optional<MeshFormat> format = mesh_format_from_path(path);
  if (!format) {
    throw MeshError(path, "unknown mesh format: the extension must be .obj, .off or .ply");
  }
  write_file_atomically(path, serialise(mesh, *format, path));
}

std::string write_mesh(const Mesh& mesh, MeshFormat format) {
  return serialise(mesh, format, std::string(mesh_format_name(format)) + " output");
}

}  // namespace deformd
