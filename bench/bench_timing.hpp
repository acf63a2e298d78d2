#pragma once
// The clock the benchmarks time with, milliseconds since a start, and the median of runs.

#include <algorithm>
#include <chrono>
#include <functional>
#include <vector>

namespace deformd::bench {

using Clock = std::chrono::steady_clock;

/// Wall milliseconds from `start` to now.
inline double ms_since(Clock::time_point start) {
  return std::chrono::duration<double, std::milli>(Clock::now() - start).count();
}

/// The median wall milliseconds of `runs` (>= 1) runs of `body`.
inline double median_ms(int runs, const std::function<void()>& body) {
  std::vector<double> ms;
  for (int i = 0; i < runs; ++i) {
    const Clock::time_point start = Clock::now();
    body();
    ms.push_back(ms_since(start));
  }
  std::nth_element(ms.begin(), ms.begin() + ms.size() / 2, ms.end());
  return ms[ms.size() / 2];
}

}  // namespace deformd::bench
