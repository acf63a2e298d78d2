#pragma once
// What info and apply share: the model options on the command line, and loading a model.

#include <string>
#include <string_view>
#include <vector>

#include "app/arguments.hpp"
#include "core/mesh_io.hpp"
#include "core/model.hpp"

namespace deformd::app {

/// "--inner", "--outer", ...: the valued options of model_option_table() for an ArgumentSpec.
std::vector<std::string_view> model_option_flags();

/// ModelOptions from the model options in `args` (defaults for those not given). Throws
/// UsageError for a bad value.
ModelOptions model_options_from(const Arguments& args);

struct LoadedModel {
  DeformationModel model;
  MeshReadReport read_report;
  double load_ms = 0;  ///< reading the file
};

/// Reads the mesh at `path` and precomputes its model. Throws MeshError (the file) or
/// std::invalid_argument (the mesh cannot be used).
LoadedModel load_model(const std::string& path, const ModelOptions& options);

}  // namespace deformd::app
