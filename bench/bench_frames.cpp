// What a scrub step costs on the wire: a mesh twisted about its long axis (as bench_twist) from
// angle 0.3 (the gesture's first step, the COMPACT frames' base) to 0.6, then the step's exact
// frame (DELTA or POSITIONS, as the server picks) against its COMPACT frame (PROTOCOL.md 2):
// bytes, encode and decode times (on every thread and on one), and the largest error of the
// COMPACT positions relative to the bounding box's diagonal. Generated pillar, and mesh files.
//   bench_frames [MESH ...]

#include <tbb/global_control.h>

#include <algorithm>
#include <chrono>
#include <cmath>
#include <cstdio>
#include <cstring>
#include <functional>
#include <string>
#include <vector>

#include "core/generate.hpp"
#include "core/mesh_io.hpp"
#include "core/mesh_metrics.hpp"
#include "core/twist.hpp"
#include "protocol/frames.hpp"

#include "bench_axes.hpp"
#include "bench_timing.hpp"

namespace {

using namespace deformd;

using bench::long_axis;
using bench::median_ms;

void measure(const std::string& name, const Mesh& mesh) {
  const TwistAxis axis = long_axis(mesh);
  const TwistRegion region = twist_region(mesh.positions.data(), mesh.vertex_count(),
                                          mesh.triangles, axis, TwistOptions{}.region);
  TwistOptions options;
  std::vector<float> base = mesh.positions, now = mesh.positions;
  options.end_angle = 0.3;
  apply_twist(region, axis, options, mesh.positions.data(), base.data());
  options.end_angle = 0.6;
  apply_twist(region, axis, options, mesh.positions.data(), now.data());
  const auto vertices = static_cast<std::uint32_t>(mesh.vertex_count());
  std::vector<std::uint32_t> moved;
  for (std::uint32_t i = 0; i < vertices; ++i) {
    if (std::memcmp(&base[3 * i], &now[3 * i], 12) != 0) moved.push_back(i);
  }
  if (moved.empty()) {
    std::printf("%s: the twist moves nothing\n", name.c_str());
    return;
  }
  const std::uint32_t first = moved.front(), count = moved.back() - first + 1;
  std::string exact;
  const bool delta = protocol::delta_is_smaller(moved.size(), vertices);
  const double exact_ms = median_ms(9, [&] {
    exact = delta ? protocol::encode_delta_frame("m", 2, 1, now, moved)
                  : protocol::encode_positions_frame("m", 2, now);
  });
  std::optional<protocol::CompactOffsets> offsets;
  const double quantize_ms =
      median_ms(9, [&] { offsets = protocol::quantize_offsets(base, now, first, count); });
  std::string compact;
  const double encode_ms = median_ms(
      9, [&] { compact = protocol::encode_compact_frame("m", 2, 1, vertices, *offsets); });
  // What the server runs: quantising and coding fused, per chunk, in parallel.
  const double fused_ms = median_ms(
      9, [&] { compact = *protocol::encode_compact_frame("m", 2, 1, base, now, first, count); });
  double fused_1t_ms = 0;
  {
    tbb::global_control one(tbb::global_control::max_allowed_parallelism, 1);
    fused_1t_ms = median_ms(
        9, [&] { compact = *protocol::encode_compact_frame("m", 2, 1, base, now, first, count); });
  }
  protocol::Result<protocol::DecodedFrame> decoded = protocol::decode_frame(compact);
  const double decode_ms = median_ms(9, [&] { decoded = protocol::decode_frame(compact); });
  std::vector<float> shown(now.size());
  const double apply_ms =
      median_ms(9, [&] { protocol::apply_compact(decoded.value(), base, shown); });
  double worst = 0;
  for (std::size_t i = 0; i < now.size(); ++i) {
    worst = std::max(worst, std::fabs(double(shown[i]) - now[i]));
  }
  const Box3 box = bounding_box(mesh);
  double diagonal = 0;
  for (int k = 0; k < 3; ++k) diagonal += (box.max[k] - box.min[k]) * (box.max[k] - box.min[k]);
  diagonal = std::sqrt(diagonal);
  std::printf(
      "%s: %u vertices, %zu moved (range %u)\n"
      "  exact %s: %.3f MB, %.2f ms to encode\n"
      "  compact: %.3f MB (%.2f B a moved vertex); quantise %.2f ms then code %.2f ms; both "
      "fused as the server does %.2f ms (1 thread %.2f); decode %.2f ms, apply %.2f ms; largest "
      "error %.2e of the box diagonal\n",
      name.c_str(), vertices, moved.size(), count, delta ? "DELTA" : "POSITIONS",
      exact.size() / 1e6, exact_ms, compact.size() / 1e6, double(compact.size()) / moved.size(),
      quantize_ms, encode_ms, fused_ms, fused_1t_ms, decode_ms, apply_ms, worst / diagonal);
}

}  // namespace

int main(int argc, char** argv) {
  for (int k = 1; k < argc; ++k) {
    if (argv[k][0] == '-') {
      std::fprintf(stderr, "usage: bench_frames [MESH ...]\n");
      return 2;
    }
  }
  PillarOptions big;  // 452k vertices
  big.across = 128;
  big.along = 820;
  measure("pillar 452k", make_square_pillar(big));
  for (int k = 1; k < argc; ++k) {
    const std::string path = argv[k];
    const std::size_t slash = path.find_last_of('/');
    measure(path.substr(slash == std::string::npos ? 0 : slash + 1), read_mesh(path));
  }
  return 0;
}
