// Latency percentiles of `deformd load` (nearest rank).

#include <gtest/gtest.h>

#include <cmath>
#include <vector>

#include "load/stats.hpp"

namespace deformd::load {
namespace {

TEST(Percentile, NearestRank) {
  const std::vector<double> ten{1, 2, 3, 4, 5, 6, 7, 8, 9, 10};
  EXPECT_EQ(percentile(ten, 0), 1);
  EXPECT_EQ(percentile(ten, 10), 1);
  EXPECT_EQ(percentile(ten, 10.01), 2);
  EXPECT_EQ(percentile(ten, 50), 5);
  EXPECT_EQ(percentile(ten, 90), 9);
  EXPECT_EQ(percentile(ten, 99), 10);
  EXPECT_EQ(percentile(ten, 100), 10);
  std::vector<double> hundred;
  for (int i = 1; i <= 100; ++i) hundred.push_back(i);
  EXPECT_EQ(percentile(hundred, 50), 50);
  EXPECT_EQ(percentile(hundred, 90), 90);
  EXPECT_EQ(percentile(hundred, 99), 99);
  EXPECT_EQ(percentile(hundred, 99.5), 100);
}

TEST(Percentile, EdgeCases) {
  EXPECT_EQ(percentile({}, 50), 0);
  const std::vector<double> one{7.5};
  for (const double p : {0.0, 1.0, 50.0, 99.0, 100.0}) EXPECT_EQ(percentile(one, p), 7.5);
  const std::vector<double> two{1, 2};
  EXPECT_EQ(percentile(two, 50), 1);
  EXPECT_EQ(percentile(two, 51), 2);
  // Out of range and NaN are clamped, never read past the samples.
  EXPECT_EQ(percentile(two, -5), 1);
  EXPECT_EQ(percentile(two, 1000), 2);
  EXPECT_EQ(percentile(two, std::nan("")), 1);
}

TEST(Percentile, SummarySortsItsSamples) {
  const LatencySummary s = summarize_latencies({5, 3, 9, 1, 7, 2, 8, 4, 10, 6});
  EXPECT_EQ(s.count, 10u);
  EXPECT_EQ(s.p50, 5);
  EXPECT_EQ(s.p90, 9);
  EXPECT_EQ(s.p99, 10);
  EXPECT_EQ(s.max, 10);
  const LatencySummary empty = summarize_latencies({});
  EXPECT_EQ(empty.count, 0u);
  EXPECT_EQ(empty.p50, 0);
  EXPECT_EQ(empty.max, 0);
}

TEST(Percentile, P99ByPartTakesEachPartsOwnSamples) {
  // 100 samples a second for 4 s; latency = 10 x the second, plus one slow one in second 2.
  std::vector<TimedLatency> samples;
  for (int i = 0; i < 400; ++i) samples.push_back({i / 100.0, 10.0 * (i / 100)});
  samples.push_back({2.5, 999});
  samples.push_back({-0.1, 1});  // before the start: the first part
  samples.push_back({4.0, 40});  // at the end: the last part
  const std::vector<double> p99 = p99_by_part(samples, 4.0, 4);
  EXPECT_EQ(p99, (std::vector<double>{0, 10, 20, 30}));  // one slow sample of 101: not the p99
  // Two slow samples of 102 are over 1%: the lower one is the p99.
  samples.push_back({2.6, 998});
  EXPECT_EQ(p99_by_part(samples, 4.0, 4)[2], 998);
  EXPECT_EQ(p99_by_part(samples, 4.0, 8).size(), 8u);
  EXPECT_EQ(p99_by_part({}, 4.0, 2), (std::vector<double>{0, 0}));
  EXPECT_TRUE(p99_by_part(samples, 0, 4).empty());
  EXPECT_TRUE(p99_by_part(samples, 4.0, 0).empty());
}

}  // namespace
}  // namespace deformd::load
