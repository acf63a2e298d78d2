#include "voronoi.hpp"
