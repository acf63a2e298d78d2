#include "control_points.hpp"
