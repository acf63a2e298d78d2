#include "load/consistency.hpp"

#include <cstdio>
#include <cstring>

namespace deformd::load {
namespace {

std::string vertex_text(std::span<const float> positions, std::size_t vertex) {
  char buffer[160];
  std::snprintf(buffer, sizeof buffer, "(%.9g, %.9g, %.9g)", positions[3 * vertex],
                positions[3 * vertex + 1], positions[3 * vertex + 2]);
  return buffer;
}

}  // namespace

std::optional<std::string> describe_difference(std::span<const float> client,
                                               std::uint64_t client_revision,
                                               std::span<const float> server,
                                               std::uint64_t server_revision) {
  if (client_revision != server_revision) {
    return "revision " + std::to_string(client_revision) + ", the server's " +
           std::to_string(server_revision);
  }
  if (client.size() != server.size()) {
    return std::to_string(client.size() / 3) + " vertices, the server's " +
           std::to_string(server.size() / 3);
  }
  if (client.empty() || std::memcmp(client.data(), server.data(), client.size_bytes()) == 0) {
    return std::nullopt;
  }
  for (std::size_t vertex = 0; 3 * vertex + 3 <= client.size(); ++vertex) {
    if (std::memcmp(client.data() + 3 * vertex, server.data() + 3 * vertex, 3 * sizeof(float)) !=
        0) {
      return "vertex " + std::to_string(vertex) + ": " + vertex_text(client, vertex) +
             ", the server's " + vertex_text(server, vertex);
    }
  }
  return "positions differ";  // a partial last vertex (size not a multiple of 3)
}

}  // namespace deformd::load
