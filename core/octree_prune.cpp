#include "octree_prune.hpp"
