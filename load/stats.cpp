#include "load/stats.hpp"

#include <algorithm>
#include <cmath>

namespace deformd::load {

double percentile(std::span<const double> sorted, double p) {
  if (sorted.empty()) return 0;
  const double clamped = std::isnan(p) ? 0.0 : std::clamp(p, 0.0, 100.0);
  // Rank ceil(p/100 * n) counted from 1; rank 0 (p = 0) is the first sample. p * n first: exact
  // for whole p, so that e.g. the 90th of 10 samples is the 9th, not the 10th.
  const double rank = std::ceil(clamped * static_cast<double>(sorted.size()) / 100.0);
  const std::size_t index = rank < 1 ? 0 : static_cast<std::size_t>(rank) - 1;
  return sorted[std::min(index, sorted.size() - 1)];
}

LatencySummary summarize_latencies(std::vector<double> samples) {
  std::sort(samples.begin(), samples.end());
  LatencySummary summary;
  summary.count = samples.size();
  summary.p50 = percentile(samples, 50);
  summary.p90 = percentile(samples, 90);
  summary.p99 = percentile(samples, 99);
  summary.max = samples.empty() ? 0 : samples.back();
  return summary;
}

std::vector<double> p99_by_part(std::span<const TimedLatency> samples, double duration_s,
                                std::size_t parts) {
  if (parts == 0 || !(duration_s > 0)) return {};
  std::vector<std::vector<double>> by_part(parts);
  const double last = static_cast<double>(parts - 1);
  for (const TimedLatency& s : samples) {
    const double part =
        std::clamp(std::floor(s.sent_s / duration_s * static_cast<double>(parts)), 0.0, last);
    by_part[static_cast<std::size_t>(std::isnan(part) ? 0.0 : part)].push_back(s.latency);
  }
  std::vector<double> p99;
  for (auto& part : by_part) p99.push_back(summarize_latencies(std::move(part)).p99);
  return p99;
}

}  // namespace deformd::load
