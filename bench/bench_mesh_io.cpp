// Mesh file reading: how much of read_mesh is the pre-scan that keeps OpenMesh's readers from
// input they would crash, loop on or misread (validate_mesh_bytes), and how much is the whole
// read (pre-scan, the parse, degenerate faces, normals), and for OFF the same read through
// OpenMesh's reader (read_mesh reads a plain OFF in one pass of its own). Files are read into
// memory once; each figure is the median of --runs runs on those bytes.
//
// Usage: bench_mesh_io [--runs N] FILE...
//        bench_mesh_io --write IN DIR
//   FILE: .obj, .off, .ply or .stl, by the extension (PLY ascii or binary by its header, STL by
//         its size, as read_mesh decides).
//   --write: reads IN and writes it in every format the reader takes, as DIR/mesh.off,
//         mesh.obj, mesh_binary.ply (little-endian), mesh_ascii.ply, mesh_ascii.stl and
//         mesh_binary.stl (OBJ, OFF and binary PLY by write_mesh; the others here).

#include <algorithm>
#include <charconv>
#include <chrono>
#include <cmath>
#include <cstdint>
#include <cstdio>
#include <cstdlib>
#include <cstring>
#include <fstream>
#include <optional>
#include <sstream>
#include <string>
#include <vector>

#include "bench_timing.hpp"
#include "core/mesh.hpp"
#include "core/mesh_io.hpp"

