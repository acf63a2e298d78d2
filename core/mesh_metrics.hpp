#pragma once
// Measures of how much a deformation distorts a mesh (used by tests, docs and benchmarks).

#include <cstddef>
#include <cstdint>
#include <vector>

namespace deformd {

/// Largest edge stretch over all edges: max(l'/l, l/l') with l the rest length and l' the
/// deformed length (1 = no edge changed length; infinity if an edge collapsed to a point).
/// Edges of rest length 0 are left out. rest and deformed: 3*V floats each, the same V;
/// triangles: 3 indices a face, each < V. Throws std::invalid_argument otherwise.
double max_edge_stretch(const std::vector<float>& rest, const std::vector<float>& deformed,
                        const std::vector<std::uint32_t>& triangles);

/// Largest change (radians, in [0, pi]) of the signed dihedral angle across any interior edge
/// (an edge with exactly two faces); faces of zero area are left out. Same arrays and throws as
/// max_edge_stretch.
double max_dihedral_change(const std::vector<float>& rest, const std::vector<float>& deformed,
                           const std::vector<std::uint32_t>& triangles);

}  // namespace deformd
