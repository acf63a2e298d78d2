#pragma once
// The clock the benchmarks time with, and milliseconds since a start.

#include <chrono>

namespace deformd::bench {

using Clock = std::chrono::steady_clock;

/// Wall milliseconds from `start` to now.
inline double ms_since(Clock::time_point start) {
  return std::chrono::duration<double, std::milli>(Clock::now() - start).count();
}

}  // namespace deformd::bench
