#pragma once
// Measures of how much a deformation distorts a mesh (used by tests, docs and benchmarks).

#include <cstddef>
#include <cstdint>
#include <vector>

namespace deformd {

/// Largest edge stretch over all edges: max(l'/l, l/l') with l the rest length and l' the
/// deformed length (1 = no edge changed length). positions: 3*V floats each.
double max_edge_stretch(const std::vector<float>& rest, const std::vector<float>& deformed,
                        const std::vector<std::uint32_t>& triangles);

/// Largest change (radians) of the dihedral angle across any interior edge.
double max_dihedral_change(const std::vector<float>& rest, const std::vector<float>& deformed,
                           const std::vector<std::uint32_t>& triangles);

}  // namespace deformd
