#include "twist.hpp"
