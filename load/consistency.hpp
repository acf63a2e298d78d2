#pragma once
// The end-of-run check of `deformd load`: a client's copy of a mesh against the server's.

#include <cstdint>
#include <optional>
#include <span>
#include <string>

namespace deformd::load {

/// Compares a client's positions and revision with the server's, bit for bit (the float arrays'
/// bytes: -0 and +0 differ, as do NaNs of other bits). nullopt when they are equal; else what
/// differs first: the revision ("revision 12, the server's 13"), the vertex count, or the first
/// differing vertex with both positions ("vertex 17: (x, y, z), the server's (x, y, z)").
std::optional<std::string> describe_difference(std::span<const float> client,
                                               std::uint64_t client_revision,
                                               std::span<const float> server,
                                               std::uint64_t server_revision);

}  // namespace deformd::load
