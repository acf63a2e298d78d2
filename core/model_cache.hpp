#pragma once
// The model cache codec: a DeformationModel (mesh, control points, weights, timings) as bytes,
// so that a server can keep the result of a precompute and read it back instead of computing
// it again. No framing or checksum: whoever stores the bytes adds its own (the server's files
// have a length and a CRC-32C); decode_model is still safe on any bytes.

#include <string>
#include <string_view>

#include "model.hpp"

namespace deformd {

/// `model` as a versioned binary blob: little-endian, starting with a magic and a format
/// version; the mesh's positions, normals (if any) and triangles, the control points'
/// positions, radii and kinds, the weights' CSR arrays (row offsets, points, weights: the CSC
/// arrays are rebuilt on decode) and the timings (layout in model_cache.cpp). Cost: one copy
/// of the arrays. Throws std::invalid_argument when the arrays' sizes disagree (positions not
/// 3 V, normals neither empty nor 3 V, triangles not 3 F, control point arrays not 3 P / P / P,
/// weights not V x P with V + 1 row offsets and as many row points as row weights), as such a
/// model would not decode; the arrays' contents are checked by decode_model.
std::string encode_model(const DeformationModel& model);

/// The model encode_model() wrote, with the CSC arrays rebuilt by fill_columns_from_rows, so
/// that it equals the encoded one array for array when its columns came from its rows (as
/// compute_weights' do). Validates everything before it uses it: magic, version, every size
/// against the bytes left before allocating, triangle indices < V, control point kinds,
/// row offsets starting at 0, never decreasing and ending at the number of weights, the points
/// of each row ascending and < P. Floats are taken as stored. Throws std::invalid_argument
/// naming what is wrong for anything else. Safe on any bytes: a model it returns can be given
/// to MeshEditor.
DeformationModel decode_model(std::string_view bytes);

}  // namespace deformd