namespace {

using namespace deformd;
using bench::median_ms;

[[noreturn]] void usage() {
  std::fprintf(stderr,
               "usage: bench_mesh_io [--runs N] FILE...\n"
               "       bench_mesh_io --write IN DIR\n");
  std::exit(2);
}

std::string slurp(const std::string& path) {
  std::ifstream in(path, std::ios_base::binary);
  if (!in) {
    std::fprintf(stderr, "cannot open %s\n", path.c_str());
    std::exit(1);
  }
  std::ostringstream out;
  out << in.rdbuf();
  return std::move(out).str();
}

void save(const std::string& path, const std::string& bytes) {
  std::ofstream out(path, std::ios_base::binary);
  out.write(bytes.data(), static_cast<std::streamsize>(bytes.size()));
  if (!out) {
    std::fprintf(stderr, "cannot write %s\n", path.c_str());
    std::exit(1);
  }
}

void append_float(std::string& out, float value) {
  char buffer[32];
  out.append(buffer, std::to_chars(buffer, buffer + sizeof buffer, value).ptr);
}

void append_floats(std::string& out, const float* v) {
  for (int k = 0; k < 3; ++k) {
    if (k) out += ' ';
    append_float(out, v[k]);
  }
}

std::string ascii_ply(const Mesh& mesh) {
  std::string out = "ply\nformat ascii 1.0\nelement vertex " + std::to_string(mesh.vertex_count()) +
                    "\nproperty float x\nproperty float y\nproperty float z\nelement face " +
                    std::to_string(mesh.face_count()) +
                    "\nproperty list uchar int vertex_indices\nend_header\n";
  for (std::size_t i = 0; i < mesh.vertex_count(); ++i) {
    append_floats(out, &mesh.positions[3 * i]);
    out += '\n';
  }
  for (std::size_t f = 0; f < mesh.face_count(); ++f) {
    out += '3';
    for (int k = 0; k < 3; ++k) out += ' ' + std::to_string(mesh.triangles[3 * f + k]);
    out += '\n';
  }
  return out;
}

/// The unit normal of triangle f (zero for a degenerate one), in float as STL stores it.
void face_normal(const Mesh& mesh, std::size_t f, float* n) {
  const float* a = &mesh.positions[3 * std::size_t{mesh.triangles[3 * f]}];
  const float* b = &mesh.positions[3 * std::size_t{mesh.triangles[3 * f + 1]}];
  const float* c = &mesh.positions[3 * std::size_t{mesh.triangles[3 * f + 2]}];
  const double e1[3] = {double(b[0]) - a[0], double(b[1]) - a[1], double(b[2]) - a[2]};
  const double e2[3] = {double(c[0]) - a[0], double(c[1]) - a[1], double(c[2]) - a[2]};
  const double x = e1[1] * e2[2] - e1[2] * e2[1], y = e1[2] * e2[0] - e1[0] * e2[2],
               z = e1[0] * e2[1] - e1[1] * e2[0];
  const double length = std::sqrt(x * x + y * y + z * z);
  const double scale = length > 0 ? 1 / length : 0;
  n[0] = float(x * scale);
  n[1] = float(y * scale);
  n[2] = float(z * scale);
}

std::string ascii_stl(const Mesh& mesh) {
  std::string out = "solid deformd\n";
  for (std::size_t f = 0; f < mesh.face_count(); ++f) {
    float n[3];
    face_normal(mesh, f, n);
    out += "facet normal ";
    append_floats(out, n);
    out += "\n outer loop\n";
    for (int k = 0; k < 3; ++k) {
      out += "  vertex ";
      append_floats(out, &mesh.positions[3 * std::size_t{mesh.triangles[3 * f + k]}]);
      out += '\n';
    }
    out += " endloop\nendfacet\n";
  }
  return out + "endsolid deformd\n";
}

std::string binary_stl(const Mesh& mesh) {
  std::string out(80, ' ');
  out.replace(0, 19, "binary STL, deformd");
  const auto put_u32 = [&](std::uint32_t v) {
    for (int k = 0; k < 4; ++k) out += static_cast<char>((v >> (8 * k)) & 0xff);
  };
  const auto put_f32 = [&](float value) {
    std::uint32_t bits;
    std::memcpy(&bits, &value, sizeof bits);
    put_u32(bits);
  };
  put_u32(static_cast<std::uint32_t>(mesh.face_count()));
  for (std::size_t f = 0; f < mesh.face_count(); ++f) {
    float n[3];
    face_normal(mesh, f, n);
    for (const float v : n) put_f32(v);
    for (int k = 0; k < 3; ++k) {
      const float* p = &mesh.positions[3 * std::size_t{mesh.triangles[3 * f + k]}];
      for (int c = 0; c < 3; ++c) put_f32(p[c]);
    }
    out += std::string(2, '\0');  // attribute byte count
  }
  return out;
}

void write_formats(const std::string& in, const std::string& dir) {
  const Mesh mesh = read_mesh(in);
  write_mesh(mesh, dir + "/mesh.off");
  write_mesh(mesh, dir + "/mesh.obj");
  write_mesh(mesh, dir + "/mesh_binary.ply");
  save(dir + "/mesh_ascii.ply", ascii_ply(mesh));
  save(dir + "/mesh_ascii.stl", ascii_stl(mesh));
  save(dir + "/mesh_binary.stl", binary_stl(mesh));
  std::printf("%s: %zu vertices, %zu faces, in 6 files in %s\n", in.c_str(), mesh.vertex_count(),
              mesh.face_count(), dir.c_str());
}

/// "ascii" or "binary" for PLY and STL (as the reader decides), empty for OBJ and OFF.
const char* encoding(const std::string& bytes, MeshFormat format) {
  if (format == MeshFormat::ply) {
    return bytes.find("format ascii") < bytes.find("end_header") ? "ascii" : "binary";
  }
  if (format == MeshFormat::stl) {
    const bool binary = bytes.size() >= 84 && [&] {
      std::uint32_t count = 0;
      for (int k = 3; k >= 0; --k) count = (count << 8) | static_cast<unsigned char>(bytes[80 + k]);
      return 84 + 50 * std::uint64_t{count} == bytes.size();
    }();
    return binary ? "binary" : "ascii";
  }
  return "";
}

void measure(const std::string& path, int runs) {
  const std::optional<MeshFormat> format = mesh_format_from_path(path);
  if (!format) {
    std::fprintf(stderr, "%s: unknown extension\n", path.c_str());
    std::exit(1);
  }
  const std::string bytes = slurp(path);
  std::size_t vertices = 0;
  const double validate = median_ms(runs, [&] { validate_mesh_bytes(bytes, *format, path); });
  const double read =
      median_ms(runs, [&] { vertices = read_mesh(bytes, *format, path).vertex_count(); });
  const double mb = static_cast<double>(bytes.size()) / 1e6;
  std::string name(mesh_format_name(*format));
  if (*encoding(bytes, *format)) name += std::string(" ") + encoding(bytes, *format);
  // A PLY pre-scan reads the header alone: its rate over the whole file would mean nothing.
  char validate_rate[16] = "-";
  if (*format != MeshFormat::ply) {
    std::snprintf(validate_rate, sizeof validate_rate, "%.0f", mb / (validate / 1e3));
  }
  std::printf("%-13s %8zu %8.1f %10.3f %8s %9.1f %7.0f %6.1f%%\n", name.c_str(), vertices, mb,
              validate, validate_rate, read, mb / (read / 1e3), 100 * validate / read);
  if (*format == MeshFormat::off) {
    // The same file through OpenMesh's OFF reader (read_mesh reads a plain OFF without it).
    const double openmesh = median_ms(runs, [&] { read_off_with_openmesh(bytes, path); });
    std::printf("%-13s %8zu %8.1f %10s %8s %9.1f %7.0f %7s\n", "off openmesh", vertices, mb, "-",
                "-", openmesh, mb / (openmesh / 1e3), "-");
  }
  std::fflush(stdout);
}

}  // namespace

int main(int argc, char** argv) {
  int runs = 5;
  std::vector<std::string> files;
  for (int k = 1; k < argc; ++k) {
    if (std::strcmp(argv[k], "--write") == 0) {
      if (k + 2 >= argc) usage();
      write_formats(argv[k + 1], argv[k + 2]);
      return 0;
    }
    if (std::strcmp(argv[k], "--runs") == 0 && k + 1 < argc) {
      runs = std::max(1, std::atoi(argv[++k]));
    } else if (argv[k][0] == '-') {
      usage();
    } else {
      files.emplace_back(argv[k]);
    }
  }
  if (files.empty()) usage();
  std::printf(
      "Median of %d runs on bytes in memory. validate: validate_mesh_bytes (the pre-scan);\n"
      "read: read_mesh, pre-scan included; share: validate / read.\n",
      runs);
  std::printf("%-13s %8s %8s %10s %8s %9s %7s %7s\n", "format", "vertices", "MB", "valid. ms",
              "MB/s", "read ms", "MB/s", "share");
  for (const std::string& file : files) measure(file, runs);
  return 0;
}
