#include "mesh_metrics.hpp"
