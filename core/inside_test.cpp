#include "inside_test.hpp"
