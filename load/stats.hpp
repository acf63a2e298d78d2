#pragma once
// Statistics of `deformd load`: latency percentiles.

#include <cstddef>
#include <span>
#include <vector>

namespace deformd::load {

/// The nearest-rank `p`-th percentile of `sorted` (ascending): the smallest sample with at
/// least p% of the samples at or below it. p is clamped to [0, 100]; p = 0 gives the smallest
/// sample, p = 100 the largest. 0 for no samples.
double percentile(std::span<const double> sorted, double p);

/// Percentiles of a set of latencies (any unit; 0 each when there are no samples).
struct LatencySummary {
  std::size_t count = 0;
  double p50 = 0;
  double p90 = 0;
  double p99 = 0;
  double max = 0;
};

/// Sorts `samples` and takes their p50, p90, p99 and maximum.
LatencySummary summarize_latencies(std::vector<double> samples);

/// One latency and when its command was sent (seconds after the start of sending).
struct TimedLatency {
  double sent_s = 0;
  double latency = 0;
};

/// The p99 latency of the samples sent in each of `parts` equal parts of [0, duration_s)
/// (samples before 0 count in the first, at or after duration_s in the last; 0 for a part
/// without samples). Empty when parts is 0 or duration_s is not above 0.
std::vector<double> p99_by_part(std::span<const TimedLatency> samples, double duration_s,
                                std::size_t parts);

}  // namespace deformd::load
