#include "core/progress.hpp"

#include <gtest/gtest.h>
#include <tbb/blocked_range.h>
#include <tbb/parallel_for.h>

#include <atomic>
#include <chrono>
#include <cstdint>
#include <thread>
#include <vector>

#include "core/model.hpp"

namespace deformd {
namespace {

using detail::Progress;
using detail::ProgressReporter;

/// Waits until a report is due again.
void wait_interval() {
  std::this_thread::sleep_for(std::chrono::nanoseconds(ProgressReporter::min_interval_ns) +
                              std::chrono::milliseconds(2));
}

TEST(ProgressReporter, ClampsFractionsAndKeepsThemNonDecreasingWithinAStage) {
  std::vector<double> fractions;
  std::vector<PrecomputeStage> stages;
  PrecomputeControl control;
  control.progress = [&](PrecomputeStage stage, double fraction) {
    stages.push_back(stage);
    fractions.push_back(fraction);
    return true;
  };
  ProgressReporter reporter(control);
  ASSERT_TRUE(reporter.active());
  reporter.begin_stage(PrecomputeStage::inside);
  for (const double f : {0.5, 0.25, 2.0, -1.0}) {
    wait_interval();
    reporter.report(f);
  }
  reporter.end_stage();
  reporter.begin_stage(PrecomputeStage::prune);
  EXPECT_EQ(fractions, (std::vector<double>{0, 0.5, 0.5, 1, 1, 1, 0}));
  EXPECT_EQ(stages.back(), PrecomputeStage::prune);
  EXPECT_EQ(stages.front(), PrecomputeStage::inside);
}

TEST(ProgressReporter, SkipsReportsWithinTheInterval) {
  int calls = 0;
  PrecomputeControl control;
  control.progress = [&](PrecomputeStage, double) { return ++calls > 0; };
  ProgressReporter reporter(control);
  const auto start = std::chrono::steady_clock::now();
  reporter.begin_stage(PrecomputeStage::voronoi);
  for (int k = 0; k < 1000; ++k) reporter.report(k / 1000.0);
  const auto elapsed = std::chrono::steady_clock::now() - start;
  // The start's call, and one per interval at most (1000 reports take microseconds).
  EXPECT_LE(calls, 1 + elapsed / std::chrono::nanoseconds(ProgressReporter::min_interval_ns));
  reporter.end_stage();
  EXPECT_LE(calls, 2 + elapsed / std::chrono::nanoseconds(ProgressReporter::min_interval_ns));
}

TEST(ProgressReporter, NeverCallsTwiceAtOnce) {
  std::atomic<int> running{0}, overlaps{0}, calls{0};
  PrecomputeControl control;
  control.progress = [&](PrecomputeStage, double) {
    if (running.fetch_add(1) != 0) ++overlaps;
    ++calls;
    std::this_thread::sleep_for(std::chrono::milliseconds(1));
    running.fetch_sub(1);
    return true;
  };
  ProgressReporter reporter(control);
  reporter.begin_stage(PrecomputeStage::weights);
  const Progress progress(&reporter);
  // Every thread reports until the callback has run a few times (the stage's start included),
  // however slowly the threads are scheduled; the deadline only stops a reporter that is broken.
  constexpr int wanted = 8;
  const auto deadline = std::chrono::steady_clock::now() + std::chrono::seconds(60);
  tbb::parallel_for(tbb::blocked_range<int>(0, 64, 1), [&](const tbb::blocked_range<int>&) {
    while (calls < wanted && std::chrono::steady_clock::now() < deadline) progress.report(0.5);
  });
  reporter.end_stage();
  EXPECT_EQ(overlaps, 0);
  EXPECT_GE(calls, wanted);
}

TEST(ProgressReporter, ThrowsOnceRefusedAndCallsNoMore) {
  int calls = 0;
  PrecomputeControl control;
  control.progress = [&](PrecomputeStage, double fraction) {
    ++calls;
    return fraction < 0.5;
  };
  ProgressReporter reporter(control);
  reporter.begin_stage(PrecomputeStage::prune);
  EXPECT_NO_THROW(reporter.throw_if_cancelled());
  wait_interval();
  EXPECT_THROW(reporter.report(0.75), PrecomputeCancelled);
  EXPECT_EQ(calls, 2);
  EXPECT_THROW(reporter.throw_if_cancelled(), PrecomputeCancelled);
  wait_interval();
  EXPECT_THROW(reporter.report(0.1), PrecomputeCancelled);
  EXPECT_THROW(reporter.end_stage(), PrecomputeCancelled);
  EXPECT_THROW(Progress(&reporter).part(0.5, 1).report(0.2), PrecomputeCancelled);
  EXPECT_EQ(calls, 2);
  try {
    reporter.throw_if_cancelled();
  } catch (const PrecomputeCancelled& e) {
    EXPECT_NE(std::string(e.what()).find("prune"), std::string::npos) << e.what();
  }
}

TEST(ProgressReporter, AnEmptyControlReportsNothing) {
  const PrecomputeControl control;
  ProgressReporter reporter(control);
  EXPECT_FALSE(reporter.active());
  reporter.begin_stage(PrecomputeStage::voronoi);
  reporter.end_stage();
  const Progress progress(&reporter);
  EXPECT_FALSE(progress.active());
  EXPECT_FALSE(Progress().active());
  progress.report(0.5);
  Progress().report(3, 4);
}

TEST(Progress, MapsAPartOntoTheStage) {
  std::vector<double> fractions;
  PrecomputeControl control;
  control.progress = [&](PrecomputeStage, double fraction) {
    fractions.push_back(fraction);
    return true;
  };
  ProgressReporter reporter(control);
  reporter.begin_stage(PrecomputeStage::inside);
  const Progress part = Progress(&reporter).part(0.2, 0.6).part(0.5, 1);  // [0.4, 0.6)
  wait_interval();
  part.report(0.0);
  wait_interval();
  part.report(1, 2);
  wait_interval();
  part.report(1.0);
  ASSERT_EQ(fractions.size(), 4u);
  EXPECT_DOUBLE_EQ(fractions[1], 0.4);
  EXPECT_DOUBLE_EQ(fractions[2], 0.5);
  EXPECT_DOUBLE_EQ(fractions[3], 0.6);
}

TEST(Progress, ResizesAVectorAsPlainResizeDoes) {
  PrecomputeControl control;
  control.progress = [](PrecomputeStage, double) { return true; };
  ProgressReporter reporter(control);
  reporter.begin_stage(PrecomputeStage::voronoi);
  for (const std::size_t n : {std::size_t{0}, std::size_t{5}, std::size_t{3'000'000}}) {
    std::vector<double> reported, plain;
    detail::resize_reporting(reported, n, Progress(&reporter));
    detail::resize_reporting(plain, n, Progress());
    EXPECT_EQ(reported, plain);
    EXPECT_EQ(reported.size(), n);
  }
}

}  // namespace
}  // namespace deformd
