#include "deform.hpp"
